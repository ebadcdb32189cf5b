"""The two cameras raise the same error types for the same mistakes, and name what they check."""

from __future__ import annotations

import re

import pytest
import torch
from kornia.geometry.camera import PinholeCamera

from kornia_tpose.core.check import ShapeError
from kornia_tpose.geometry import WeakPerspectiveCamera
from kornia_tpose.geometry.camera_model import PinholeAdapter


def _pinhole(batch: int) -> PinholeAdapter:
    k = torch.eye(4).repeat(batch, 1, 1)
    k[:, 0, 0] = k[:, 1, 1] = 100.0
    k[:, :2, 2] = 31.5
    return PinholeAdapter(PinholeCamera(k, torch.eye(4).repeat(batch, 1, 1),
                                        torch.full((batch,), 64.0), torch.full((batch,), 64.0)))


def _weak(batch: int) -> WeakPerspectiveCamera:
    return WeakPerspectiveCamera(torch.ones(batch), torch.zeros(batch, 2))


def _calls(camera):
    return {
        "camera_frame": camera.camera_frame,
        "project": camera.project,
        "project_pixels": lambda p: camera.project_pixels(p, (64, 64)),
        "to_screen": lambda p: camera.to_screen(p, (64, 64)),
    }


@pytest.mark.parametrize("method", ["camera_frame", "project", "project_pixels", "to_screen"])
def test_same_mistake_same_error_type(method):
    points = torch.zeros(2, 5, 3)
    points[..., 2] = 4.0
    for make in (_pinhole, _weak):
        call = _calls(make(3))[method]
        # a batch of points other than the number of cameras: ShapeError (a ValueError)
        with pytest.raises(ShapeError):
            call(points)
        # points of another dtype than the cameras: TypeError (was ValueError: pinhole)
        call = _calls(make(2))[method]
        with pytest.raises(TypeError):
            call(points.double())
        assert call(points).shape[:2] == (2, 5)


def test_pinhole_messages_name_what_differs():
    points = torch.zeros(2, 5, 3)
    with pytest.raises(ShapeError, match=re.escape(
            "camera: expected a PinholeCamera of batch 2 (one per set of points), got batch 3")):
        _pinhole(3).project(points)
    with pytest.raises(TypeError, match=re.escape(
            "camera: expected intrinsics of dtype torch.float64 (that of the points; convert "
            "the camera with .to(dtype) or the points), got torch.float32")):
        _pinhole(2).camera_frame(points.double())
    with pytest.raises(ValueError, match=re.escape(
            "camera: expected intrinsics on meta (the device of the points), got cpu")):
        _pinhole(2).camera_frame(points.to("meta"))


@pytest.mark.parametrize("make", [_pinhole, _weak])
def test_check_image_uses_its_name(make):
    # the weak-perspective camera ignored `name`
    with pytest.raises(ValueError, match=re.escape(
            "image_size (for cam): expected a pair of positive ints (H, W), got (0, 4)")):
        make(1).check_image((0, 4), "cam")
    with pytest.raises(ValueError, match=r"^image_size \(for camera\): "):
        make(1).check_image((64.0, 64))
    make(1).check_image((64, 64), "cam")
