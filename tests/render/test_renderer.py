import math

import cv2
import numpy as np
import pytest
import torch

from kornia_tpose.core.check import ShapeError
from kornia_tpose.geometry import WeakPerspectiveCamera, axis_angle_to_rotmat
from kornia_tpose.render import Lighting, MeshRenderer, render_mesh

# A quad over the whole image for the identity weak-perspective camera: normalised
# corners (-1, -1) top-left, (1, -1) top-right, (1, 1) bottom-right, (-1, 1) bottom-left.
QUAD = [[-1.0, -1.0, 0.0], [1.0, -1.0, 0.0], [1.0, 1.0, 0.0], [-1.0, 1.0, 0.0]]
# Counter-clockwise seen from the camera (outward normal towards it, -z).
QUAD_FACES = [[0, 3, 2], [0, 2, 1]]
# UV of the corners: the top-left of the image shows the top-left of the texture (v = 1).
QUAD_UV = [[0.0, 1.0], [1.0, 1.0], [1.0, 0.0], [0.0, 0.0]]


def quad(dtype=torch.float64, device="cpu"):
    verts = torch.tensor([QUAD], dtype=dtype, device=device)
    faces = torch.tensor(QUAD_FACES, device=device)
    cam = WeakPerspectiveCamera(torch.ones(1, dtype=dtype, device=device),
                                torch.zeros(1, 2, dtype=dtype, device=device))
    return verts, faces, cam


def test_convention_texture_row_zero_is_the_top(dtype, device):
    verts, faces, cam = quad(dtype, device)
    texture = torch.rand(1, 3, 8, 8, dtype=dtype, generator=torch.Generator().manual_seed(0))
    uv = torch.tensor(QUAD_UV, dtype=dtype, device=device)
    out = render_mesh(verts, faces, cam, (8, 8), texture=texture.to(device), uv=uv,
                      uv_faces=faces)
    # Pixel centres land on texel centres: the render is the texture itself.
    torch.testing.assert_close(out.image, texture.to(device), atol=1e-5, rtol=0)


def test_texture_resampling_matches_opencv_resize(device):
    verts, faces, cam = quad(torch.float64, device)
    texture = torch.rand(1, 3, 5, 7, dtype=torch.float64,
                         generator=torch.Generator().manual_seed(1))
    uv = torch.tensor(QUAD_UV, dtype=torch.float64, device=device)
    out = render_mesh(verts, faces, cam, (12, 16), texture=texture.to(device), uv=uv,
                      uv_faces=faces)
    ref = cv2.resize(texture[0].permute(1, 2, 0).numpy(), (16, 12), interpolation=cv2.INTER_LINEAR)
    np.testing.assert_allclose(out.image[0].permute(1, 2, 0).cpu().numpy(), ref, atol=1e-6)


def test_vertex_colours_reproduce_an_affine_field(dtype, device):
    verts, faces, cam = quad(dtype, device)
    size = (6, 10)
    pixels = cam.project_pixels(verts, size)[0]
    colour = torch.stack([0.05 * pixels[:, 0] + 0.1, 0.07 * pixels[:, 1] + 0.2,
                          0.5 + 0 * pixels[:, 0]], -1)
    out = render_mesh(verts, faces, cam, size, vertex_colors=colour[None])
    ys, xs = torch.meshgrid(torch.arange(size[0], dtype=dtype), torch.arange(size[1], dtype=dtype),
                            indexing="ij")
    expected = torch.stack([0.05 * xs + 0.1, 0.07 * ys + 0.2, 0.5 + 0 * xs])[None]
    torch.testing.assert_close(out.image, expected.to(device), atol=1e-5, rtol=0)


def test_face_colours_mask_depth_and_background(device):
    verts, faces, cam = quad(torch.float32, device)
    verts = verts * torch.tensor([0.5, 0.5, 1.0], device=device)  # the middle of the image
    verts[..., 2] = torch.tensor([1.0, 2.0, 3.0, 2.0], device=device)
    colours = torch.tensor([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]], device=device)
    background = torch.full((1, 3, 8, 8), 0.25, device=device)
    out = render_mesh(verts, faces, cam, (8, 8), face_colors=colours, background=background)
    frags = out.fragments
    assert torch.equal(out.mask[:, 0] > 0, frags.pix_to_face >= 0)
    assert 0 < out.mask.mean() < 1
    for f in range(2):
        where = frags.pix_to_face == f
        pixels = out.image.permute(0, 2, 3, 1)[where]
        assert torch.equal(pixels, colours[f].expand(int(where.sum()), 3))
    assert (out.image.permute(0, 2, 3, 1)[~frags.mask] == 0.25).all()
    assert (out.depth[:, 0][~frags.mask] == 0).all()
    assert torch.equal(out.depth[:, 0][frags.mask], frags.zbuf[frags.mask])
    assert out.part_labels is None


