import math
import re

import cv2
import numpy as np
import pytest
import torch
import torch.nn.functional as F
from kornia.geometry.camera import PinholeCamera
from kornia.geometry.conversions import normalize_pixel_coordinates

from kornia_tpose.core.check import ShapeError, value_checks
from kornia_tpose.geometry import (
    WeakPerspectiveCamera,
    axis_angle_to_rotmat,
    normalized_to_pixels,
    pixels_to_normalized,
    weak_perspective_project,
)


def random_camera(batch, generator, rotation=True, dtype=torch.float64):
    scale = 0.6 + 0.6 * torch.rand(batch, generator=generator, dtype=torch.float64)
    translation = 0.2 * torch.randn(batch, 2, generator=generator, dtype=torch.float64)
    rot = None
    if rotation:
        rot = axis_angle_to_rotmat(torch.randn(batch, 3, generator=generator, dtype=torch.float64))
        rot = rot.to(dtype)
    return WeakPerspectiveCamera(scale.to(dtype), translation.to(dtype), rot)


def random_body(batch, n, generator, dtype=torch.float64):
    # A body-sized cloud (about 1.7 m tall) centred at the origin.
    extent = torch.tensor([0.5, 1.7, 0.3], dtype=torch.float64)
    points = (torch.rand(batch, n, 3, generator=generator, dtype=torch.float64) - 0.5) * extent
    return points.to(dtype)


def cv2_project(points, pinhole, b):
    """Project points[b] with OpenCV using the pinhole camera's parameters."""
    k = pinhole.camera_matrix[b].double().numpy()
    rvec, _ = cv2.Rodrigues(pinhole.rotation_matrix[b].double().numpy())
    tvec = pinhole.translation_vector[b].double().numpy()
    uv, _ = cv2.projectPoints(points[b].double().numpy(), rvec, tvec, k, None)
    return torch.from_numpy(uv[:, 0])


def tol(dtype):
    return 1e-5 if dtype == torch.float32 else 1e-12


def test_project_matches_loop_reference(generator, device, dtype):
    cam = random_camera(3, generator)
    points = random_body(3, 20, generator)
    got = cam.to(device, dtype).project(points.to(device, dtype))
    assert got.shape == (3, 20, 2) and got.dtype == dtype and got.device.type == device.type
    for b in range(3):
        for i in range(20):
            rx = cam.rotation[b] @ points[b, i]
            expected = cam.scale[b] * rx[:2] + cam.translation[b]
            torch.testing.assert_close(got[b, i].cpu().double(), expected, atol=tol(dtype), rtol=0)


def test_project_without_rotation_is_identity_rotation(generator, device, dtype):
    cam = random_camera(2, generator, rotation=False, dtype=dtype).to(device)
    points = random_body(2, 5, generator, dtype).to(device)
    eye = torch.eye(3, dtype=dtype, device=device).repeat(2, 1, 1)
    with_eye = WeakPerspectiveCamera(cam.scale, cam.translation, eye)
    torch.testing.assert_close(cam.project(points), with_eye.project(points))
    torch.testing.assert_close(
        weak_perspective_project(points, cam.scale, cam.translation), cam.project(points)
    )


def test_to_screen_is_pixels_and_camera_depth(generator, device, dtype):
    cam = random_camera(2, generator, dtype=dtype).to(device)
    points = random_body(2, 7, generator, dtype).to(device)
    screen = cam.to_screen(points, (64, 48))
    assert screen.shape == (2, 7, 3)
    torch.testing.assert_close(screen[..., :2], cam.project_pixels(points, (64, 48)))
    depth = (points @ cam.rotation.transpose(1, 2))[..., 2]
    torch.testing.assert_close(screen[..., 2], depth)


def test_convention_camera_axes_opencv():
    # Camera frame x right, y down, z forward: +x moves right, +y moves down, +z is deeper.
    cam = WeakPerspectiveCamera(torch.ones(1), torch.zeros(1, 2))
    points = torch.tensor([[[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.0, 0.1, 0.0], [0.0, 0.0, 1.0]]])
    screen = cam.to_screen(points, (100, 100))
    centre = screen[0, 0]
    torch.testing.assert_close(centre, torch.tensor([49.5, 49.5, 0.0]))
    assert screen[0, 1, 0] > centre[0] and screen[0, 1, 1] == centre[1]
    assert screen[0, 2, 1] > centre[1] and screen[0, 2, 0] == centre[0]
    assert screen[0, 3, 2] > centre[2]


