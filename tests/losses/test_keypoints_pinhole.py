"""The keypoint loss with a kornia PinholeCamera (#14): normalised coordinates, not pixels."""

import cv2
import numpy as np
import pytest
import torch
from kornia.geometry.camera import PinholeCamera

from kornia_tpose.core.check import ValueCheckError
from kornia_tpose.geometry import WeakPerspectiveCamera, axis_angle_to_rotmat
from kornia_tpose.losses import KeypointLoss, keypoint_loss


def pinhole(sizes, seed=0, dtype=torch.float64):
    """Pinhole cameras of the given image sizes, fx != fy, principal point off-centre."""
    g = torch.Generator().manual_seed(seed)
    batch = len(sizes)
    k = torch.eye(4, dtype=torch.float64).repeat(batch, 1, 1)
    e = torch.eye(4, dtype=torch.float64).repeat(batch, 1, 1)
    for b, (height, width) in enumerate(sizes):
        k[b, 0, 0], k[b, 1, 1] = 1.9 * width, 2.1 * height
        k[b, 0, 2], k[b, 1, 2] = 0.45 * width, 0.55 * height
    e[:, :3, :3] = axis_angle_to_rotmat(
        0.3 * torch.randn(batch, 3, generator=g, dtype=torch.float64))
    e[:, :3, 3] = torch.tensor([0.0, 0.1, 5.0], dtype=torch.float64)
    heights = torch.tensor([float(h) for h, _ in sizes], dtype=dtype)
    widths = torch.tensor([float(w) for _, w in sizes], dtype=dtype)
    return PinholeCamera(k.to(dtype), e.to(dtype), heights, widths)


def opencv_normalised(joints, camera, b):
    """cv2.projectPoints of joints[b], then the documented pixel -> normalised map."""
    k = camera.intrinsics[b, :3, :3].double().numpy()
    rvec = cv2.Rodrigues(camera.extrinsics[b, :3, :3].double().numpy())[0]
    tvec = camera.extrinsics[b, :3, 3].double().numpy()
    uv = cv2.projectPoints(joints[b].double().numpy(), rvec, tvec, k, None)[0][:, 0]
    height, width = float(camera.height[b]), float(camera.width[b])
    return np.stack([(uv[:, 0] + 0.5) * 2 / width - 1, (uv[:, 1] + 0.5) * 2 / height - 1], -1)


def test_pinhole_keypoint_loss_is_in_normalised_coordinates_like_opencv():
    sizes = [(224, 224), (180, 320), (256, 200)]
    camera = pinhole(sizes)
    g = torch.Generator().manual_seed(1)
    joints = 0.4 * torch.randn(3, 14, 3, generator=g, dtype=torch.float64)
    keypoints = 0.8 * torch.rand(3, 14, 2, generator=g, dtype=torch.float64) - 0.4
    conf = torch.rand(3, 14, generator=g, dtype=torch.float64)
    conf[1, 3] = 0.0
    projected = np.stack([opencv_normalised(joints, camera, b) for b in range(3)])
    residual = projected - keypoints.numpy()
    want = float((conf.numpy() * (residual ** 2).sum(-1)).sum() / conf.numpy().sum())
    got = keypoint_loss(joints, keypoints, conf, camera=camera)
    assert abs(float(got) - want) <= 1e-10 * want
    assert float(got) < 2.0  # comparable with the keypoints, not thousands of squared pixels
    # keypoints at the cameras' own projections give no loss
    at_truth = keypoint_loss(joints, torch.from_numpy(projected), conf, camera=camera)
    assert float(at_truth) < 1e-20
    module = KeypointLoss(penalty="l1")
    want_l1 = float((conf.numpy() * np.abs(residual).sum(-1)).sum() / conf.numpy().sum())
    assert abs(float(module(joints, keypoints, conf, camera=camera)) - want_l1) <= 1e-10 * want_l1


def test_keypoints_of_a_weak_camera_fit_its_pinhole_equivalent():
    # #14: the loss compared a PinholeCamera's pixels with normalised keypoints (1995 on
    # unit data). Keypoints projected by a weak-perspective camera, seen through the
    # pinhole camera it approximates (WeakPerspectiveCamera.to_pinhole, body 10 m away),
    # now give the small perspective-versus-weak discrepancy, in normalised units.
    g = torch.Generator().manual_seed(3)
    weak = WeakPerspectiveCamera(torch.tensor([0.8, 1.1], dtype=torch.float64),
                                 0.1 * torch.randn(2, 2, generator=g, dtype=torch.float64),
                                 axis_angle_to_rotmat(torch.randn(2, 3, generator=g,
                                                                  dtype=torch.float64)))
    joints = 0.5 * (torch.rand(2, 24, 3, generator=g, dtype=torch.float64) - 0.5)
    keypoints = weak.project(joints)
    focal = 10.0 * weak.scale.min().item() * 224 / 2
    camera = weak.to_pinhole(focal, (224, 224))
    loss = keypoint_loss(joints, keypoints, camera=camera)
    projected = np.stack([opencv_normalised(joints, camera, b) for b in range(2)])
    want = float(((projected - keypoints.numpy()) ** 2).sum(-1).mean())
    assert abs(float(loss) - want) <= 1e-10 * want
    assert 0 < float(loss) < 1e-3


def test_pinhole_gradients_reach_the_camera_and_joints():
    camera = pinhole([(100, 120)])
    intrinsics = camera.intrinsics.clone().requires_grad_(True)
    extrinsics = camera.extrinsics.clone().requires_grad_(True)
    joints = 0.3 * torch.randn(1, 6, 3, generator=torch.Generator().manual_seed(2),
                               dtype=torch.float64).requires_grad_(True)
    keypoints = torch.zeros(1, 6, 2, dtype=torch.float64)

    def loss(k, e, x):
        return keypoint_loss(x, keypoints, camera=PinholeCamera(k, e, camera.height,
                                                                 camera.width))

    assert torch.autograd.gradcheck(loss, (intrinsics, extrinsics, joints))


def test_pinhole_camera_errors_are_clear():
    camera = pinhole([(100, 120), (100, 120)])
    joints = torch.zeros(3, 4, 3, dtype=torch.float64)
    with pytest.raises(ValueError, match=r"^camera: expected one camera per sample of "
                                         r"keypoints \(3\), got a batch of 2 cameras$"):
        keypoint_loss(joints, torch.zeros(3, 4, 2, dtype=torch.float64), camera=camera)
    camera.intrinsics[1, 0, 0] = float("nan")
    with pytest.raises(ValueCheckError, match=r"^camera.intrinsics: expected finite"):
        keypoint_loss(joints[:2], torch.zeros(2, 4, 2, dtype=torch.float64), camera=camera)
    with pytest.raises(TypeError, match=r"^camera: expected a kornia_tpose.geometry"):
        keypoint_loss(joints, torch.zeros(3, 4, 2, dtype=torch.float64), camera=torch.ones(3))