def test_part_labels_come_from_the_nearest_corner(device):
    verts = torch.tensor([[[-1.0, -1.0, 0.0], [1.0, -1.0, 0.0], [-1.0, 1.0, 0.0]]], device=device)
    cam = WeakPerspectiveCamera(torch.ones(1, device=device), torch.zeros(1, 2, device=device))
    parts = torch.tensor([3, 5, 1], device=device)
    out = render_mesh(verts, torch.tensor([[0, 1, 2]], device=device), cam, (9, 9),
                      face_colors=torch.ones(1, 1, device=device), vertex_parts=parts)
    # Pixel (x, y) with corners at pixels (-0.5, -0.5), (8.5, -0.5), (-0.5, 8.5):
    # barycentrics (1 - a - b, a, b), a = (x + 0.5) / 9, b = (y + 0.5) / 9.
    labels = out.part_labels[0].cpu()
    for y in range(9):
        for x in range(9):
            a, b = (x + 0.5) / 9, (y + 0.5) / 9
            if a + b > 1:
                assert labels[y, x] == 0
            elif abs(max(1 - a - b, a, b) - sorted([1 - a - b, a, b])[1]) > 1e-6:
                assert labels[y, x] == [3, 5, 1][int(np.argmax([1 - a - b, a, b]))]


def test_part_labels_of_the_synthetic_body():
    from kornia_tpose.body.parts import part_labels_from_weights
    from kornia_tpose.body.synthetic import synthetic_smpl

    model = synthetic_smpl()
    pose = torch.zeros(1, 24, 3)
    pose[0, 0, 0] = math.pi  # upright, facing the camera
    body = model(pose=pose)
    cam = WeakPerspectiveCamera(torch.tensor([0.9]), torch.zeros(1, 2))
    parts = part_labels_from_weights(model.lbs_weights)
    out = render_mesh(body.vertices, model.faces, cam, (96, 96),
                      vertex_colors=torch.ones(1, model.num_vertices, 3), vertex_parts=parts)
    labels = out.part_labels[0]
    assert torch.equal(labels > 0, out.mask[0, 0] > 0)
    assert set(labels.unique().tolist()) == {0, 1, 2, 3, 4, 5, 6}
    head_row = torch.nonzero(labels == 1)[:, 0].float().mean()
    leg_row = torch.nonzero(labels == 5)[:, 0].float().mean()
    assert head_row < leg_row  # the head is above the legs in the image
    # The body's left arm (+x in the body frame) is on the image's right when it faces us.
    cols_left = torch.nonzero(labels == 3)[:, 1].float().mean()
    cols_right = torch.nonzero(labels == 4)[:, 1].float().mean()
    assert cols_left > cols_right


def test_lambertian_shading_follows_the_cosine(device):
    verts, faces, cam = quad(torch.float64, device)
    lighting = Lighting(ambient=0.2, diffuse=0.8)
    white = torch.ones(2, 3, dtype=torch.float64, device=device)
    facing = render_mesh(verts, faces, cam, (4, 4), face_colors=white, lighting=lighting)
    torch.testing.assert_close(facing.image, torch.ones_like(facing.image))
    turned = WeakPerspectiveCamera(cam.scale, cam.translation,
                                   axis_angle_to_rotmat(torch.tensor([[0.0, math.pi / 3, 0.0]],
                                                                     dtype=torch.float64)).to(device))
    out = render_mesh(verts * 0.4, faces, turned, (8, 8), face_colors=white, lighting=lighting)
    lit = out.image[:, 0][out.mask[:, 0] > 0]
    torch.testing.assert_close(lit, torch.full_like(lit, 0.2 + 0.8 * 0.5))
    back = render_mesh(verts, faces.flip(1), cam, (4, 4), face_colors=white, lighting=lighting)
    torch.testing.assert_close(back.image, torch.full_like(back.image, 0.2))


def _folded_quad(device):
    """The quad folded along its diagonal: two faces at different angles to the camera."""
    verts, faces, cam = quad(torch.float64, device)
    verts = verts.clone()
    verts[0, 1, 2] = 0.8  # the top-right corner moves away: face (0, 2, 1) tilts
    return verts, faces, cam