def test_convention_translation_added_after_scale_vs_spin():
    # Ours: x = s * X + t. SPIN: x = s * (X + t'); the same image when t = s * t'.
    s, t_spin = torch.tensor([0.8]), torch.tensor([[0.1, -0.2]])
    points = torch.tensor([[[0.3, -0.4, 2.0]]])
    spin = s * (points[..., :2] + t_spin)
    ours = WeakPerspectiveCamera.from_vector(torch.cat([s[:, None], s[:, None] * t_spin], -1))
    torch.testing.assert_close(ours.project(points), spin)
    torch.testing.assert_close(ours.project(points), torch.tensor([[[0.8 * 0.4, 0.8 * -0.6]]]))
    # The SPIN vector read with convention="spin" is the same camera.
    spin_vector = torch.cat([s[:, None], t_spin], -1)
    from_spin = WeakPerspectiveCamera.from_vector(spin_vector, convention="spin")
    torch.testing.assert_close(from_spin.project(points), spin)
    torch.testing.assert_close(from_spin.to_vector(convention="spin"), spin_vector)
    torch.testing.assert_close(from_spin.to_vector(), ours.to_vector())
    with pytest.raises(ValueError, match="convention: expected one of"):
        WeakPerspectiveCamera.from_vector(spin_vector, convention="hmr")
    with pytest.raises(ValueError, match="scale: expected positive weak-perspective"):
        WeakPerspectiveCamera(torch.zeros(1), torch.zeros(1, 2))
    with value_checks(False):  # a zero scale built without the value checks
        zero = WeakPerspectiveCamera(torch.zeros(1), torch.zeros(1, 2))
    with pytest.raises(ValueError, match="scale: the SPIN camera vector needs non-zero"):
        zero.to_vector(convention="spin")


def test_convention_normalised_minus_one_is_left_edge():
    h, w = 6, 10
    xy = torch.tensor([[-1.0, -1.0], [1.0, 1.0], [0.0, 0.0]])
    uv = normalized_to_pixels(xy, (h, w))
    # The left/top edge of the image is at -0.5 px, the right/bottom at W - 0.5 / H - 0.5.
    torch.testing.assert_close(uv, torch.tensor([[-0.5, -0.5], [w - 0.5, h - 0.5], [4.5, 2.5]]))


def test_convention_top_left_pixel_centre():
    h, w = 6, 10
    xy = pixels_to_normalized(torch.tensor([[0.0, 0.0], [w - 1.0, h - 1.0]]), (h, w))
    expected = torch.tensor([[-1 + 1 / w, -1 + 1 / h], [1 - 1 / w, 1 - 1 / h]])
    torch.testing.assert_close(xy, expected)


def test_convention_differs_from_kornia_align_corners_true():
    # kornia's normalize_pixel_coordinates puts -1 at the first pixel's centre.
    h, w = 6, 10
    uv = torch.tensor([[0.0, 0.0], [3.0, 2.0]])
    ours = pixels_to_normalized(uv, (h, w))
    theirs = normalize_pixel_coordinates(uv, h, w)
    torch.testing.assert_close(theirs[0], torch.tensor([-1.0, -1.0]))
    assert not torch.allclose(ours, theirs)
    # The two agree after rescaling by (size - 1) / size: x_ours = x_k * (n - 1) / n.
    size = torch.tensor([w, h], dtype=torch.float32)
    torch.testing.assert_close(ours, theirs * (size - 1) / size)


def test_convention_grid_sample_align_corners_false_samples_pixel_centres(generator):
    h, w = 5, 7
    image = torch.rand(1, 2, h, w, generator=generator, dtype=torch.float64)
    rows, cols = torch.meshgrid(torch.arange(h), torch.arange(w), indexing="ij")
    uv = torch.stack([cols, rows], -1).double()
    grid = pixels_to_normalized(uv, (h, w))[None]
    sampled = F.grid_sample(image, grid, mode="bilinear", align_corners=False)
    torch.testing.assert_close(sampled, image, atol=1e-12, rtol=0)


