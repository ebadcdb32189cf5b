"""float16 and bfloat16 visibility and texture maps (issue 14).

The reproducer: on two overlapping spheres, float16 visibility disagreed with the
float64 path on 677 of 1924 visible texels (the faces hid their own texels: in half
precision a face's depth at its own texel misses the texel's depth by more than the
depth tolerance). Half-precision inputs are now computed in float32: the result is
that of the same values in float32 (with the value checks off, since a float16
rotation is not one within float32's tolerance), rounded to the input's dtype.
"""

import pytest
import torch
from kornia.geometry.camera import PinholeCamera
from texture_scenes import camera, two_spheres

from kornia_tpose.core.check import value_checks
from kornia_tpose.geometry import screen_vertices_for
from kornia_tpose.texture import (
    TextureMapper,
    UVAtlas,
    extract_texture_maps,
    texel_occlusion,
    texel_occlusion_naive,
    texel_points,
)

HALF = [torch.float16, torch.bfloat16]


@pytest.fixture(scope="module")
def scene():
    verts, faces, uv, uf = two_spheres(12, 16)
    atlas = UVAtlas.from_arrays(uv, uf, 48, faces=faces)
    v = torch.from_numpy(verts)[None].repeat(2, 1, 1)
    images = torch.rand(2, 3, 64, 64, dtype=torch.float64,
                        generator=torch.Generator().manual_seed(0))
    return images, v, torch.from_numpy(faces), camera(3, batch=2), atlas


def _cast(cam, dtype):
    if isinstance(cam, PinholeCamera):
        return PinholeCamera(cam.intrinsics.to(dtype), cam.extrinsics.to(dtype),
                             cam.height.to(dtype), cam.width.to(dtype))
    return cam.to(dtype=dtype)


def _float32_reference(images, verts, faces, cam, atlas):
    """The float32 path on the same (rounded) values; the checks off, as documented."""
    with value_checks(False):
        return extract_texture_maps(images.float(), verts.float(), faces,
                                    _cast(cam, torch.float32), atlas)


@pytest.mark.parametrize("dtype", HALF)
@pytest.mark.parametrize("pinhole", [False, True])
def test_half_maps_equal_the_float32_path_on_the_same_values(scene, dtype, pinhole):
    images, verts, faces, cam, atlas = scene
    if pinhole:
        cam = cam.to_pinhole(80.0, (64, 64))
    images, verts, cam = images.to(dtype), verts.to(dtype), _cast(cam, dtype)
    maps = extract_texture_maps(images, verts, faces, cam, atlas)
    ref = _float32_reference(images, verts, faces, cam, atlas)
    assert maps.texture.dtype == maps.visibility.dtype == dtype
    assert ref.visibility.sum() > 500
    assert torch.equal(maps.visibility, ref.visibility.to(dtype))
    assert torch.equal(maps.texture, ref.texture.to(dtype))
    mapped = TextureMapper(faces, atlas)(images, verts, cam)
    assert torch.equal(mapped.visibility, maps.visibility)
    assert torch.equal(mapped.texture, maps.texture)


def test_float16_visibility_agrees_with_float64(scene):
    # the reproducer: 677 of 1924 visible texels differed before
    images, verts, faces, cam, atlas = scene
    full = extract_texture_maps(images, verts, faces, cam, atlas)
    half = extract_texture_maps(images.half(), verts.half(), faces, cam.to(dtype=torch.float16),
                                atlas)
    assert int(full.visibility.sum()) == 1924
    assert int((half.visibility.double() != full.visibility).sum()) == 0


@pytest.mark.parametrize("dtype", HALF)
def test_half_maps_are_differentiable_in_their_dtype(scene, dtype):
    images, verts, faces, cam, atlas = scene
    images = images.to(dtype).requires_grad_(True)
    verts = verts.to(dtype).requires_grad_(True)
    maps = extract_texture_maps(images, verts, faces, cam.to(dtype=dtype), atlas)
    (maps.texture * maps.visibility).float().sum().backward()
    assert verts.grad.dtype == images.grad.dtype == dtype
    assert torch.isfinite(verts.grad.float()).all() and verts.grad.abs().sum() > 0


def _texel_scene(scene, dtype, perspective):
    _, verts, faces, cam, atlas = scene
    size = (64, 64)
    if perspective:
        cam = cam.to_pinhole(80.0, size)
    _, texel_faces, bary = atlas.texels()
    screen, _ = screen_vertices_for(verts, cam, size)
    texels, _ = screen_vertices_for(texel_points(verts, faces, texel_faces, bary), cam, size)
    tol = torch.tensor([1e-2, 3e-2], dtype=dtype)
    return texels.to(dtype), screen.to(dtype), faces, tol, size


@pytest.mark.parametrize("dtype", HALF)
@pytest.mark.parametrize("perspective", [False, True])
def test_half_texel_occlusion_equals_the_float32_call(scene, dtype, perspective):
    texels, screen, faces, tol, size = _texel_scene(scene, dtype, perspective)
    fast = texel_occlusion(texels, screen, faces, tol, size, perspective)
    assert fast.any() and not fast.all()
    assert torch.equal(fast, texel_occlusion(texels.float(), screen.float(), faces, tol.float(),
                                             size, perspective))


@pytest.mark.parametrize("perspective", [False, True])
def test_float16_texel_occlusion_equals_the_naive_float64_loop(scene, perspective):
    # (bfloat16's grid, 1/128 relative, puts texels exactly on edges, where float32 and
    # float64 arithmetic can round either way: the float32 answer is the contract there.)
    texels, screen, faces, tol, size = _texel_scene(scene, torch.float16, perspective)
    fast = texel_occlusion(texels, screen, faces, tol, size, perspective)
    slow = texel_occlusion_naive(texels, screen, faces, tol, size, perspective)
    assert slow.any() and not slow.all()
    assert torch.equal(fast, slow)


@pytest.mark.parametrize("dtype", HALF)
def test_half_sample_equals_the_forward_texture(scene, dtype):
    images, verts, faces, cam, atlas = scene
    images, verts, cam = images.to(dtype), verts.to(dtype), cam.to(dtype=dtype)
    mapper = TextureMapper(faces, atlas)
    assert torch.equal(mapper.sample(images, verts, cam), mapper(images, verts, cam).texture)


def test_a_mapper_cast_to_half_keeps_its_texels_on_their_faces(scene):
    # .half() rounds the barycentric buffer too; its rows are renormalised in float32
    images, verts, faces, cam, atlas = scene
    images, verts, cam = images.half(), verts.half(), cam.to(dtype=torch.float16)
    full = TextureMapper(faces, atlas)(images, verts, cam)
    cast = TextureMapper(faces, atlas).half()
    assert cast.texel_bary.dtype == torch.float16
    maps = cast(images, verts, cam)
    assert int(full.visibility.sum()) == 1924
    assert int((maps.visibility != full.visibility).sum()) == 0
    torch.testing.assert_close(maps.texture, full.texture, atol=2e-3, rtol=0)
