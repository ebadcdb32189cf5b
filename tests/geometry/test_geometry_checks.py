"""Geometry behaviours the rest of the suite left open.

Found by planting bugs (``benchmarks/mutation.py``): every
test here fails on one of them and passes on the real code.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
from kornia.geometry.camera import PinholeCamera

from kornia_tpose.core.check import ValueCheckError
from kornia_tpose.geometry import as_camera, invert_extrinsics, relative_extrinsics, to_view
from kornia_tpose.geometry.transforms import transform_points


def _pinhole(fx, fy):
    k = torch.eye(4, dtype=torch.float64)[None].clone()
    k[0, 0, 0], k[0, 1, 1], k[0, 0, 2], k[0, 1, 2] = fx, fy, 30.0, 20.0
    e = torch.eye(4, dtype=torch.float64)[None].clone()
    e[0, 2, 3] = 3.0
    size = torch.tensor([40.0], dtype=torch.float64), torch.tensor([60.0], dtype=torch.float64)
    return PinholeCamera(k, e, *size)


@pytest.mark.parametrize("focal", [(0.0, 50.0), (50.0, 0.0)], ids=["fx = 0", "fy = 0"])
def test_check_values_refuses_a_zero_focal_length(focal):
    """A zero focal length projects every point onto the principal point: not positive."""
    camera = as_camera(_pinhole(*focal))
    with pytest.raises(ValueCheckError, match=r"^cam.intrinsics: expected positive focal"):
        camera.check_values("cam")
    as_camera(_pinhole(50.0, 1e-3)).check_values("cam")  # small but positive is a camera


def test_a_translation_of_another_dtype_than_the_rotation_is_refused_by_name():
    """No silent cast of the translation (float64 metres rounded to float32, or a deep
    torch error in the products of relative_extrinsics)."""
    eye = torch.eye(3)[None]
    t64 = torch.zeros(1, 3, dtype=torch.float64)
    points = torch.zeros(1, 2, 3)
    with pytest.raises(TypeError, match=r"^translation: expected dtype torch.float32"):
        transform_points(points, eye, t64)
    with pytest.raises(TypeError, match=r"^translation: expected dtype torch.float32"):
        invert_extrinsics(eye, t64)
    with pytest.raises(TypeError, match=r"^translation_src: expected dtype torch.float32"):
        relative_extrinsics(eye, t64, eye, torch.zeros(1, 3))
    with pytest.raises(TypeError, match=r"^translation_dst: expected dtype torch.float32"):
        to_view(points, eye, torch.zeros(1, 3), eye, t64)


def test_check_values_refuses_pinhole_extrinsics_that_are_no_rotation():
    """A scaled or sheared 3 x 3 block of the extrinsics is no rigid camera."""
    pinhole = _pinhole(50.0, 50.0)
    as_camera(pinhole).check_values("cam")
    pinhole.extrinsics[0, :3, :3] *= 2.0
    with pytest.raises(ValueCheckError, match=r"^cam.extrinsics\[:, :3, :3\]"):
        as_camera(pinhole).check_values("cam")


@pytest.mark.parametrize("dtype", [torch.float16, torch.bfloat16, torch.float32, torch.float64])
def test_the_zero_rotation_is_exactly_the_identity(dtype):
    """Rodrigues' formula at zero: every ratio exact (scipy's answer, bit for bit), so that
    the rest pose gives the template itself, not a matrix one rounding off."""
    from scipy.spatial.transform import Rotation

    from kornia_tpose.geometry import axis_angle_to_rotmat

    expected = torch.as_tensor(Rotation.from_rotvec(np.zeros((4, 3))).as_matrix())
    got = axis_angle_to_rotmat(torch.zeros(4, 3, dtype=dtype))
    assert got.dtype == dtype
    assert torch.equal(got.double(), expected)
