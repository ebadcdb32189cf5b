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
