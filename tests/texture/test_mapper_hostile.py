"""Hostile inputs of the texture mapper: non-finite meshes and cameras, channels-last
images, rotations that are not, an empty batch (issue 14)."""

import math

import numpy as np
import pytest
import torch
from kornia.geometry.camera import PinholeCamera
from texture_meshes import uv_sphere

from kornia_tpose.core.check import ShapeError, ValueCheckError, value_checks
from kornia_tpose.geometry import WeakPerspectiveCamera
from kornia_tpose.texture import TextureMapper, UVAtlas, extract_texture_maps


@pytest.fixture(scope="module")
def scene():
    v, f, uv, uf = uv_sphere(6, 8, 0.5)
    atlas = UVAtlas.from_arrays(uv, uf, 16, faces=f)
    faces = torch.from_numpy(np.asarray(f, dtype=np.int64))
    verts = torch.from_numpy(np.asarray(v, dtype=np.float64))[None].repeat(2, 1, 1) + 0.0
    verts[:, :, 2] += 3.0
    g = torch.Generator().manual_seed(0)
    images = torch.rand(2, 3, 24, 24, dtype=torch.float64, generator=g)
    cam = WeakPerspectiveCamera(torch.full((2,), 0.8, dtype=torch.float64),
                                torch.zeros(2, 2, dtype=torch.float64))
    return images, verts, faces, atlas, cam


def _both(scene, images, verts, cam):
    _, _, faces, atlas, _ = scene
    yield lambda: extract_texture_maps(images, verts, faces, cam, atlas)
    yield lambda: TextureMapper(faces, atlas)(images, verts, cam)


def test_valid_scene_has_visible_texels(scene):
    images, verts, faces, atlas, cam = scene
    assert extract_texture_maps(images, verts, faces, cam, atlas).visibility.sum() > 0


@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize("count", [1, 10])
def test_non_finite_vertices_are_refused(scene, value, count):
    # The reproducer: 10 NaN vertices made almost every texel "visible".
    images, verts, _, _, cam = scene
    bad = verts.clone()
    bad[1, :count, 1] = value
    for call in _both(scene, images, bad, cam):
        with pytest.raises(ValueCheckError, match=r"vertices: expected finite values, got "
                           rf"{count} NaN or infinite"):
            call()


def test_value_checks_off_lets_them_through(scene):
    images, verts, _, _, cam = scene
    bad = verts.clone()
    bad[0, :10] = math.nan
    with value_checks(False):
        for call in _both(scene, images, bad, cam):
            call()  # no error: the caller asked for speed


@pytest.mark.parametrize("scale", [0.0, -0.9, math.nan, math.inf])
def test_bad_weak_perspective_scales_are_refused(scale):
    with pytest.raises(ValueCheckError, match=r"cam\[:, 0\] \(the scale s\): expected"):
        WeakPerspectiveCamera.from_vector(torch.tensor([[0.9, 0.0, 0.0], [scale, 0.1, 0.0]]))
    with pytest.raises(ValueCheckError, match=r"^scale: expected"):
        WeakPerspectiveCamera(torch.tensor([0.9, scale]), torch.zeros(2, 2))


@pytest.mark.parametrize("value", [math.nan, math.inf])
def test_non_finite_translations_are_refused(value):
    with pytest.raises(ValueCheckError,
                       match=r"cam\[:, 1:\] \(the translation t\): expected finite"):
        WeakPerspectiveCamera.from_vector(torch.tensor([[0.9, value, 0.0]]))
    with pytest.raises(ValueCheckError, match=r"^translation: expected finite"):
        WeakPerspectiveCamera(torch.ones(1), torch.tensor([[0.0, value]]))


