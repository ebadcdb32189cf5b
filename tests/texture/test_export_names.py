"""export_textured_mesh: every mesh keeps its own .mtl and texture image."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from kornia_tpose.render.io import export_textured_mesh

V = torch.tensor([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])
F = torch.tensor([[0, 1, 2]])
UV = torch.tensor([[0.0, 0], [1, 0], [0, 1]])


def _record(path: Path, key: str) -> str:
    """The argument of the first ``key`` record of an OBJ / MTL text file."""
    for line in path.read_text().splitlines():
        if line.split()[:1] == [key]:
            return line.split(None, 1)[1].strip()
    raise AssertionError(f"{path} has no {key} record")


def _texture_of(obj: Path) -> np.ndarray:
    """The texture image an .obj shows, following mtllib -> map_Kd as a viewer does."""
    mtl = obj.parent / _record(obj, "mtllib")
    image = cv2.imread(str(obj.parent / _record(mtl, "map_Kd")))
    assert image is not None
    return image


def test_two_meshes_in_one_folder_keep_their_textures(tmp_path):
    a = export_textured_mesh(tmp_path / "a.obj", V, F, UV, F, torch.zeros(3, 4, 4))
    b = export_textured_mesh(tmp_path / "b.obj", V, F, UV, F, torch.ones(3, 4, 4))
    assert (_texture_of(a) == 0).all()  # a still shows its black texture
    assert (_texture_of(b) == 255).all()
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "a.mtl", "a.obj", "a.png", "b.mtl", "b.obj", "b.png"]
    assert _record(a, "usemtl") == _record(tmp_path / "a.mtl", "newmtl")


def test_reexport_replaces_only_its_own_texture(tmp_path):
    red = torch.zeros(3, 2, 2)
    red[0] = 1.0
    export_textured_mesh(tmp_path / "a.obj", V, F, UV, F, torch.zeros(3, 2, 2))
    export_textured_mesh(tmp_path / "b.obj", V, F, UV, F, red)
    export_textured_mesh(tmp_path / "a.obj", V, F, UV, F, torch.ones(3, 2, 2))
    assert (_texture_of(tmp_path / "a.obj") == 255).all()
    # OpenCV reads BGR: the red texture of b is untouched
    assert (_texture_of(tmp_path / "b.obj") == [0, 0, 255]).all()


def test_name_with_white_space_refused_before_writing(tmp_path):
    with pytest.raises(ValueError, match="white space"):
        export_textured_mesh(tmp_path / "my mesh.obj", V, F, UV, F, torch.ones(3, 2, 2))
    assert list(tmp_path.iterdir()) == []


def test_unrelated_image_of_the_mesh_name_not_replaced(tmp_path):
    photo = tmp_path / "a.png"
    cv2.imwrite(str(photo), np.full((2, 2, 3), 7, np.uint8))
    with pytest.raises(FileExistsError, match=r"a\.png, which exists and is not"):
        export_textured_mesh(tmp_path / "a.obj", V, F, UV, F, torch.ones(3, 2, 2))
    assert (cv2.imread(str(photo)) == 7).all()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.png"]
