"""project_pixels(points, image_size=None) on the Camera protocol: one signature on both
cameras, so generic code (through as_camera) calls it on either; checked against
OpenCV (pinhole) and the weak-perspective formula written out in numpy."""

from __future__ import annotations

import inspect

import cv2
import numpy as np
import pytest
import torch
from test_camera_model import random_pinhole

from kornia_tpose.core.check import ShapeError
from kornia_tpose.geometry import (
    Camera,
    PinholeAdapter,
    WeakPerspectiveCamera,
    as_camera,
    axis_angle_to_rotmat,
)


def _weak(batch, generator):
    return WeakPerspectiveCamera(
        0.5 + torch.rand(batch, generator=generator, dtype=torch.float64),
        0.2 * torch.randn(batch, 2, generator=generator, dtype=torch.float64),
        axis_angle_to_rotmat(0.4 * torch.randn(batch, 3, generator=generator,
                                               dtype=torch.float64)))


def _points(batch, generator):
    return (torch.rand(batch, 7, 3, generator=generator, dtype=torch.float64) - 0.5)


def _opencv(points, pinhole):
    out = []
    for b in range(points.shape[0]):
        k = pinhole.intrinsics[b, :3, :3].numpy()
        rot = pinhole.extrinsics[b, :3, :3].numpy()
        t = pinhole.extrinsics[b, :3, 3].numpy()
        uv, _ = cv2.projectPoints(points[b].numpy(), cv2.Rodrigues(rot)[0], t, k, None)
        out.append(uv[:, 0])
    return np.stack(out)


def _weak_by_hand(points, cam, size):
    """u = (s x + t_x + 1) W / 2 - 0.5, v likewise with H, (x, y, z) = R X (numpy)."""
    height, width = size
    out = []
    for b in range(points.shape[0]):
        rotated = points[b].numpy() @ cam.rotation[b].numpy().T
        s, t = float(cam.scale[b]), cam.translation[b].numpy()
        u = (s * rotated[:, 0] + t[0] + 1) * width / 2 - 0.5
        v = (s * rotated[:, 1] + t[1] + 1) * height / 2 - 0.5
        out.append(np.stack([u, v], -1))
    return np.stack(out)


def pixels_of(camera, points, image_size):
    """Generic code: any camera as_camera takes, seen only through the protocol."""
    return as_camera(camera).project_pixels(points, image_size)


def test_project_pixels_is_on_the_protocol_with_one_signature():
    protocol = inspect.signature(Camera.project_pixels)
    assert list(protocol.parameters) == ["self", "points", "image_size"]
    assert protocol.parameters["image_size"].default is None
    for cls in (WeakPerspectiveCamera, PinholeAdapter):
        signature = inspect.signature(cls.project_pixels)
        assert list(signature.parameters) == list(protocol.parameters), cls
        assert signature.parameters["image_size"].default is None, cls


def test_a_camera_of_ones_own_without_project_pixels_is_no_camera():
    class NoPixels:
        perspective, batch_size, dtype, device = False, 1, torch.float32, torch.device("cpu")

        def camera_frame(self, points):
            return points

        def to_screen(self, points, image_size):
            return points

        def project(self, points):
            return points[..., :2]

        def check_image(self, image_size, name="camera"):
            pass

        def check_values(self, name="camera"):
            pass

        def to(self, device=None, dtype=None):
            return self

    assert not isinstance(NoPixels(), Camera)
    with pytest.raises(TypeError, match="^camera: expected .*Camera"):
        as_camera(NoPixels())


def test_generic_code_gets_pixels_from_either_camera(generator):
    size = (40, 60)
    points = _points(2, generator)
    pinhole = random_pinhole([size, size], generator)
    weak = _weak(2, generator)
    want = {"pinhole": _opencv(points, pinhole), "weak": _weak_by_hand(points, weak, size)}
    for name, camera in (("pinhole", pinhole), ("adapter", PinholeAdapter(pinhole)),
                         ("weak", weak)):
        reference = want["weak" if name == "weak" else "pinhole"]
        np.testing.assert_allclose(pixels_of(camera, points, size).numpy(), reference,
                                   rtol=0, atol=1e-9, err_msg=name)
        np.testing.assert_allclose(
            as_camera(camera).project_pixels(points, image_size=size).numpy(), reference,
            rtol=0, atol=1e-9, err_msg=name)
        # the pixels are the screen vertices' (u, v)
        screen = as_camera(camera).to_screen(points, size)[..., :2]
        torch.testing.assert_close(pixels_of(camera, points, size), screen, rtol=0,
                                   atol=1e-9)


def test_the_pinhole_has_its_own_size_and_checks_a_given_one(generator):
    sizes = [(40, 60), (50, 30)]  # a batch of two image sizes: no size fits both
    pinhole = random_pinhole(sizes, generator)
    points = _points(2, generator)
    cam = as_camera(pinhole)
    np.testing.assert_allclose(cam.project_pixels(points).numpy(), _opencv(points, pinhole),
                               rtol=0, atol=1e-9)
    for size in sizes + [(60, 40)]:
        with pytest.raises(ShapeError, match=r"^image_size: expected the size of the "
                                             r"cameras' images .*heights \[40.0, 50.0\] and "
                                             r"widths \[60.0, 30.0\], got "
                                             + rf"\({size[0]}, {size[1]}\)$"):
            cam.project_pixels(points, size)
    one = as_camera(random_pinhole([(40, 60)], generator))
    assert one.project_pixels(points[:1], [40, 60]).shape == (1, 7, 2)
    for bad in [(40, 0), 40, (40.5, 60), (40, 60, 3)]:
        with pytest.raises(ValueError, match="^image_size: expected a pair"):
            one.project_pixels(points[:1], bad)


def test_the_weak_perspective_camera_needs_the_image_size(generator):
    cam = as_camera(_weak(1, generator))
    with pytest.raises(ValueError, match=r"^image_size: expected the \(H, W\) of the image "
                                         r"the pixels are in .*got None$"):
        cam.project_pixels(_points(1, generator))
    with pytest.raises(ValueError, match="^image_size: expected a pair"):
        cam.project_pixels(_points(1, generator), (0, 10))
