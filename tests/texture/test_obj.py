import numpy as np
import pytest
import trimesh
from texture_meshes import uv_sphere, write_obj

from kornia_tpose.texture import load_uv_obj


def test_load_uv_obj_keeps_vertex_order_and_seams(tmp_path):
    verts, faces, uv, uv_faces = uv_sphere()
    # shuffle the vertex order so that any reordering by a loader would show
    perm = np.random.default_rng(0).permutation(len(verts))
    inverse = np.argsort(perm)
    verts, faces = verts[perm], inverse[faces]
    path = write_obj(tmp_path / "sphere.obj", verts, uv, faces, uv_faces)
    layout = load_uv_obj(path)
    assert len(layout.uv) > len(layout.vertices)  # seams: more vt than v
    np.testing.assert_array_equal(layout.faces, faces)
    np.testing.assert_array_equal(layout.uv_faces, uv_faces)
    np.testing.assert_allclose(layout.vertices, verts, rtol=0, atol=1e-15)
    np.testing.assert_allclose(layout.uv, uv, rtol=0, atol=1e-15)
    # trimesh, told to keep the order, agrees on positions and faces (not on seams)
    mesh = trimesh.load(path, process=False, maintain_order=True)
    np.testing.assert_allclose(mesh.vertices, layout.vertices, atol=1e-12)
    np.testing.assert_array_equal(mesh.faces, layout.faces)
    assert len(mesh.visual.uv) == len(mesh.vertices) < len(layout.uv)


def test_load_uv_obj_polygons_negative_indices_and_comments(tmp_path):
    text = (
        "# a quad\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\n"
        "vt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nvn 0 0 1\n"
        "g quad\nusemtl none\nf -4/-4/1 -3/-3/1 -2/-2/1 -1/-1/1  # trailing comment\n"
    )
    path = tmp_path / "quad.obj"
    path.write_text(text)
    layout = load_uv_obj(path)
    assert layout.faces.tolist() == [[0, 1, 2], [0, 2, 3]]
    assert layout.uv_faces.tolist() == [[0, 1, 2], [0, 2, 3]]
    assert layout.uv.dtype == np.float64 and layout.faces.dtype == np.int64


@pytest.mark.parametrize(
    "body, match",
    [
        ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", "no texture coordinate"),
        ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1//1 2//1 3//1\n", "no texture coordinate"),
        ("v 0 0 0\nvt 0 0\nf 1/1 2/1 3/1\n", "vertex index 2 out of range"),
        ("v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\n", "at least one face"),
    ],
)
def test_load_uv_obj_errors(tmp_path, body, match):
    path = tmp_path / "bad.obj"
    path.write_text(body)
    with pytest.raises(ValueError, match=match):
        load_uv_obj(path)


def test_layout_digest_changes_with_uv(tmp_path):
    verts, faces, uv, uv_faces = uv_sphere()
    a = load_uv_obj(write_obj(tmp_path / "a.obj", verts, uv, faces, uv_faces))
    uv2 = uv.copy()
    uv2[0, 0] += 1e-6
    b = load_uv_obj(write_obj(tmp_path / "b.obj", verts, uv2, faces, uv_faces))
    assert a.digest() != b.digest()
    assert a.digest() == load_uv_obj(tmp_path / "a.obj").digest()
