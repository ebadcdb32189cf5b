"""TextureMapper.sample: the differentiable half of the extraction, without the visibility."""

import cv2
import numpy as np
import pytest
import torch
from texture_scenes import camera, two_spheres

from kornia_tpose.core.check import ShapeError
from kornia_tpose.geometry import WeakPerspectiveCamera
from kornia_tpose.texture import TextureMapper, UVAtlas


@pytest.fixture(scope="module")
def mapper():
    verts, faces, uv, uv_faces = two_spheres(8, 12)
    atlas = UVAtlas.from_arrays(uv, uv_faces, 32, faces=faces)
    return torch.from_numpy(verts), atlas, TextureMapper(torch.from_numpy(faces), atlas)


def _images(batch, size, dtype=torch.float64, seed=0):
    g = torch.Generator().manual_seed(seed)
    return torch.rand(batch, 3, *size, generator=g, dtype=torch.float64).to(dtype)


def _cameras(kind, batch, size):
    cam = camera(7, batch=batch)
    return cam if kind == "weak" else cam.to_pinhole(3.0 * size[1], size)


@pytest.mark.parametrize("kind", ["weak", "pinhole"])
def test_sample_is_forward_texture_values_and_gradients(mapper, kind):
    verts, _, module = mapper
    size = (40, 48)
    images = _images(2, size).requires_grad_(True)
    v = (verts[None].repeat(2, 1, 1) + 0.01 * torch.randn(
        2, 1, 3, generator=torch.Generator().manual_seed(1), dtype=torch.float64)
         ).requires_grad_(True)
    cam = _cameras(kind, 2, size)
    weights = torch.rand(2, 3, 32, 32, generator=torch.Generator().manual_seed(2),
                         dtype=torch.float64)
    results = []
    for texture in (lambda: module.sample(images, v, cam),
                    lambda: module(images, v, cam).texture):
        out = texture()
        results.append((out.detach(), *torch.autograd.grad((out * weights).sum(), [images, v])))
    assert results[0][0].abs().sum() > 0 and results[0][2].abs().sum() > 0
    for a, b in zip(*results):
        assert torch.equal(a, b)


def test_sample_equals_cv2_remap_at_the_texels_projected_by_hand(mapper):
    verts, atlas, module = mapper
    size = (36, 52)
    picture = np.random.default_rng(0).uniform(0, 1, (*size, 3)).astype(np.float32)
    images = torch.from_numpy(picture).permute(2, 0, 1)[None]
    cam = camera(3).to(dtype=torch.float32)
    got = module.sample(images, verts[None].float(), cam)[0].reshape(3, -1)
    # texel points by a barycentric loop, x = s R X + t, then OpenCV pixels
    flat, texel_faces, bary = (t.numpy() for t in atlas.texels())
    faces, vertices = module.faces.numpy(), verts.numpy()
    points = np.einsum("mk,mkc->mc", bary, vertices[faces[texel_faces]])
    rotation = cam.rotation[0].double().numpy()
    xy = float(cam.scale[0]) * (points @ rotation.T)[:, :2] + cam.translation[0].double().numpy()
    u = ((xy[:, 0] + 1) * size[1] / 2 - 0.5).astype(np.float32)
    v = ((xy[:, 1] + 1) * size[0] / 2 - 0.5).astype(np.float32)
    want = cv2.remap(picture, u[None], v[None], cv2.INTER_LINEAR,
                     borderMode=cv2.BORDER_CONSTANT, borderValue=0)[0]
    inside = (u >= 0) & (u <= size[1] - 1) & (v >= 0) & (v <= size[0] - 1)
    assert inside.sum() > 100
    np.testing.assert_allclose(got[:, flat].T.numpy()[inside], want[inside], rtol=0, atol=1e-4)
    off_atlas = np.ones(32 * 32, bool)
    off_atlas[flat] = False
    assert torch.all(got[:, torch.from_numpy(off_atlas)] == 0)


def test_sample_of_an_empty_batch_is_empty_and_on_the_graph(mapper):
    verts, _, module = mapper
    images = torch.zeros(0, 3, 16, 16, dtype=torch.float64, requires_grad=True)
    cam = WeakPerspectiveCamera(torch.ones(0, dtype=torch.float64),
                                torch.zeros(0, 2, dtype=torch.float64))
    out = module.sample(images, verts[None][:0], cam)
    assert out.shape == (0, 3, 32, 32) and out.requires_grad


def test_sample_checks_its_inputs_like_forward(mapper):
    verts, _, module = mapper
    images, v = _images(2, (40, 48)), verts[None].repeat(2, 1, 1)
    with pytest.raises(ShapeError, match=r"^images: expected channels first"):
        module.sample(images.permute(0, 2, 3, 1), v, camera(1, batch=2))
    with pytest.raises(ShapeError, match=r"^camera: expected a batch of 2 cameras, got 3"):
        module.sample(images, v, camera(1, batch=3))
    with pytest.raises(ShapeError, match=r"^camera: expected a PinholeCamera of height 40"):
        module.sample(images, v, camera(1, batch=2).to_pinhole(100.0, (48, 48)))
    with pytest.raises(TypeError, match=r"^camera: expected a kornia_tpose.geometry"):
        module.sample(images, v, camera(1, batch=2).to_vector())
    with pytest.raises(TypeError, match=r"^vertices: expected dtype torch.float64"):
        module.sample(images, v.float(), camera(1, batch=2))
