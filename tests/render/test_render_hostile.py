"""Hostile inputs of the renderer: non-finite meshes and cameras, channels-last
textures and backgrounds, an empty batch (issue 14)."""

import math

import pytest
import torch

from kornia_tpose.core.check import ShapeError, ValueCheckError, value_checks
from kornia_tpose.geometry import WeakPerspectiveCamera
from kornia_tpose.render import Lighting, MeshRenderer, rasterize_mesh, render_mesh

FACES = torch.tensor([[0, 1, 2], [0, 2, 3]])
UV = torch.tensor([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])


def _quad(batch=2):
    v = torch.tensor([[-0.8, -0.8, 0.0], [0.8, -0.8, 0.0], [0.8, 0.8, 0.2], [-0.8, 0.8, 0.1]])
    return v[None].repeat(batch, 1, 1)


def _camera(batch=2):
    return WeakPerspectiveCamera(torch.ones(batch), torch.zeros(batch, 2))


COLOURS = {
    "face": lambda b: {"face_colors": torch.ones(2, 3)},
    "vertex": lambda b: {"vertex_colors": torch.ones(b, 4, 3)},
    "texture": lambda b: {"texture": torch.rand(1, 3, 8, 8), "uv": UV, "uv_faces": FACES},
}


@pytest.mark.parametrize("colour", COLOURS)
@pytest.mark.parametrize("value", [math.nan, math.inf])
def test_non_finite_vertices_are_refused(colour, value):
    v = _quad()
    v[1, 2, 0] = value
    with pytest.raises(ValueCheckError, match=r"^vertices: expected finite values"):
        render_mesh(v, FACES, _camera(), (6, 6), **COLOURS[colour](2))
    with pytest.raises(ValueCheckError, match=r"^vertices: expected finite values"):
        MeshRenderer((6, 6))(v, FACES, _camera(), **COLOURS[colour](2))
    with pytest.raises(ValueCheckError, match=r"^vertices: expected finite values"):
        rasterize_mesh(v, FACES, _camera(), (6, 6))
    with value_checks(False):  # off: the rasterizer skips the non-finite face
        assert render_mesh(v, FACES, _camera(), (6, 6), **COLOURS[colour](2)).mask[0].sum() > 0


@pytest.mark.parametrize("make", [
    lambda: WeakPerspectiveCamera(torch.tensor([1.0, 0.0]), torch.zeros(2, 2)),
    lambda: WeakPerspectiveCamera(torch.ones(2), torch.zeros(2, 2), torch.zeros(2, 3, 3)),
])
def test_bad_cameras_are_refused_when_built(make):
    with pytest.raises(ValueCheckError, match=r"^(scale|rotation): expected"):
        make()


def test_cameras_built_without_checks_are_still_refused_by_the_renderer():
    with value_checks(False):
        cam = WeakPerspectiveCamera(torch.tensor([1.0, 0.0]), torch.zeros(2, 2))
    with pytest.raises(ValueCheckError, match=r"^camera.scale: expected positive"):
        render_mesh(_quad(), FACES, cam, (6, 6), face_colors=torch.ones(2, 3))
    with pytest.raises(ValueCheckError, match=r"^camera.scale: expected positive"):
        rasterize_mesh(_quad(), FACES, cam, (6, 6))


def test_channels_last_texture_and_background_are_refused_saying_so():
    with pytest.raises(ShapeError, match=r"^texture: expected channels first.*channels-last"):
        render_mesh(_quad(), FACES, _camera(), (6, 6), texture=torch.rand(1, 8, 8, 3), uv=UV,
                    uv_faces=FACES)
    with pytest.raises(ShapeError, match=r"^background: expected channels first"):
        render_mesh(_quad(), FACES, _camera(), (6, 6), face_colors=torch.ones(2, 3),
                    background=torch.rand(2, 6, 6, 3))


@pytest.mark.parametrize("colour", COLOURS)
@pytest.mark.parametrize("lighting", [None, Lighting()])
def test_empty_batch_gives_empty_outputs(colour, lighting):
    out = render_mesh(_quad(0), FACES, _camera(0), (5, 7), lighting=lighting,
                      vertex_parts=torch.zeros(4, dtype=torch.int64), **COLOURS[colour](0))
    assert out.image.shape == (0, 3, 5, 7) and out.mask.shape == (0, 1, 5, 7)
    assert out.depth.shape == (0, 1, 5, 7) and out.part_labels.shape == (0, 5, 7)
    assert rasterize_mesh(_quad(0), FACES, _camera(0), (5, 7)).pix_to_face.shape == (0, 5, 7)


@pytest.mark.parametrize("batch", [1, 3])
def test_per_image_tensors_of_another_batch_name_the_batches_allowed(batch):
    # the reproducer: a batch of 1 said "texture: expected a batch of 1 or 1, got 2"
    allowed = "1" if batch == 1 else f"1 or {batch}"
    v, cam = _quad(batch), _camera(batch)
    texture = {"texture": torch.rand(2, 3, 8, 8), "uv": UV, "uv_faces": FACES}
    with pytest.raises(ValueError, match=rf"^texture: expected a batch of {allowed}, got 2$"):
        render_mesh(v, FACES, cam, (6, 6), **texture)
    with pytest.raises(ValueError, match=rf"^background: expected a batch of {allowed}, got 2$"):
        render_mesh(v, FACES, cam, (6, 6), face_colors=torch.ones(2, 3),
                    background=torch.zeros(2, 3, 6, 6))
    with pytest.raises(ValueError, match=r"^lighting.direction: expected \(3,\) or one direction "
                       rf"per image \({allowed}, 3\), got \(2, 3\)$"):
        render_mesh(v, FACES, cam, (6, 6), face_colors=torch.ones(2, 3),
                    lighting=Lighting(direction=torch.tensor([[0.0, 0.0, -1.0]]).repeat(2, 1)))
