"""UVAtlas.from_layout and TextureMapper.from_layout: the layout -> atlas -> mapper recipe
in one place, equal to the recipe written out, the layout's faces enforced."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from kornia_tpose.body.synthetic import synthetic_smpl, write_synthetic_model
from kornia_tpose.texture import TextureMapper, UVAtlas, UVLayout, load_uv_obj


@pytest.fixture(scope="module")
def obj_file(tmp_path_factory):
    return write_synthetic_model(tmp_path_factory.mktemp("model")).obj


def _layout(uv_faces=((0, 1, 2), (0, 2, 3)), faces=((0, 1, 2), (0, 2, 3))):
    """A unit square of two triangles, its UV the square itself (no cache sharing)."""
    return UVLayout(uv=np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]),
                    uv_faces=np.array(uv_faces, dtype=np.int64),
                    faces=np.array(faces, dtype=np.int64), vertices=np.zeros((4, 3)))


@pytest.mark.parametrize("resolution", [1, 7, 16])
def test_atlas_from_layout_is_the_atlas_of_the_layouts_arrays(resolution):
    layout = _layout()
    got = UVAtlas.from_layout(layout, resolution, cache=False)
    want = UVAtlas.from_arrays(layout.uv, layout.uv_faces, resolution, faces=layout.faces,
                               cache=False)
    for name in ("face_index", "bary", "valid", "faces"):
        assert torch.equal(getattr(got, name), getattr(want, name)), name
    assert got.resolution == resolution and got.digest == layout.digest()
    # texel centres on the square's diagonal u = v: on face 0 or 1, never outside
    assert bool(got.valid.all())


def test_atlas_from_layout_names_the_obj_and_refuses_other_faces(obj_file):
    layout = load_uv_obj(obj_file)
    atlas = UVAtlas.from_layout(layout, 8)
    assert atlas.source == str(obj_file)
    assert UVAtlas.from_layout(layout, 8) is atlas  # cached like from_arrays
    flipped = torch.from_numpy(layout.faces[:, [0, 2, 1]].copy())
    with pytest.raises(ValueError, match=f"faces: .*{obj_file.name}|{obj_file.name}.*faces"):
        atlas.check_faces(flipped)


@pytest.mark.parametrize("bad", [None, ("uv", "uv_faces"), {"uv": 1}])
def test_from_layout_refuses_what_is_no_layout(bad):
    for build in (UVAtlas.from_layout, TextureMapper.from_layout):
        with pytest.raises(TypeError, match=f"^layout: expected a UVLayout .*got "
                                            f"{type(bad).__name__}$"):
            build(bad, 8)


def test_mapper_from_layout_is_the_mapper_of_the_recipe(obj_file):
    body = synthetic_smpl()
    layout = load_uv_obj(obj_file)
    atlas = UVAtlas.from_arrays(layout.uv, layout.uv_faces, 16, faces=layout.faces)
    want = TextureMapper(body.faces, atlas, depth_tolerance=2e-4, min_cos_angle=0.1, erode=1)
    for got in (TextureMapper.from_layout(layout, 16, faces=body.faces, depth_tolerance=2e-4,
                                          min_cos_angle=0.1, erode=1),
                TextureMapper.from_layout(layout, 16, depth_tolerance=2e-4,
                                          min_cos_angle=0.1, erode=1)):
        for name in ("faces", "texel_index", "texel_faces", "texel_bary"):
            assert torch.equal(getattr(got, name), getattr(want, name)), name
        assert (got.resolution, got.depth_tolerance, got.min_cos_angle, got.erode) == (
            16, 2e-4, 0.1, 1)


def test_mapper_from_layout_refuses_faces_that_are_not_the_layouts():
    layout = _layout()
    with pytest.raises(ValueError, match="the same vertices in the opposite winding"):
        TextureMapper.from_layout(layout, 8, faces=torch.tensor([[0, 2, 1], [0, 2, 3]]))
    with pytest.raises(ValueError, match="faces"):
        TextureMapper.from_layout(layout, 8, faces=torch.tensor([[0, 1, 2]]))
    with pytest.raises(ValueError, match="^resolution: expected a positive int"):
        TextureMapper.from_layout(layout, 0)
