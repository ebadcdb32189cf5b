import numpy as np
import pytest
import torch
import trimesh
from PIL import Image
from texture_meshes import uv_sphere, write_obj

from kornia_tpose.core.check import ShapeError
from kornia_tpose.texture import UVAtlas, clear_atlas_cache, uv_to_texel


def naive_atlas(uv, uv_faces, resolution):
    """Loop over texels and faces: barycentric point-in-triangle test at texel centres."""
    face_index = np.full((resolution, resolution), -1)
    bary = np.zeros((resolution, resolution, 3))
    least = np.full((resolution, resolution), -np.inf)
    for row in range(resolution):
        for col in range(resolution):
            p = np.array([(col + 0.5) / resolution, 1 - (row + 0.5) / resolution])
            for f, (i, j, k) in enumerate(uv_faces):
                a, b, c = uv[i], uv[j], uv[k]
                m = np.array([b - a, c - a]).T
                if abs(np.linalg.det(m)) < 1e-14:
                    continue
                w1, w2 = np.linalg.solve(m, p - a)
                w = np.array([1 - w1 - w2, w1, w2])
                if w.min() > least[row, col]:
                    least[row, col] = w.min()
                    if w.min() >= -1e-12:
                        face_index[row, col], bary[row, col] = f, w
    return face_index, bary, least


@pytest.mark.parametrize("resolution", [16, 37])
def test_atlas_matches_naive_loop(resolution):
    _, faces, uv, uv_faces = uv_sphere(6, 8)
    atlas = UVAtlas.from_arrays(uv, uv_faces, resolution, faces=faces, cache=False)
    face_index, bary, least = naive_atlas(uv, uv_faces, resolution)
    interior = least > 1e-9  # texel centre strictly inside one triangle
    assert interior.mean() > 0.6
    np.testing.assert_array_equal(atlas.face_index.numpy()[interior], face_index[interior])
    np.testing.assert_allclose(atlas.bary.numpy()[interior], bary[interior], atol=1e-9)
    # texels on shared edges: covered, by one of the faces touching them
    np.testing.assert_array_equal(atlas.valid.numpy(), face_index >= 0)
    assert atlas.face_index.dtype == torch.int64 and atlas.bary.dtype == torch.float64


def test_atlas_bary_reproduces_texel_centres():
    # interpolating the UV corners with the atlas's weights gives the texel centre back
    _, faces, uv, uv_faces = uv_sphere(10, 14)
    resolution = 64
    atlas = UVAtlas.from_arrays(uv, uv_faces, resolution, faces=faces, cache=False)
    rows, cols = torch.nonzero(atlas.valid, as_tuple=True)
    f = atlas.face_index[rows, cols]
    w = atlas.bary[rows, cols]
    corners = torch.from_numpy(uv)[torch.from_numpy(uv_faces)[f]]
    got = (w[..., None] * corners).sum(1)
    want = torch.stack([(cols + 0.5) / resolution, 1 - (rows + 0.5) / resolution], -1)
    torch.testing.assert_close(got, want.double(), rtol=0, atol=1e-12)
    assert torch.all(w >= -1e-12) and torch.allclose(w.sum(-1), torch.ones(len(w)).double())
    assert atlas.valid.float().mean() > 0.9  # the sphere's charts cover [0, 1]^2


def test_convention_uv_origin_bottom_left_row0_top():
    # a quad whose UV is its (x, y); texture image top half red, bottom half blue, read
    # by trimesh (as OBJ viewers do). Row 0 of the atlas is the top: v near 1, red.
    uv = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    uv_faces = np.array([[0, 1, 2], [0, 2, 3]])
    resolution = 8
    atlas = UVAtlas.from_arrays(uv, uv_faces, resolution, cache=False)
    assert atlas.valid.all()
    picture = np.zeros((resolution, resolution, 3), np.uint8)
    picture[: resolution // 2] = (255, 0, 0)
    picture[resolution // 2:] = (0, 0, 255)
    f, w = atlas.face_index.reshape(-1), atlas.bary.reshape(-1, 3)
    texel_uv = (w[..., None] * torch.from_numpy(uv)[torch.from_numpy(uv_faces)[f]]).sum(1)
    colours = trimesh.visual.color.uv_to_color(texel_uv.numpy(), Image.fromarray(picture))
    np.testing.assert_array_equal(colours[:, :3].reshape(resolution, resolution, 3), picture)
    # and the helper's formula: texel (row 0, col 0) centre at u = 0.5 / R, v = 1 - 0.5 / R
    centre = torch.tensor([[0.5 / resolution, 1 - 0.5 / resolution]])
    torch.testing.assert_close(uv_to_texel(centre, resolution), torch.zeros(1, 2))


def test_atlas_cache_and_npz_roundtrip(tmp_path):
    clear_atlas_cache()
    verts, faces, uv, uv_faces = uv_sphere(6, 8)
    a = UVAtlas.from_arrays(uv, uv_faces, 32, faces=faces)
    assert UVAtlas.from_arrays(uv, uv_faces, 32, faces=faces) is a
    assert UVAtlas.from_arrays(uv, uv_faces, 16, faces=faces) is not a
    path = write_obj(tmp_path / "s.obj", verts, uv, faces, uv_faces)
    b = UVAtlas.from_obj(path, 32)
    assert b.digest == a.digest  # the OBJ round trip keeps the layout exactly
    a.save(tmp_path / "atlas.npz")
    c = UVAtlas.load(tmp_path / "atlas.npz")
    assert (c.resolution, c.num_faces, c.digest) == (32, len(faces), a.digest)
    torch.testing.assert_close(c.face_index, a.face_index, rtol=0, atol=0)
    torch.testing.assert_close(c.bary, a.bary, rtol=0, atol=0)
    torch.testing.assert_close(c.valid, a.valid)


def test_atlas_errors():
    _, faces, uv, uv_faces = uv_sphere(4, 6)
    with pytest.raises(ShapeError, match="uv_faces"):
        UVAtlas.from_arrays(uv, uv_faces[:, :2], 16)
    with pytest.raises(ShapeError, match="faces"):
        UVAtlas.from_arrays(uv, uv_faces, 16, faces=faces[:-1])
    with pytest.raises(ValueError, match=r"uv_faces: expected vertex indices in \[0, "):
        UVAtlas.from_arrays(uv, uv_faces + len(uv), 16)
    with pytest.raises(ValueError, match="resolution"):
        UVAtlas.from_arrays(uv, uv_faces, 0)
    atlas = UVAtlas.from_arrays(uv, uv_faces, 16)
    with pytest.raises(ShapeError, match=rf"faces: expected \({len(faces)}, 3\)"):
        atlas.check_faces(torch.from_numpy(faces[:-2]))
