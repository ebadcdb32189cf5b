"""Arguments of the render entry points: cameras of another image size or batch, face
attributes of another face count, lighting and renderer options, non-finite exports."""

import math

import numpy as np
import pytest
import torch

from kornia_tpose.core.check import ShapeError, ValueCheckError, value_checks
from kornia_tpose.geometry import WeakPerspectiveCamera, axis_angle_to_rotmat
from kornia_tpose.render import (
    Fragments,
    Lighting,
    MeshRenderer,
    export_textured_mesh,
    interpolate_face_attributes,
    rasterize,
    rasterize_mesh,
    rasterize_naive,
    render_mesh,
)

FACES = torch.tensor([[0, 1, 2], [0, 2, 3]])


def _mesh(batch=2, dtype=torch.float32):
    v = torch.tensor([[-0.6, -0.5, 0.0], [0.7, -0.6, 0.1], [0.5, 0.6, 0.3], [-0.6, 0.5, 0.2]],
                     dtype=dtype)
    return v[None].repeat(batch, 1, 1)


def _weak(batch=2, dtype=torch.float32):
    g = torch.Generator().manual_seed(1)
    rotation = axis_angle_to_rotmat(0.3 * torch.randn(batch, 3, generator=g)).to(dtype)
    return WeakPerspectiveCamera(torch.full((batch,), 0.8, dtype=dtype),
                                 torch.zeros(batch, 2, dtype=dtype), rotation)


# ---- cameras of another image size --------------------------------------------------


def test_pinhole_of_the_image_size_projects_as_by_hand():
    # The pinhole camera's pixels, u = fx X / Z + cx, computed here from K and [R | T].
    verts, weak = _mesh(), _weak()
    pinhole = weak.to_pinhole(60.0, (24, 32))
    cam = (pinhole.extrinsics[:, :3, :3] @ verts.transpose(1, 2)).transpose(1, 2)
    cam = cam + pinhole.extrinsics[:, None, :3, 3]
    k = pinhole.intrinsics
    u = k[:, None, 0, 0] * cam[..., 0] / cam[..., 2] + k[:, None, 0, 2]
    v = k[:, None, 1, 1] * cam[..., 1] / cam[..., 2] + k[:, None, 1, 2]
    screen = torch.stack([u, v, cam[..., 2]], -1)
    want = rasterize(screen, FACES, (24, 32), perspective=True)
    got = rasterize_mesh(verts, FACES, pinhole, (24, 32))
    assert torch.equal(got.pix_to_face, want.pix_to_face) and got.mask.sum() > 50
    out = render_mesh(verts, FACES, pinhole, (24, 32), face_colors=torch.ones(2, 3))
    assert torch.equal(out.mask[:, 0].bool(), want.mask)


@pytest.mark.parametrize("size", [(48, 64), (24, 64), (48, 32)])
def test_pinhole_of_another_image_size_is_refused(size):
    # The reproducer: a camera built for 48 x 64 drew the mesh at its 48 x 64 pixels in
    # a 96 x 128 image (the top-left quarter), without an error.
    verts = _mesh()
    pinhole = _weak().to_pinhole(120.0, size)
    message = (rf"^camera: expected a PinholeCamera of height 96 and width 128 \(the "
               rf"images'\), got heights \[{size[0]}.0, {size[0]}.0\] and widths "
               rf"\[{size[1]}.0, {size[1]}.0\]")
    with pytest.raises(ShapeError, match=message):
        render_mesh(verts, FACES, pinhole, (96, 128), face_colors=torch.ones(2, 3))
    with pytest.raises(ShapeError, match=message):
        rasterize_mesh(verts, FACES, pinhole, (96, 128))
    with pytest.raises(ShapeError, match=message):
        MeshRenderer((96, 128))(verts, FACES, pinhole, face_colors=torch.ones(2, 3))


def test_weak_perspective_cameras_see_any_image_size():
    verts, weak = _mesh(), _weak()
    for size in ((8, 8), (13, 29)):
        want = rasterize(weak.to_screen(verts, size), FACES, size)
        assert torch.equal(rasterize_mesh(verts, FACES, weak, size).pix_to_face,
                           want.pix_to_face)


# ---- cameras of another batch, dtype or device: the message names vertices -----------


@pytest.mark.parametrize("kind", ["weak", "pinhole"])
def test_camera_batch_mismatch_names_vertices_and_camera(kind):
    # The reproducer named an internal argument: "points: expected shape (B=1, N, 3)".
    cam = _weak(1) if kind == "weak" else _weak(1).to_pinhole(60.0, (16, 16))
    message = (r"^camera: expected one camera per sample of vertices \(2\), got a batch of "
               r"1 cameras$")
    with pytest.raises(ShapeError, match=message):
        render_mesh(_mesh(2), FACES, cam, (16, 16), face_colors=torch.ones(2, 3))
    with pytest.raises(ShapeError, match=message):
        rasterize_mesh(_mesh(2), FACES, cam, (16, 16))