def test_pixels_to_normalized_matches_cv2_remap(generator):
    # Bilinear sampling at sub-pixel positions: OpenCV remap (pixel coordinates) equals
    # grid_sample at our normalised coordinates. OpenCV quantises the sub-pixel offset
    # to 1/32 pixel (INTER_BITS = 5), so the positions are drawn on that grid.
    h, w = 9, 13
    image = torch.rand(h, w, generator=generator, dtype=torch.float64).float()
    steps = torch.tensor([(w - 1) * 32, (h - 1) * 32])
    uv = (torch.rand(200, 2, generator=generator) * steps).floor() / 32
    map_x = uv[:, 0].numpy()[None]
    map_y = uv[:, 1].numpy()[None]
    expected = cv2.remap(image.numpy(), map_x, map_y, cv2.INTER_LINEAR)[0]
    grid = pixels_to_normalized(uv, (h, w))[None, None]
    got = F.grid_sample(image[None, None], grid, mode="bilinear", align_corners=False)[0, 0, 0]
    np.testing.assert_allclose(got.numpy(), expected, atol=1e-6)
    # The align_corners=True reading of the same pixels samples elsewhere.
    kornia_grid = normalize_pixel_coordinates(uv, h, w)[None, None]
    other = F.grid_sample(image[None, None], kornia_grid, mode="bilinear", align_corners=False)
    assert np.abs(other[0, 0, 0].numpy() - expected).max() > 1e-2


def test_image_size_accepts_integer_types():
    xy = torch.zeros(1, 2)
    expected = normalized_to_pixels(xy, (4, 6))
    torch.testing.assert_close(normalized_to_pixels(xy, torch.Size([4, 6])), expected)
    torch.testing.assert_close(normalized_to_pixels(xy, (np.int64(4), np.int64(6))), expected)
    with pytest.raises(ValueError, match="image_size: expected a pair of positive ints"):
        normalized_to_pixels(xy, (True, 6))


def test_pixel_round_trip(generator, device, dtype):
    uv = (torch.rand(4, 10, 2, generator=generator) * 100).to(device, dtype)
    back = normalized_to_pixels(pixels_to_normalized(uv, (80, 120)), (80, 120))
    torch.testing.assert_close(back, uv, atol=100 * tol(dtype), rtol=0)


@pytest.mark.parametrize("image_size", [(224, 224), (200, 300)])
def test_to_pinhole_kornia_project_equals_cv2_project_points(generator, image_size):
    cam = random_camera(3, generator)
    points = random_body(3, 50, generator)
    pinhole = cam.to_pinhole(5000.0, image_size)
    assert isinstance(pinhole, PinholeCamera)
    kornia_uv = pinhole.project(points)
    for b in range(3):
        torch.testing.assert_close(kornia_uv[b], cv2_project(points, pinhole, b), atol=1e-9, rtol=0)


@pytest.mark.parametrize("image_size", [(224, 224), (200, 300)])
def test_to_pinhole_agrees_on_the_body_plane(generator, image_size):
    # Points at camera-frame depth (R X)_z = 0 project identically under both cameras.
    cam = random_camera(2, generator)
    points = random_body(2, 40, generator)
    camera_points = points @ cam.rotation.transpose(1, 2)
    camera_points[..., 2] = 0
    points = camera_points @ cam.rotation
    pinhole = cam.to_pinhole(1000.0, image_size)
    weak = cam.project_pixels(points, image_size)
    for b in range(2):
        torch.testing.assert_close(cv2_project(points, pinhole, b), weak[b], atol=1e-9, rtol=0)


