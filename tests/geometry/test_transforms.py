import re

import cv2
import numpy as np
import pytest
import torch
from kornia.geometry.camera import PinholeCamera

from kornia_tpose.core.check import ShapeError
from kornia_tpose.geometry import (
    axis_angle_to_rotmat,
    invert_extrinsics,
    relative_extrinsics,
    to_view,
    transform_points,
)


def random_extrinsics(batch, generator):
    rot = axis_angle_to_rotmat(torch.randn(batch, 3, generator=generator, dtype=torch.float64))
    trans = torch.randn(batch, 3, generator=generator, dtype=torch.float64)
    return rot, trans


def tol(dtype):
    return 1e-5 if dtype == torch.float32 else 1e-12


def test_transform_points_matches_loop(generator, device, dtype):
    rot, trans = random_extrinsics(3, generator)
    points = torch.randn(3, 8, 3, generator=generator, dtype=torch.float64)
    got = transform_points(*(x.to(device, dtype) for x in (points, rot, trans)))
    assert got.dtype == dtype and got.device.type == device.type
    for b in range(3):
        for i in range(8):
            expected = rot[b] @ points[b, i] + trans[b]
            torch.testing.assert_close(got[b, i].cpu().double(), expected, atol=tol(dtype), rtol=0)


def test_invert_extrinsics_matches_matrix_inverse(generator, device, dtype):
    rot, trans = random_extrinsics(4, generator)
    inv_rot, inv_trans = invert_extrinsics(rot.to(device, dtype), trans.to(device, dtype))
    matrix = torch.eye(4, dtype=torch.float64).repeat(4, 1, 1)
    matrix[:, :3, :3], matrix[:, :3, 3] = rot, trans
    expected = torch.linalg.inv(matrix)
    torch.testing.assert_close(inv_rot.cpu().double(), expected[:, :3, :3], atol=tol(dtype), rtol=0)
    torch.testing.assert_close(
        inv_trans.cpu().double(), expected[:, :3, 3], atol=10 * tol(dtype), rtol=0
    )


def test_relative_extrinsics_matches_cv2_compose_rt(generator):
    # OpenCV composeRT(r1, t1, r2, t2) applies (r1, t1) then (r2, t2): the relative
    # transform is the inverse of src composed with dst.
    rot_src, trans_src = random_extrinsics(3, generator)
    rot_dst, trans_dst = random_extrinsics(3, generator)
    rot, trans = relative_extrinsics(rot_src, trans_src, rot_dst, trans_dst)
    for b in range(3):
        inv_rot = rot_src[b].numpy().T
        rvec1, _ = cv2.Rodrigues(inv_rot)
        tvec1 = -inv_rot @ trans_src[b].numpy()
        rvec2, _ = cv2.Rodrigues(rot_dst[b].numpy())
        out = cv2.composeRT(rvec1, tvec1[:, None], rvec2, trans_dst[b].numpy()[:, None])
        expected_rot, _ = cv2.Rodrigues(out[0])
        np.testing.assert_allclose(rot[b].numpy(), expected_rot, atol=1e-12)
        np.testing.assert_allclose(trans[b].numpy(), out[1][:, 0], atol=1e-12)


def test_to_view_through_world_points(generator, device, dtype):
    rot_src, trans_src = random_extrinsics(2, generator)
    rot_dst, trans_dst = random_extrinsics(2, generator)
    world = torch.randn(2, 10, 3, generator=generator, dtype=torch.float64)
    in_src = world @ rot_src.transpose(1, 2) + trans_src[:, None]
    in_dst = world @ rot_dst.transpose(1, 2) + trans_dst[:, None]
    args = (in_src, rot_src, trans_src, rot_dst, trans_dst)
    got = to_view(*(x.to(device, dtype) for x in args))
    torch.testing.assert_close(got.cpu().double(), in_dst, atol=100 * tol(dtype), rtol=0)


def test_convention_extrinsics_are_world_to_camera(generator):
    # kornia's PinholeCamera with extrinsics [R | t] projects K (R X + t): the same as
    # projecting transform_points(X, R, t) with identity extrinsics.
    rot, trans = random_extrinsics(2, generator)
    trans[:, 2] = 8.0
    intrinsics = torch.eye(4, dtype=torch.float64).repeat(2, 1, 1)
    intrinsics[:, 0, 0] = intrinsics[:, 1, 1] = 500.0
    extrinsics = torch.eye(4, dtype=torch.float64).repeat(2, 1, 1)
    extrinsics[:, :3, :3], extrinsics[:, :3, 3] = rot, trans
    size = torch.full((2,), 100.0, dtype=torch.float64)
    world = torch.randn(2, 6, 3, generator=generator, dtype=torch.float64)
    with_extrinsics = PinholeCamera(intrinsics, extrinsics, size, size).project(world)
    eye = torch.eye(4, dtype=torch.float64).repeat(2, 1, 1)
    in_camera = transform_points(world, rot, trans)
    without = PinholeCamera(intrinsics, eye, size, size).project(in_camera)
    torch.testing.assert_close(with_extrinsics, without)


def test_gradcheck_float64(generator):
    rot_src, trans_src = random_extrinsics(2, generator)
    rot_dst, trans_dst = random_extrinsics(2, generator)
    points = torch.randn(2, 3, 3, generator=generator, dtype=torch.float64)
    args = tuple(x.requires_grad_() for x in (points, rot_src, trans_src, rot_dst, trans_dst))
    assert torch.autograd.gradcheck(to_view, args)


def test_bad_input():
    eye, zero = torch.eye(3)[None], torch.zeros(1, 3)
    with pytest.raises(ShapeError, match=re.escape("points: expected shape (B=1, N, 3)")):
        transform_points(torch.zeros(2, 4, 3), eye, zero)
    with pytest.raises(ShapeError, match=re.escape("translation: expected shape (B=1, 3)")):
        transform_points(torch.zeros(1, 4, 3), eye, torch.zeros(1, 4))
    with pytest.raises(ShapeError, match=re.escape("rotation_dst: expected shape (B=1, 3, 3)")):
        relative_extrinsics(eye, zero, torch.eye(3), zero)
    with pytest.raises(TypeError, match="rotation_dst: expected dtype torch.float32"):
        to_view(torch.zeros(1, 2, 3), eye, zero, eye.double(), zero.double())
