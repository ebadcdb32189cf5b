import numpy as np
import pytest
import torch

from kornia_tpose.texture import UVAtlas
from kornia_tpose.training.synthetic.clothing import clothing_texture


@pytest.fixture(scope="module")
def setup(synthetic_body_and_layout):
    body, layout = synthetic_body_and_layout
    atlas = UVAtlas.from_arrays(layout.uv, layout.uv_faces, 48, faces=layout.faces)
    rest = body(pose=torch.zeros(1, 24, 3)).vertices[0]
    return body, atlas, rest


def _draw(setup, seed):
    body, atlas, rest = setup
    return clothing_texture(atlas, rest, body.faces, body.lbs_weights,
                            torch.Generator().manual_seed(seed))


def test_shape_range_and_off_atlas_zero(setup):
    _, atlas, _ = setup
    tex = _draw(setup, 0)
    assert tex.shape == (3, 48, 48) and tex.dtype == torch.float32
    assert tex.min() >= 0 and tex.max() <= 1
    assert torch.equal(tex[:, ~atlas.valid], torch.zeros(3, int((~atlas.valid).sum())))
    # no denormals
    nonzero = tex[tex != 0]
    assert (nonzero.abs() >= 1e-9).all()


def test_deterministic_and_subjects_differ(setup):
    assert torch.equal(_draw(setup, 3), _draw(setup, 3))
    assert not torch.equal(_draw(setup, 3), _draw(setup, 4))


def test_shoes_are_one_colour_and_clothes_are_patterned(setup):
    body, atlas, _ = setup
    flat, faces, bary = atlas.texels()
    weights = (bary.double()[:, :, None] * body.lbs_weights.double()[body.faces[faces]]).sum(1)
    joint = weights.argmax(-1)
    tex = _draw(setup, 1).reshape(3, -1)[:, flat]
    feet = (joint == 10) | (joint == 11)
    assert tex[:, feet].std(dim=1).max() < 1e-6
    # torso (spine joints): two colours (pattern), not one and not noise
    torso = joint == 6
    colours = np.unique(np.round(tex[:, torso].T.numpy(), 5), axis=0)
    assert 2 <= len(colours) <= 2