def test_to_pinhole_converges_to_weak_perspective_with_depth(generator):
    # A larger focal length puts the body farther (t_z = 2 f / (s S)); the perspective
    # error is first order in depth extent / t_z, so it halves when f doubles.
    cam = random_camera(2, generator)
    points = random_body(2, 100, generator)
    weak = cam.project_pixels(points, (224, 224))
    errors = []
    for focal in [500.0, 1000.0, 2000.0, 4000.0, 1e6]:
        pinhole = cam.to_pinhole(focal, (224, 224))
        persp = torch.stack([cv2_project(points, pinhole, b) for b in range(2)])
        errors.append((persp - weak).norm(dim=-1).max().item())
    assert errors[0] > 1.0  # visible perspective at a short focal length
    for a, b in zip(errors[:3], errors[1:4]):
        assert 1.8 < a / b < 2.2
    # ... and keeps falling as 1 / f: 11 px at f = 500, under 0.01 px at f = 1e6.
    assert errors[-1] < 1.05 * errors[3] * 4000.0 / 1e6


def test_to_pinhole_parameters():
    cam = WeakPerspectiveCamera(torch.tensor([0.5]), torch.tensor([[0.2, -0.1]]))
    pinhole = cam.to_pinhole(5000.0, (224, 224))
    torch.testing.assert_close(pinhole.fx, torch.tensor([5000.0]))
    torch.testing.assert_close(pinhole.cx, torch.tensor([111.5]))
    torch.testing.assert_close(pinhole.cy, torch.tensor([111.5]))
    torch.testing.assert_close(
        pinhole.translation_vector[0, :, 0], torch.tensor([0.4, -0.2, 2 * 5000 / (0.5 * 224)])
    )
    per_sample = cam.to_pinhole(torch.tensor([1000.0]), (224, 224))
    torch.testing.assert_close(per_sample.tz, torch.tensor([2 * 1000 / (0.5 * 224)]))


@pytest.mark.parametrize("image_size", [(224, 224), (200, 300)])
def test_pinhole_round_trip(generator, device, dtype, image_size):
    cam = random_camera(4, generator, dtype=dtype).to(device)
    back = WeakPerspectiveCamera.from_pinhole(cam.to_pinhole(5000.0, image_size))
    torch.testing.assert_close(back.to_vector(), cam.to_vector(), atol=100 * tol(dtype), rtol=0)
    torch.testing.assert_close(back.rotation, cam.rotation)


def test_from_pinhole_agrees_with_cv2_at_the_given_depth(generator):
    # A general perspective camera; points placed at camera-frame depth `depth` project
    # identically with OpenCV and with the weak-perspective approximation.
    batch, h, w = 3, 180, 240
    fx = 800 + 400 * torch.rand(batch, generator=generator, dtype=torch.float64)
    intrinsics = torch.eye(4, dtype=torch.float64).repeat(batch, 1, 1)
    intrinsics[:, 0, 0], intrinsics[:, 1, 1] = fx, fx * h / w
    intrinsics[:, 0, 2] = 100 + 20 * torch.rand(batch, generator=generator, dtype=torch.float64)
    intrinsics[:, 1, 2] = 95 + 10 * torch.rand(batch, generator=generator, dtype=torch.float64)
    extrinsics = torch.eye(4, dtype=torch.float64).repeat(batch, 1, 1)
    rot = axis_angle_to_rotmat(torch.randn(batch, 3, generator=generator, dtype=torch.float64))
    extrinsics[:, :3, :3] = rot
    extrinsics[:, :3, 3] = torch.tensor([0.1, -0.2, 6.0], dtype=torch.float64)
    size = torch.ones(batch, dtype=torch.float64)
    pinhole = PinholeCamera(intrinsics, extrinsics, size * h, size * w)
    depth = torch.tensor([5.0, 6.0, 7.5], dtype=torch.float64)
    cam_points = torch.randn(batch, 30, 3, generator=generator, dtype=torch.float64)
    cam_points[..., 2] = depth[:, None]
    world = (cam_points - extrinsics[:, None, :3, 3]) @ rot  # R^T (P - T)
    weak = WeakPerspectiveCamera.from_pinhole(pinhole, depth=depth)
    uv = weak.project_pixels(world, (h, w))
    for b in range(batch):
        torch.testing.assert_close(uv[b], cv2_project(world, pinhole, b), atol=1e-9, rtol=0)
    default = WeakPerspectiveCamera.from_pinhole(pinhole)
    torch.testing.assert_close(default.scale, 2 * fx / (w * 6.0))