def test_camera_dtype_mismatch_names_vertices():
    message = r"^vertices: expected dtype torch.float32 \(the camera's\), got torch.float64"
    with pytest.raises(TypeError, match=message):
        render_mesh(_mesh(2, torch.float64), FACES, _weak(), (16, 16),
                    face_colors=torch.ones(2, 3, dtype=torch.float64))
    with pytest.raises(TypeError, match=message):
        rasterize_mesh(_mesh(2, torch.float64), FACES, _weak(), (16, 16))


def test_camera_device_mismatch_names_vertices():
    with value_checks(False):  # the value checks cannot read meta tensors
        cam = _weak().to(device="meta")
    with pytest.raises(ValueError, match=r"^vertices: expected a tensor on meta \(the device of "
                       r"camera\), got one on cpu"):
        rasterize_mesh(_mesh(), FACES, cam, (16, 16))


# ---- face attributes of another face count ---------------------------------------------


def _fragments():
    screen = torch.tensor([[[0.0, 0.0, 1.0], [5.0, 0.0, 1.0], [0.0, 5.0, 1.0], [5.0, 5.0, 2.0]]])
    return rasterize(screen, torch.tensor([[0, 1, 2], [1, 3, 2]]), (6, 6))


def test_fragments_know_their_face_count():
    screen = torch.rand(1, 5, 3) * 4
    faces = torch.tensor([[0, 1, 2], [1, 2, 3], [2, 3, 4]])
    assert rasterize(screen, faces, (4, 4)).num_faces == 3
    assert rasterize_naive(screen, faces, (4, 4)).num_faces == 3
    assert rasterize(screen, faces[:0], (4, 4)).num_faces == 0


@pytest.mark.parametrize("count", [0, 1, 3, 5041])
def test_face_attributes_of_another_face_count_are_refused(count):
    # The reproducer: "index 4040 is out of bounds for dimension 1 with size 5" (a
    # device-side assert on CUDA); more faces than rasterized interpolated silently.
    with pytest.raises(ShapeError, match=r"^face_attributes: expected shape \(1, F=2, 3, 2\), "
                       r"one row per face of the rasterization \(fragments.num_faces = 2\), "
                       rf"got \(1, {count}, 3, 2\)"):
        interpolate_face_attributes(_fragments(), torch.zeros(1, count, 3, 2))


def test_fragments_built_by_hand_are_checked_by_their_largest_face_index():
    frags = _fragments()
    hand = Fragments(frags.pix_to_face, frags.bary, frags.zbuf)  # num_faces unknown
    with pytest.raises(ShapeError, match=r"^face_attributes: expected at least 2 faces "
                       r"\(fragments.pix_to_face holds face index 1\), got shape \(1, 1, 3, 2\)"):
        interpolate_face_attributes(hand, torch.zeros(1, 1, 3, 2))
    attrs = torch.rand(1, 2, 3, 2, generator=torch.Generator().manual_seed(0))
    got = interpolate_face_attributes(hand, attrs)
    for y in range(6):  # the loop: sum_k bary_k attrs[f, k] on covered pixels, else 0
        for x in range(6):
            f = int(frags.pix_to_face[0, y, x])
            want = torch.zeros(2)
            if f >= 0:
                want = sum(frags.bary[0, y, x, k] * attrs[0, f, k] for k in range(3))
            torch.testing.assert_close(got[0, y, x], want, rtol=0, atol=1e-6)
    assert torch.equal(got, interpolate_face_attributes(frags, attrs))


def test_interpolation_refuses_other_arguments():
    with pytest.raises(TypeError, match=r"^fragments: expected a Fragments, got tuple"):
        interpolate_face_attributes((1, 2), torch.zeros(1, 2, 3, 1))
    with pytest.raises(TypeError, match=r"^face_attributes: expected a floating-point tensor, "
                       r"got torch.int64"):
        interpolate_face_attributes(_fragments(), torch.zeros(1, 2, 3, 1, dtype=torch.int64))


# ---- lighting and renderer options -----------------------------------------------------


@pytest.mark.parametrize("fields, error, message", [
    ({"ambient": "0.3"}, TypeError, r"^lighting.ambient: expected a finite number >= 0, got '0.3'"),
    ({"ambient": True}, TypeError, r"^lighting.ambient: expected a finite number >= 0, got True"),
    ({"ambient": math.nan}, ValueError, r"^lighting.ambient: expected a finite number >= 0, "
                                        r"got nan"),
    ({"diffuse": -0.5}, ValueError, r"^lighting.diffuse: expected a finite number >= 0, "
                                    r"got -0.5"),
    ({"diffuse": math.inf}, ValueError, r"^lighting.diffuse: expected a finite number >= 0"),
    ({"direction": (0, 0, 0)}, ValueError, r"^lighting.direction: expected a non-zero "
                                           r"direction to the light, got \(0, 0, 0\)"),
    ({"direction": (0.0, math.nan, 1.0)}, ValueError, r"^lighting.direction: expected finite"),
    ({"direction": (0.0, 1.0)}, TypeError, r"^lighting.direction: expected three numbers or "
                                           r"a \(3,\) or \(B, 3\) tensor, got \(0.0, 1.0\)"),
    ({"direction": "xyz"}, TypeError, r"^lighting.direction: expected three numbers"),
    ({"direction": torch.zeros(3)}, ValueCheckError, r"^lighting.direction: expected non-zero "
                                                     r"directions to the light, got 1 zero"),
    ({"direction": torch.tensor([[0.0, 0.0, -1.0], [0.0, 0.0, 0.0]])}, ValueCheckError,
     r"^lighting.direction: expected non-zero directions .* \(the first at index 1\)"),
    ({"direction": torch.ones(2)}, ShapeError, r"^lighting.direction: expected shape \(3\)"),
    ({"flat": 1}, TypeError, r"^lighting.flat: expected a bool, got 1"),
])
def test_bad_lighting_is_refused_when_built(fields, error, message):
    with pytest.raises(error, match=message):
        Lighting(**fields)


