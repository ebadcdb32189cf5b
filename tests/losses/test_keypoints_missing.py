"""A missing keypoint (confidence 0) may hold anything, NaN included: it reaches
neither the keypoint loss's value nor its gradient (checked against a loop over the
keypoints that are there)."""

import math

import pytest
import torch

from kornia_tpose.geometry.camera import WeakPerspectiveCamera
from kornia_tpose.losses import keypoint_loss


@pytest.mark.parametrize("filler", [float("nan"), float("inf"), 1e30])
@pytest.mark.parametrize("spin_layout", [False, True])
def test_what_a_missing_keypoint_holds_reaches_neither_value_nor_gradient(filler, spin_layout):
    g = torch.Generator().manual_seed(5)
    joints = torch.randn(2, 6, 3, generator=g, dtype=torch.float64, requires_grad=True)
    camera = WeakPerspectiveCamera.from_vector(
        torch.tensor([[0.8, 0.1, -0.2], [1.2, -0.1, 0.0]], dtype=torch.float64))
    keypoints = torch.randn(2, 6, 2, generator=g, dtype=torch.float64)
    confidence = torch.rand(2, 6, generator=g, dtype=torch.float64) + 0.1
    confidence[0, 2] = 0.0
    confidence[1, 5] = 0.0
    keypoints[0, 2] = filler
    keypoints[1, 5, 1] = filler
    if spin_layout:
        loss = keypoint_loss(joints, torch.cat([keypoints, confidence[..., None]], -1),
                             camera=camera)
    else:
        loss = keypoint_loss(joints, keypoints, confidence, camera=camera)
    loss.backward()
    # the squared reprojection error of the keypoints that are there, confidence-weighted
    num, den, j = 0.0, 0.0, joints.detach()
    for b in range(2):
        s, (tx, ty) = float(camera.scale[b]), camera.translation[b].tolist()
        for k in range(6):
            c = float(confidence[b, k])
            if c == 0.0:
                continue
            u = s * float(j[b, k, 0]) + tx - float(keypoints[b, k, 0])
            v = s * float(j[b, k, 1]) + ty - float(keypoints[b, k, 1])
            num += c * (u * u + v * v)
            den += c
    value = float(loss.detach())
    assert math.isfinite(value)
    assert value == pytest.approx(num / den, rel=1e-12)
    assert bool(torch.isfinite(joints.grad).all())
    assert float(joints.grad[0, 2].abs().max()) == 0.0
    assert float(joints.grad[1, 5].abs().max()) == 0.0


@pytest.mark.parametrize("filler", [float("nan"), float("inf")])
@pytest.mark.parametrize("pinhole", [False, True])
def test_a_missing_joint_that_is_not_finite_leaves_the_camera_gradient_finite(filler, pinhole):
    # the joint itself not finite where its keypoint is missing: the camera's gradient
    # must be that of the joints that are there, not NaN
    g = torch.Generator().manual_seed(6)
    joints = torch.randn(2, 5, 3, generator=g, dtype=torch.float64) * 0.3
    keypoints = torch.rand(2, 5, 2, generator=g, dtype=torch.float64) - 0.5
    confidence = torch.ones(2, 5, dtype=torch.float64)
    confidence[0, 4] = 0.0
    vector = torch.tensor([[0.9, 0.0, 0.1], [1.1, 0.05, 0.0]], dtype=torch.float64)

    def cameras(leaf):
        camera = WeakPerspectiveCamera.from_vector(leaf)
        return camera.to_pinhole(500.0, (224, 224)) if pinhole else camera

    broken = joints.clone()
    broken[0, 4] = filler
    leaf = vector.clone().requires_grad_()
    keypoint_loss(broken, keypoints, confidence, camera=cameras(leaf)).backward()
    assert bool(torch.isfinite(leaf.grad).all())
    # the reference: each sample's loss over the joints that are there, weighed by its
    # share of the confidence (4 of 9 and 5 of 9), one camera at a time
    reference = vector.clone().requires_grad_()
    parts = [
        keypoint_loss(joints[b:b + 1, keep], keypoints[b:b + 1, keep],
                      camera=cameras(reference[b:b + 1])) * len(keep)
        for b, keep in ((0, [0, 1, 2, 3]), (1, [0, 1, 2, 3, 4]))
    ]
    (sum(parts) / confidence.sum()).backward()
    torch.testing.assert_close(leaf.grad, reference.grad, rtol=1e-12, atol=1e-14)