def test_from_pinhole_rejects_anisotropic_camera():
    intrinsics = torch.eye(4)[None].clone()
    intrinsics[0, 0, 0], intrinsics[0, 1, 1] = 1000.0, 900.0
    extrinsics = torch.eye(4)[None].clone()
    extrinsics[0, 2, 3] = 5.0
    pinhole = PinholeCamera(intrinsics, extrinsics, torch.tensor([224.0]), torch.tensor([224.0]))
    with pytest.raises(ValueError, match=re.escape("pinhole: expected fy / fx == H / W")):
        WeakPerspectiveCamera.from_pinhole(pinhole)
    intrinsics[0, 1, 1] = 1000.0
    extrinsics[0, 2, 3] = -5.0
    pinhole = PinholeCamera(intrinsics, extrinsics, torch.tensor([224.0]), torch.tensor([224.0]))
    with pytest.raises(ValueError, match="pinhole.tz: expected finite positive depths"):
        WeakPerspectiveCamera.from_pinhole(pinhole)
    for depth in (math.nan, math.inf, 0.0):  # named as the depth, not as the scale it gives
        with pytest.raises(ValueError, match=r"^depth: expected finite positive depths"):
            WeakPerspectiveCamera.from_pinhole(pinhole, torch.tensor([depth]))


def test_vector_round_trip_and_spin_vector(generator):
    vec = torch.randn(5, 3, generator=generator)
    vec[:, 0] = vec[:, 0].abs() + 0.1  # weak-perspective scales are positive
    cam = WeakPerspectiveCamera.from_vector(vec)
    torch.testing.assert_close(cam.to_vector(), vec)
    torch.testing.assert_close(cam.scale, vec[:, 0])
    assert cam.rotation is None and len(cam) == 5 and cam.batch_size == 5


def test_indexing_and_to(generator):
    cam = random_camera(4, generator)
    one = cam[2]
    assert one.batch_size == 1
    torch.testing.assert_close(one.to_vector(), cam.to_vector()[2:3])
    torch.testing.assert_close(one.rotation, cam.rotation[2:3])
    torch.testing.assert_close(cam[-1].to_vector(), cam.to_vector()[3:])
    torch.testing.assert_close(cam[1:3].to_vector(), cam.to_vector()[1:3])
    mask = torch.tensor([True, False, True, False])
    torch.testing.assert_close(cam[mask].rotation, cam.rotation[mask])
    with pytest.raises(IndexError, match="index: 4 out of range"):
        cam[4]
    # numpy and 0-d tensor integers are ints; a bool, a float or a 2-D tensor is no index
    for index in (np.int64(2), torch.tensor(2), torch.tensor(2, dtype=torch.int32)):
        torch.testing.assert_close(cam[index].to_vector(), one.to_vector())
    for index, got in ((True, "True"), (1.0, "1.0"), (torch.tensor(True), "a 0-D tensor"),
                       (torch.zeros(2, 2, dtype=torch.long), "a 2-D tensor")):
        with pytest.raises(TypeError, match=re.escape(
                f"index: expected an int, a slice, or a 1-D tensor of indices or a mask, got "
                f"{got}")):
            cam[index]
    cam32 = cam.to(dtype=torch.float32)
    assert cam32.dtype == torch.float32 and cam32.rotation.dtype == torch.float32
    assert cam.to("cpu").device == torch.device("cpu")
    with pytest.raises(TypeError, match="dtype: expected a floating-point dtype"):
        cam.to(dtype=torch.int64)


def test_gradcheck_float64(generator):
    cam = random_camera(2, generator)
    points = random_body(2, 4, generator).requires_grad_()
    scale = cam.scale.clone().requires_grad_()
    translation = cam.translation.clone().requires_grad_()
    rotation = cam.rotation.clone().requires_grad_()
    assert torch.autograd.gradcheck(
        weak_perspective_project, (points, scale, translation, rotation)
    )

    def screen(p, s, t, r):
        return WeakPerspectiveCamera(s, t, r).to_screen(p, (32, 48))

    assert torch.autograd.gradcheck(screen, (points, scale, translation, rotation))

    def pinhole_project(p, s, t, r):
        return WeakPerspectiveCamera(s, t, r).to_pinhole(500.0, (32, 48)).project(p)

    assert torch.autograd.gradcheck(pinhole_project, (points, scale, translation, rotation))