def test_lighting_changed_after_it_was_built_is_checked_when_used():
    lighting = Lighting()
    lighting.ambient = "0.3"
    with pytest.raises(TypeError, match=r"^lighting.ambient: expected a finite number"):
        render_mesh(_mesh(), FACES, _weak(), (8, 8), face_colors=torch.ones(2, 3),
                    lighting=lighting)


def test_a_zero_direction_tensor_passes_with_the_value_checks_off():
    with value_checks(False):
        Lighting(direction=torch.zeros(3))


def test_lighting_must_be_a_lighting():
    # The reproducer: a dict failed with "AttributeError: 'dict' object has no attribute".
    with pytest.raises(TypeError, match=r"^lighting: expected a Lighting or None, got dict"):
        render_mesh(_mesh(), FACES, _weak(), (8, 8), face_colors=torch.ones(2, 3),
                    lighting={"ambient": 0.3})
    with pytest.raises(TypeError, match=r"^lighting: expected a Lighting or None, got int"):
        MeshRenderer((8, 8), lighting=3)


def test_numpy_lighting_values_shade_as_python_ones():
    verts, cam = _mesh(), _weak()
    white = torch.ones(2, 3)
    want = render_mesh(verts, FACES, cam, (12, 12), face_colors=white,
                       lighting=Lighting(0.3, 0.7, (0.2, -0.3, -1.0))).image
    got = render_mesh(verts, FACES, cam, (12, 12), face_colors=white,
                      lighting=Lighting(np.float64(0.3), np.float64(0.7),
                                        np.array([0.2, -0.3, -1.0]))).image
    assert torch.equal(got, want)


@pytest.mark.parametrize("size", [(0, 4), (4, -1), (4.0, 4), (True, 4), 4, (4, 4, 4)])
def test_mesh_renderer_refuses_bad_image_sizes_when_built(size):
    with pytest.raises(ValueError, match=r"^image_size: expected a pair"):
        MeshRenderer(size)


def test_mesh_renderer_renders_as_render_mesh():
    verts, cam = _mesh(), _weak()
    renderer = MeshRenderer([10, 12], Lighting())
    assert renderer.image_size == (10, 12)
    got = renderer(verts, FACES, cam, face_colors=torch.ones(2, 3)).image
    want = render_mesh(verts, FACES, cam, (10, 12), face_colors=torch.ones(2, 3),
                       lighting=Lighting()).image
    assert torch.equal(got, want)


# ---- exports of non-finite meshes -----------------------------------------------------


@pytest.mark.parametrize("bad", ["vertices", "uv", "texture"])
@pytest.mark.parametrize("value", [math.nan, math.inf])
def test_export_refuses_non_finite_values_before_writing(tmp_path, bad, value):
    args = {"vertices": torch.rand(4, 3), "uv": torch.rand(4, 2),
            "texture": torch.rand(3, 4, 4)}
    args[bad].view(-1)[5] = value
    with pytest.raises(ValueCheckError, match=rf"^{bad}: expected finite values, got 1 NaN or "
                       r"infinite"):
        export_textured_mesh(tmp_path / "out" / "mesh.obj", args["vertices"], FACES,
                             args["uv"], FACES, args["texture"])
    assert list(tmp_path.iterdir()) == []  # no file, no folder


@pytest.mark.parametrize("batch", [1, 3])
def test_face_attributes_of_another_batch_name_the_sizes_allowed(batch):
    # as render_mesh's texture: a batch of 1 said "a leading size 1 or 1"
    allowed = "1" if batch == 1 else f"1 or {batch}"
    screen = torch.tensor([[[0.0, 0.0, 1.0], [5.0, 0.0, 1.0], [0.0, 5.0, 1.0]]]).repeat(batch, 1, 1)
    frags = rasterize(screen, torch.tensor([[0, 1, 2]]), (6, 6))
    with pytest.raises(ValueError, match=rf"^face_attributes: expected a leading size {allowed} "
                       r"\(the fragments' batch\), got 2$"):
        interpolate_face_attributes(frags, torch.zeros(2, 1, 3, 2))
