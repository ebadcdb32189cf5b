"""A UV layout is used only with its own faces; atlas files are read and written as named.

The atlas's barycentric coordinates weigh the corners of the layout's faces: a body
whose faces are the same triangles in another order, or with their corners rotated,
would get texels on other triangles or texture coordinates on other vertices.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from kornia_tpose.body.synthetic import synthetic_smpl, write_synthetic_model
from kornia_tpose.core.check import ShapeError
from kornia_tpose.texture import TextureMapper, UVAtlas, clear_atlas_cache, load_uv_obj
from tests.texture.texture_meshes import uv_sphere, write_obj


@pytest.fixture
def sphere():
    verts, faces, uv, uv_faces = uv_sphere(6, 8)
    return verts, np.asarray(faces, dtype=np.int64), uv, np.asarray(uv_faces, dtype=np.int64)


def _faces(array):
    return torch.from_numpy(np.ascontiguousarray(array, dtype=np.int64))


def test_own_faces_accepted(tmp_path, sphere):
    verts, faces, uv, uv_faces = sphere
    path = write_obj(tmp_path / "s.obj", verts, uv, faces, uv_faces)
    mapper = TextureMapper(_faces(faces), UVAtlas.from_obj(path, 16))
    assert mapper.texel_index.numel() > 0


def test_faces_in_another_order_refused(tmp_path, sphere):
    verts, faces, uv, uv_faces = sphere
    order = np.random.default_rng(0).permutation(len(faces))
    path = write_obj(tmp_path / "perm.obj", verts, uv, faces[order], uv_faces[order])
    atlas = UVAtlas.from_obj(path, 16)
    first = int(np.flatnonzero(order != np.arange(len(faces)))[0])
    where = int(np.flatnonzero(order == first)[0])  # the body's face `first` in the file
    with pytest.raises(ValueError, match=rf"perm\.obj.*the first is face {first}: .*"
                       rf"as its face {where}: the faces are in another order"):
        TextureMapper(_faces(faces), atlas)


def test_rotated_corners_refused(tmp_path, sphere):
    # each face's corners rotated with their texture coordinates: a valid layout of
    # the same mesh, but corner k of the atlas is no longer corner k of the body's face
    verts, faces, uv, uv_faces = sphere
    path = write_obj(tmp_path / "rot.obj", verts, uv, np.roll(faces, 1, axis=1),
                     np.roll(uv_faces, 1, axis=1))
    atlas = UVAtlas.from_obj(path, 16)
    with pytest.raises(ValueError, match=r"rot\.obj.*corners rotated.*every differing "
                       r"face is so rotated"):
        TextureMapper(_faces(faces), atlas)


def test_other_triangle_and_winding_named(tmp_path, sphere):
    verts, faces, uv, uv_faces = sphere
    path = write_obj(tmp_path / "s.obj", verts, uv, faces, uv_faces)
    atlas = UVAtlas.from_obj(path, 16)
    flipped = faces.copy()
    flipped[3] = flipped[3, ::-1]
    with pytest.raises(ValueError, match=r"1 of \d+ faces differ, the first is face 3: "
                       r".*opposite winding"):
        atlas.check_faces(_faces(flipped))
    other = faces.copy()
    other[5] = [0, 1, len(verts) - 1]
    with pytest.raises(ValueError, match=r"face 5: .*a triangle the layout does not have"):
        atlas.check_faces(_faces(other))


def test_synthetic_body_with_rotated_obj_refused_naming_file(tmp_path):
    # the fit / demo path: load_uv_obj, then UVAtlas.from_arrays, then TextureMapper
    clear_atlas_cache()
    paths = write_synthetic_model(tmp_path)
    lines = paths.obj.read_text().splitlines()
    rotated = [(" ".join([p[0], p[2], p[3], p[1]]) if p[:1] == ["f"] else line)
               for line in lines for p in [line.split()]]
    bad = tmp_path / "rotated.obj"
    bad.write_text("\n".join(rotated) + "\n")
    body = synthetic_smpl()
    good = load_uv_obj(paths.obj)
    TextureMapper(body.faces, UVAtlas.from_arrays(good.uv, good.uv_faces, 16,
                                                  faces=good.faces))
    layout = load_uv_obj(bad)
    atlas = UVAtlas.from_arrays(layout.uv, layout.uv_faces, 16, faces=layout.faces)
    with pytest.raises(ValueError, match=rf"{bad}.*corners rotated"):
        TextureMapper(body.faces, atlas)


def test_face_count_error_names_the_obj(tmp_path, sphere):
    verts, faces, uv, uv_faces = sphere
    path = write_obj(tmp_path / "fewer.obj", verts, uv, faces[:-4], uv_faces[:-4])
    layout = load_uv_obj(path)
    atlas = UVAtlas.from_arrays(layout.uv, layout.uv_faces, 16, faces=layout.faces)
    with pytest.raises(ShapeError, match=rf"faces: expected \({len(faces) - 4}, 3\) to "
                       rf"match the UV layout of {path}, got \({len(faces)}, 3\)"):
        TextureMapper(_faces(faces), atlas)


def test_save_writes_exactly_the_path_given(tmp_path, sphere):
    _, faces, uv, uv_faces = sphere
    atlas = UVAtlas.from_arrays(uv, uv_faces, 16, faces=faces, cache=False)
    written = atlas.save(tmp_path / "atlas.bin")
    assert written == tmp_path / "atlas.bin"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["atlas.bin"]
    back = UVAtlas.load(tmp_path / "atlas.bin")
    assert torch.equal(back.face_index, atlas.face_index)
    assert torch.equal(back.bary, atlas.bary)
    assert torch.equal(back.faces, _faces(faces))
    with pytest.raises(ValueError, match="atlas.bin.*another order|atlas.bin.*face"):
        back.check_faces(_faces(faces[::-1]))


@pytest.mark.parametrize("damage", ["truncated", "text", "missing_key"])
def test_damaged_atlas_file_named(tmp_path, sphere, damage):
    _, faces, uv, uv_faces = sphere
    good = tmp_path / "good.npz"
    UVAtlas.from_arrays(uv, uv_faces, 16, cache=False).save(good)
    path = tmp_path / "bad.npz"
    if damage == "truncated":
        path.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    elif damage == "text":
        path.write_text("not an atlas\n")
    else:
        with np.load(good) as data:
            np.savez(path, **{k: data[k] for k in data.files if k != "bary"})
    with pytest.raises(ValueError, match=rf"path: {path} is not a readable atlas file"):
        UVAtlas.load(path)
    with pytest.raises(FileNotFoundError, match="atlas file"):
        UVAtlas.load(tmp_path / "none.npz")