def test_flat_shading_gives_each_face_its_own_cosine(device):
    verts, faces, cam = _folded_quad(device)
    direction = (0.2, -0.3, -1.0)
    lighting = Lighting(ambient=0.25, diffuse=0.75, direction=direction, flat=True)
    white = torch.ones(2, 3, dtype=torch.float64, device=device)
    out = render_mesh(verts, faces, cam, (16, 16), face_colors=white, lighting=lighting)
    corners = verts[0].cpu().numpy()[np.array(QUAD_FACES)]  # (F, 3, 3)
    normals = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    light = np.array(direction) / np.linalg.norm(direction)
    expected = 0.25 + 0.75 * np.clip(normals @ light, 0.0, None)  # (F,)
    face = out.fragments.pix_to_face[0].cpu().numpy()
    shade = out.image[0, 0].cpu().numpy()
    assert set(np.unique(face)) == {0, 1}
    for f in (0, 1):
        np.testing.assert_allclose(shade[face == f], expected[f], rtol=0, atol=1e-12)
    smooth = render_mesh(verts, faces, cam, (16, 16), face_colors=white,
                         lighting=Lighting(0.25, 0.75, direction))
    assert len(torch.unique(smooth.image[0, 0])) > 2  # interpolated normals: a gradient


def test_one_light_direction_per_image_matches_separate_renders(device):
    verts, faces, cam = _folded_quad(device)
    white = torch.ones(2, 3, dtype=torch.float64, device=device)
    directions = torch.tensor([[0.3, 0.0, -1.0], [-0.2, 0.5, -1.0]], dtype=torch.float64)
    both = WeakPerspectiveCamera(cam.scale.repeat(2), cam.translation.repeat(2, 1))
    for flat in (False, True):
        out = render_mesh(verts.repeat(2, 1, 1), faces, both, (8, 8), face_colors=white,
                          lighting=Lighting(direction=directions, flat=flat))
        for i in range(2):
            one = render_mesh(verts, faces, cam, (8, 8), face_colors=white,
                              lighting=Lighting(direction=tuple(directions[i].tolist()),
                                                flat=flat))
            torch.testing.assert_close(out.image[i:i + 1], one.image, rtol=0, atol=1e-12)
    with pytest.raises(ValueError, match="lighting.direction"):
        render_mesh(verts.repeat(2, 1, 1), faces, both, (8, 8), face_colors=white,
                    lighting=Lighting(direction=directions.repeat(2, 1)))
    with pytest.raises(ShapeError, match="lighting.direction"):
        render_mesh(verts, faces, cam, (8, 8), face_colors=white,
                    lighting=Lighting(direction=torch.ones(2)))


def test_colour_gradients_float64():
    verts, faces, cam = quad()
    colours = torch.rand(1, 4, 2, dtype=torch.float64, requires_grad=True)

    def fn(c):
        return render_mesh(verts, faces, cam, (3, 4), vertex_colors=c).image

    assert torch.autograd.gradcheck(fn, (colours,))
    texture = torch.rand(1, 2, 3, 3, dtype=torch.float64, requires_grad=True)
    uv = torch.tensor(QUAD_UV, dtype=torch.float64)

    def tex(t):
        return render_mesh(verts, faces, cam, (5, 4), texture=t, uv=uv, uv_faces=faces).image

    assert torch.autograd.gradcheck(tex, (texture,))


def test_module_matches_function():
    verts, faces, cam = quad()
    colours = torch.rand(2, 3, dtype=torch.float64)
    lighting = Lighting()
    out = MeshRenderer((5, 6), lighting)(verts, faces, cam, face_colors=colours)
    ref = render_mesh(verts, faces, cam, (5, 6), face_colors=colours, lighting=lighting)
    assert torch.equal(out.image, ref.image)


def test_bad_inputs_raise_clear_errors():
    verts, faces, cam = quad()
    with pytest.raises(ValueError, match="exactly one colour source"):
        render_mesh(verts, faces, cam, (4, 4))
    with pytest.raises(ValueError, match="exactly one colour source"):
        render_mesh(verts, faces, cam, (4, 4), face_colors=torch.ones(2, 3, dtype=torch.float64),
                    vertex_colors=torch.ones(1, 4, 3, dtype=torch.float64))
    with pytest.raises(ValueError, match="uv, uv_faces"):
        render_mesh(verts, faces, cam, (4, 4), texture=torch.ones(1, 3, 4, 4))
    with pytest.raises(ShapeError, match="face_colors"):
        render_mesh(verts, faces, cam, (4, 4), face_colors=torch.ones(3, 3))
    with pytest.raises(ShapeError, match="vertex_colors"):
        render_mesh(verts, faces, cam, (4, 4), vertex_colors=torch.ones(1, 5, 3))
    with pytest.raises(ShapeError, match="background"):
        render_mesh(verts, faces, cam, (4, 4), face_colors=torch.ones(2, 3, dtype=torch.float64),
                    background=torch.zeros(1, 3, 5, 4, dtype=torch.float64))
    with pytest.raises(TypeError, match="vertex_parts"):
        render_mesh(verts, faces, cam, (4, 4), face_colors=torch.ones(2, 3, dtype=torch.float64),
                    vertex_parts=torch.ones(4))
