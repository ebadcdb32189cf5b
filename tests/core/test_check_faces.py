"""check_faces and the functions that use it instead of hand-written face checks."""

import re

import numpy as np
import pytest
import torch

from kornia_tpose.core.check import ShapeError, check_faces, value_checks
from kornia_tpose.geometry import WeakPerspectiveCamera
from kornia_tpose.render import export_textured_mesh, rasterize, render_mesh
from kornia_tpose.texture import UVAtlas
from kornia_tpose.texture.visibility import texel_occlusion

FACES = torch.tensor([[0, 1, 2], [0, 2, 3]])


def test_valid_faces_give_their_count():
    assert check_faces(FACES, 4) == 2
    assert check_faces(FACES, 100, "mesh") == 2
    assert check_faces(torch.zeros(0, 3, dtype=torch.int64), 0) == 0  # no faces at all


@pytest.mark.parametrize("faces, n, error, message", [
    (FACES.int(), 4, TypeError, "f: expected dtype torch.int64, got torch.int32"),
    (FACES.double(), 4, TypeError, "f: expected dtype torch.int64, got torch.float64"),
    (FACES.numpy(), 4, TypeError, "f: expected a torch.Tensor, got ndarray"),
    (FACES[:, :2], 4, ShapeError, "f: expected shape (F, 3), got (2, 2)"),
    (FACES[None], 4, ShapeError, "f: expected shape (F, 3), got (1, 2, 3)"),
    (FACES, 3, ValueError,
     "f: expected vertex indices in [0, 2] (of 3 vertices), got values in [0, 3]"),
    (FACES - 1, 4, ValueError,
     "f: expected vertex indices in [0, 3] (of 4 vertices), got values in [-1, 2]"),
    (FACES, 0, ValueError, "f: expected no faces (there are no vertices), got 2"),
    (FACES, -1, ValueError, "num_vertices: expected an int >= 0, got -1"),
    (FACES, 4.0, ValueError, "num_vertices: expected an int >= 0, got 4.0"),
])
def test_bad_faces_are_refused_naming_the_argument(faces, n, error, message):
    with pytest.raises(error, match="^" + re.escape(message) + "$"):
        check_faces(faces, n, "f")


def test_the_index_range_is_checked_with_the_value_checks_off():
    # out-of-range indices would fail inside index_select (or abort a CUDA process)
    with value_checks(False), pytest.raises(ValueError, match=r"^faces: expected vertex"):
        check_faces(FACES + 10, 4)


def test_texel_occlusion_refuses_faces_out_of_range():
    # it used to check only the dtype: an index past the last vertex raised from
    # index_select without naming the argument
    screen = torch.rand(1, 4, 3) * 8
    with pytest.raises(ValueError, match=r"^faces: expected vertex indices in \[0, 3\]"):
        texel_occlusion(screen, screen, FACES + 1, torch.tensor([1e-3]), (8, 8))


def test_rasterize_and_render_share_the_message():
    screen = torch.rand(1, 4, 3) * 8
    message = r"^faces: expected vertex indices in \[0, 3\] \(of 4 vertices\), got values in"
    with pytest.raises(ValueError, match=message):
        rasterize(screen, FACES + 1, (8, 8))
    cam = WeakPerspectiveCamera(torch.ones(1), torch.zeros(1, 2))
    verts = torch.rand(1, 4, 3) - 0.5
    with pytest.raises(ValueError, match=r"^uv_faces: expected vertex indices in \[0, 2\]"):
        render_mesh(verts, FACES, cam, (8, 8), texture=torch.rand(1, 3, 4, 4),
                    uv=torch.rand(3, 2), uv_faces=FACES)


def test_atlas_and_obj_export_check_both_face_sets(tmp_path):
    uv = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    with pytest.raises(ValueError, match=r"^uv_faces: expected vertex indices in \[0, 3\]"):
        UVAtlas.from_arrays(uv, FACES.numpy() + 1, 8, cache=False)
    verts = torch.rand(4, 3)
    uv_t = torch.from_numpy(uv)
    texture = torch.rand(3, 4, 4)
    path = tmp_path / "m.obj"
    with pytest.raises(TypeError, match=r"^faces: expected dtype torch.int64"):
        export_textured_mesh(path, verts, FACES.int(), uv_t, FACES, texture)
    with pytest.raises(ValueError, match=r"^faces: expected vertex indices in \[0, 2\]"):
        export_textured_mesh(path, verts[:3], FACES, uv_t, FACES, texture)
    with pytest.raises(ValueError, match=r"^uv_faces: expected vertex indices in \[0, 2\]"):
        export_textured_mesh(path, verts, FACES, uv_t[:3], FACES, texture)
    assert not path.exists()