def msg(text):
    return re.escape(text)


@pytest.mark.parametrize(
    ("kwargs", "error", "message"),
    [
        ({"scale": torch.ones(2, 1)}, ShapeError, "scale: expected shape (B), got (2, 1)"),
        (
            {"translation": torch.zeros(2, 3)},
            ShapeError,
            "translation: expected shape (B=2, 2), got (2, 3)",
        ),
        (
            {"translation": torch.zeros(3, 2)},
            ShapeError,
            "translation: expected shape (B=2, 2), got (3, 2)",
        ),
        (
            {"rotation": torch.eye(3).repeat(3, 1, 1)},
            ShapeError,
            "rotation: expected shape (B=2, 3, 3), got (3, 3, 3)",
        ),
        (
            {"translation": torch.zeros(2, 2, dtype=torch.float64)},
            TypeError,
            "translation: expected dtype torch.float32, got torch.float64",
        ),
        (
            {"scale": torch.ones(2, dtype=torch.int64)},
            TypeError,
            "scale: expected a floating-point tensor",
        ),
    ],
)
def test_bad_camera_parameters(kwargs, error, message):
    args = {"scale": torch.ones(2), "translation": torch.zeros(2, 2), "rotation": None} | kwargs
    with pytest.raises(error, match=msg(message)):
        WeakPerspectiveCamera(**args)


def test_bad_points_and_image_size():
    cam = WeakPerspectiveCamera(torch.ones(2), torch.zeros(2, 2))
    with pytest.raises(ShapeError, match=msg("points: expected shape (B=2, N, 3), got (2, 5, 2)")):
        cam.project(torch.zeros(2, 5, 2))
    with pytest.raises(ShapeError, match=msg("points: expected shape (B=2, N, 3), got (3, 5, 3)")):
        cam.to_screen(torch.zeros(3, 5, 3), (10, 10))
    with pytest.raises(TypeError, match="points: expected dtype torch.float32"):
        cam.project(torch.zeros(2, 5, 3, dtype=torch.float64))
    with pytest.raises(ValueError, match=msg("image_size: expected a pair of positive ints")):
        cam.project_pixels(torch.zeros(2, 5, 3), (10, 0))
    with pytest.raises(ValueError, match="image_size: expected a pair"):
        cam.project_pixels(torch.zeros(2, 5, 3), 224)
    with pytest.raises(ValueError, match="image_size: expected a pair"):
        pixels_to_normalized(torch.zeros(3, 2), (10.0, 10.0))
    with pytest.raises(ShapeError, match=msg("uv: expected shape (*, 2), got (3, 3)")):
        pixels_to_normalized(torch.zeros(3, 3), (10, 10))
    with pytest.raises(ShapeError, match=msg("cam: expected shape (B, 3), got (2, 4)")):
        WeakPerspectiveCamera.from_vector(torch.zeros(2, 4))
    for focal_length in (-1.0, math.nan, math.inf):
        with pytest.raises(ValueError, match="focal_length: expected finite positive values"):
            cam.to_pinhole(focal_length, (10, 10))
    with pytest.raises(ShapeError, match=msg("focal_length: expected shape (B=2), got (3,)")):
        cam.to_pinhole(torch.ones(3), (10, 10))
    with pytest.raises(TypeError, match="focal_length: expected a float or a"):
        cam.to_pinhole("5000", (10, 10))


@pytest.mark.cuda
@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_bad_device():
    cam = WeakPerspectiveCamera(torch.ones(2), torch.zeros(2, 2))
    with pytest.raises(ValueError, match="points: expected a tensor on cpu"):
        cam.project(torch.zeros(2, 5, 3, device="cuda"))
    with pytest.raises(ValueError, match="translation: expected a tensor on cpu"):
        WeakPerspectiveCamera(torch.ones(2), torch.zeros(2, 2, device="cuda"))