@pytest.mark.parametrize("matrix, deviation", [
    (torch.zeros(3, 3), "deviation of 1 from R\\^T R = I and 1 from det R = 1"),
    (2 * torch.eye(3), "deviation of 3 from R\\^T R = I and 7 from det R = 1"),
    (torch.diag(torch.tensor([1.0, 1.0, -1.0])), "deviation of 0 from R\\^T R = I and 2 from det"),
    (torch.tensor([[1.0, 0.01, 0], [0, 1, 0], [0, 0, 1]]), "deviation of 0.01 from R\\^T R"),
    (torch.full((3, 3), math.nan), None),
])
def test_camera_rotations_must_be_rotations(matrix, deviation):
    rotation = torch.stack([torch.eye(3), matrix])
    with pytest.raises(ValueCheckError, match=r"^rotation: expected") as err:
        WeakPerspectiveCamera(torch.ones(2), torch.zeros(2, 2), rotation)
    if deviation is not None:
        assert "matrix at index (1,)" in str(err.value)
        assert err.match(deviation)
    # within the tolerance (1e-3) is a rotation
    near = torch.eye(3) + 1e-5 * torch.randn(3, 3, generator=torch.Generator().manual_seed(0))
    WeakPerspectiveCamera(torch.ones(1), torch.zeros(1, 2), near[None])


def test_camera_indexing_and_casting_keep_working(scene):
    *_, cam = scene
    assert cam[1].batch_size == 1 and cam.to(dtype=torch.float16).dtype == torch.float16


def _pinhole(batch, dtype=torch.float64, **change):
    k = torch.eye(4, dtype=dtype)[None].repeat(batch, 1, 1)
    k[:, 0, 0] = k[:, 1, 1] = 30.0
    k[:, 0, 2] = k[:, 1, 2] = 11.5
    e = torch.eye(4, dtype=dtype)[None].repeat(batch, 1, 1)
    for key, value in change.items():
        (k if key.startswith("k") else e)[(slice(None), *map(int, key[1:]))] = value
    size = torch.full((batch,), 24.0, dtype=dtype)
    return PinholeCamera(k, e, size, size)


@pytest.mark.parametrize("change, message", [
    ({"k00": math.nan}, r"camera.intrinsics: expected finite values"),
    ({"k00": -30.0}, r"camera.intrinsics: expected positive focal lengths"),
    ({"e23": math.inf}, r"camera.extrinsics: expected finite values"),
    ({"e00": 0.0}, r"camera.extrinsics\[:, :3, :3\]: expected rotation matrices"),
])
def test_bad_pinhole_cameras_are_refused(scene, change, message):
    images, verts, *_ = scene
    for call in _both(scene, images, verts, _pinhole(2, **change)):
        with pytest.raises(ValueCheckError, match=message):
            call()


def test_channels_last_images_are_refused_saying_so(scene):
    images, verts, _, _, cam = scene
    for call in _both(scene, images.permute(0, 2, 3, 1), verts, cam):
        with pytest.raises(ShapeError, match=r"images: expected channels first.*looks "
                           r"channels-last \(\.\.\., H, W, C\) with C=3: its 24 rows"):
            call()


@pytest.mark.parametrize("channels", [1, 3, 4])
def test_channels_first_images_of_any_common_depth_pass(scene, channels):
    _, verts, faces, atlas, cam = scene
    maps = extract_texture_maps(torch.rand(2, channels, 24, 24, dtype=torch.float64), verts,
                                faces, cam, atlas)
    assert maps.texture.shape == (2, channels, 16, 16)


def test_empty_batch_gives_empty_maps(scene):
    images, verts, faces, atlas, cam = scene
    empty_images = images[:0].clone().requires_grad_(True)
    for call in _both(scene, empty_images, verts[:0], cam[torch.zeros(2, dtype=torch.bool)]):
        maps = call()
        assert maps.texture.shape == (0, 3, 16, 16) and maps.visibility.shape == (0, 1, 16, 16)
        maps.texture.sum().backward()  # still on the graph, with a zero gradient
        assert empty_images.grad.shape == empty_images.shape
