import cv2
import numpy as np
import pytest
import torch
import trimesh

from kornia_tpose.core.check import ShapeError
from kornia_tpose.render import colorize_parts, export_textured_mesh, image_to_uint8, save_image


def test_convention_saved_png_is_bgr_uint8(tmp_path):
    image = torch.zeros(3, 2, 3)
    image[0, 0, 0] = 1.0  # red top-left
    image[2, 1, 2] = 0.5  # half blue bottom-right
    path = save_image(tmp_path / "sub" / "x.png", image)
    read = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    assert read.dtype == np.uint8 and read.shape == (2, 3, 3)
    assert read[0, 0].tolist() == [0, 0, 255] and read[1, 2].tolist() == [128, 0, 0]
    grey = save_image(tmp_path / "g.png", torch.full((4, 5), 2.0))  # clipped to 1
    assert (cv2.imread(str(grey), cv2.IMREAD_UNCHANGED) == 255).all()


def test_image_checks():
    with pytest.raises(ValueError, match="image: expected 1 or 3 channels"):
        image_to_uint8(torch.zeros(2, 4, 4))
    with pytest.raises(TypeError, match="image"):
        image_to_uint8(torch.zeros(3, 4, 4, dtype=torch.uint8))
    with pytest.raises(ValueError, match="labels"):
        colorize_parts(torch.tensor([[7]]))
    assert colorize_parts(torch.zeros(2, 3, dtype=torch.int64)).shape == (3, 2, 3)


@pytest.mark.parametrize("image", [torch.zeros(3, 0, 4), torch.zeros(0, 5),
                                   np.zeros((0, 4, 3), np.uint8)])
def test_empty_images_are_named_not_blamed_on_the_format(tmp_path, image):
    # OpenCV refuses to encode them, which read as "unknown format '.png'"
    with pytest.raises(ShapeError, match=r"^image: expected at least 1 x 1 pixels"):
        save_image(tmp_path / "x.png", image)
    assert not (tmp_path / "x.png").exists()


def test_exported_obj_reloads_with_the_same_geometry_and_texture(tmp_path):
    gen = torch.Generator().manual_seed(0)
    box = trimesh.creation.box()
    vertices = torch.from_numpy(box.vertices).float()
    faces = torch.from_numpy(box.faces).long()
    # A seam: every face corner has its own UV (more UVs than vertices).
    uv = torch.rand(faces.numel(), 2, generator=gen)
    uv_faces = torch.arange(faces.numel()).view(-1, 3)
    texture = torch.rand(3, 16, 24, generator=gen)
    path = export_textured_mesh(tmp_path / "mesh.obj", vertices, faces, uv, uv_faces, texture)
    assert path.with_suffix(".mtl").exists()
    loaded = trimesh.load(path, process=False)
    np.testing.assert_allclose(loaded.vertices[loaded.faces], vertices[faces].numpy(), atol=1e-6)
    np.testing.assert_allclose(loaded.visual.uv[loaded.faces], uv[uv_faces].numpy(), atol=1e-6)
    image = np.asarray(loaded.visual.material.image.convert("RGB"))
    assert image.shape == (16, 24, 3)
    expected = image_to_uint8(texture)[..., ::-1]  # back to RGB
    np.testing.assert_array_equal(image, expected)


def test_export_checks(tmp_path):
    v, f = torch.rand(3, 3), torch.tensor([[0, 1, 2]])
    with pytest.raises(ValueError, match="path"):
        export_textured_mesh(tmp_path / "m.ply", v, f, torch.rand(3, 2), f, torch.rand(3, 4, 4))
    with pytest.raises(ShapeError, match="uv_faces"):
        export_textured_mesh(tmp_path / "m.obj", v, f, torch.rand(3, 2), f[:, :2],
                             torch.rand(3, 4, 4))
