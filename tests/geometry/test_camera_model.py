"""The camera protocol: as_camera, the PinholeAdapter against OpenCV, and cameras of one's own."""

import re
import warnings

import cv2
import numpy as np
import pytest
import torch
from kornia.geometry.camera import PinholeCamera

from kornia_tpose.core.check import ShapeError, ValueCheckError, value_checks
from kornia_tpose.geometry import (
    Camera,
    PinholeAdapter,
    WeakPerspectiveCamera,
    as_camera,
    axis_angle_to_rotmat,
    check_camera_batch,
    screen_vertices_for,
)
from kornia_tpose.geometry.camera import check_camera_values


def random_pinhole(sizes, generator, dtype=torch.float64):
    """A batch of pinhole cameras with random K (fx != fy, off-centre c) and [R | T]."""
    batch = len(sizes)
    k = torch.eye(4, dtype=torch.float64).repeat(batch, 1, 1)
    e = torch.eye(4, dtype=torch.float64).repeat(batch, 1, 1)
    for b, (height, width) in enumerate(sizes):
        f = 300 + 400 * torch.rand(2, generator=generator, dtype=torch.float64)
        k[b, 0, 0], k[b, 1, 1] = f[0], f[1]
        k[b, 0, 2] = width / 2 - 0.5 + 10 * torch.randn(1, generator=generator).item()
        k[b, 1, 2] = height / 2 - 0.5 + 10 * torch.randn(1, generator=generator).item()
    e[:, :3, :3] = axis_angle_to_rotmat(
        0.5 * torch.randn(batch, 3, generator=generator, dtype=torch.float64))
    e[:, :3, 3] = torch.tensor([0.1, -0.2, 4.0], dtype=torch.float64) + 0.2 * torch.randn(
        batch, 3, generator=generator, dtype=torch.float64)
    heights = torch.tensor([float(h) for h, _ in sizes], dtype=dtype)
    widths = torch.tensor([float(w) for _, w in sizes], dtype=dtype)
    return PinholeCamera(k.to(dtype), e.to(dtype), heights, widths)


def random_points(batch, n, generator, dtype=torch.float64):
    extent = torch.tensor([0.5, 1.7, 0.3], dtype=torch.float64)
    points = (torch.rand(batch, n, 3, generator=generator, dtype=torch.float64) - 0.5) * extent
    return points.to(dtype)


def opencv(points: torch.Tensor, pinhole: PinholeCamera, b: int):
    """cv2.projectPoints of points[b] (pixels) and the camera-frame points by hand (numpy)."""
    k = pinhole.intrinsics[b, :3, :3].double().numpy()
    rot = pinhole.extrinsics[b, :3, :3].double().numpy()
    t = pinhole.extrinsics[b, :3, 3].double().numpy()
    x = points[b].double().numpy()
    uv, _ = cv2.projectPoints(x, cv2.Rodrigues(rot)[0], t, k, None)
    return uv[:, 0], x @ rot.T + t


def tol(dtype):
    return 1e-4 if dtype == torch.float32 else 1e-9


def test_as_camera_keeps_protocol_cameras_and_wraps_kornia_pinholes(generator):
    weak = WeakPerspectiveCamera(torch.ones(2), torch.zeros(2, 2))
    assert as_camera(weak) is weak and isinstance(weak, Camera) and not weak.perspective
    pinhole = random_pinhole([(40, 60), (40, 60)], generator)
    adapted = as_camera(pinhole)
    assert isinstance(adapted, PinholeAdapter) and isinstance(adapted, Camera)
    assert adapted.pinhole is pinhole and adapted.perspective
    assert as_camera(adapted) is adapted
    assert (adapted.batch_size, adapted.dtype, adapted.device) == (2, torch.float64,
                                                                  torch.device("cpu"))
    assert not isinstance(pinhole, Camera)  # kornia's own camera needs the adapter


@pytest.mark.parametrize("bad", ["camera", None, torch.ones(1, 3), {"scale": 1.0}])
def test_as_camera_refuses_anything_else_naming_the_argument(bad):
    message = (r"^cam: expected a kornia_tpose.geometry.WeakPerspectiveCamera, a kornia "
               r"PinholeCamera or an object implementing kornia_tpose.geometry.Camera, got ")
    with pytest.raises(TypeError, match=message + re.escape(type(bad).__name__)):
        as_camera(bad, "cam")
    with pytest.raises(TypeError, match="^camera: expected"):
        check_camera_values(bad)


def test_a_camera_vector_is_refused_naming_from_vector():
    # RegressorOutput.camera is a (B, 3) vector; LossInputs.camera takes cameras
    with pytest.raises(TypeError, match=r"got Tensor of shape \(4, 3\): a \(B, 3\) camera "
                       r"vector \[s, tx, ty\], such as RegressorOutput.camera, becomes "
                       r"cameras by WeakPerspectiveCamera.from_vector\(vector\)$"):
        as_camera(torch.ones(4, 3))


@pytest.mark.parametrize("sizes", [[(48, 48)], [(40, 64), (72, 50)]], ids=["square", "mixed"])
def test_pinhole_adapter_matches_opencv(generator, device, dtype, sizes):
    pinhole = random_pinhole(sizes, generator)
    points = random_points(len(sizes), 30, generator)
    cam = as_camera(pinhole).to(device, dtype)
    x = points.to(device, dtype)
    frame, screen, normalised = cam.camera_frame(x), cam.to_screen(x, sizes[0]), cam.project(x)
    assert frame.shape == screen.shape == (len(sizes), 30, 3) and normalised.shape[-1] == 2
    assert screen.dtype == dtype and screen.device.type == device.type
    for b, (height, width) in enumerate(sizes):
        uv, cam_points = opencv(points, pinhole, b)
        np.testing.assert_allclose(frame[b].cpu().double().numpy(), cam_points, rtol=0,
                                   atol=tol(dtype))
        np.testing.assert_allclose(screen[b, :, :2].cpu().double().numpy(), uv, rtol=0,
                                   atol=tol(dtype) * 100)
        np.testing.assert_allclose(screen[b, :, 2].cpu().double().numpy(), cam_points[:, 2],
                                   rtol=0, atol=tol(dtype))
        # the documented normalised coordinates of each camera's own image
        want = np.stack([(uv[:, 0] + 0.5) * 2 / width - 1, (uv[:, 1] + 0.5) * 2 / height - 1],
                        -1)
        np.testing.assert_allclose(normalised[b].cpu().double().numpy(), want, rtol=0,
                                   atol=tol(dtype))


def test_weak_perspective_camera_frame_is_the_rotation(generator):
    rot = axis_angle_to_rotmat(torch.randn(2, 3, generator=generator, dtype=torch.float64))
    cam = WeakPerspectiveCamera(torch.tensor([0.8, 1.1], dtype=torch.float64),
                                torch.zeros(2, 2, dtype=torch.float64), rot)
    points = random_points(2, 10, generator)
    want = np.einsum("bij,bnj->bni", rot.numpy(), points.numpy())
    np.testing.assert_allclose(cam.camera_frame(points).numpy(), want, rtol=0, atol=1e-12)
    plain = WeakPerspectiveCamera(cam.scale, cam.translation)
    assert torch.equal(plain.camera_frame(points), points)


def test_screen_vertices_for_says_whether_the_projection_is_perspective(generator):
    pinhole = random_pinhole([(40, 60)], generator)
    points = random_points(1, 5, generator)
    screen, perspective = screen_vertices_for(points, pinhole, (40, 60))
    assert perspective and torch.equal(screen, as_camera(pinhole).to_screen(points, (40, 60)))
    weak = WeakPerspectiveCamera(torch.ones(1, dtype=torch.float64),
                                 torch.zeros(1, 2, dtype=torch.float64))
    screen, perspective = screen_vertices_for(points, weak, (40, 60))
    assert not perspective and torch.equal(screen, weak.to_screen(points, (40, 60)))


def test_screen_vertices_for_refuses_a_pinhole_of_another_image_and_another_batch(generator):
    # a pinhole's pixels belong to its own image size: drawing into another size would
    # put the mesh at the wrong place, silently
    pinhole = random_pinhole([(40, 60)], generator)
    points = random_points(1, 5, generator)
    with pytest.raises(ShapeError, match=r"^camera: expected a PinholeCamera of height 80"):
        screen_vertices_for(points, pinhole, (80, 120))
    with pytest.raises(ShapeError, match=re.escape(
            "camera: expected one camera per sample of vertices (2), got a batch of 1 "
            "cameras")):
        screen_vertices_for(random_points(2, 5, generator), pinhole, (40, 60))
    with pytest.raises(ShapeError, match=re.escape(
            "camera: expected one camera per sample of keypoints (3), got a batch of 1")):
        check_camera_batch(as_camera(pinhole), 3, "keypoints")


def test_check_image_pinholes_need_their_own_size_weak_cameras_any():
    pinhole = as_camera(random_pinhole([(40, 60), (40, 64)], torch.Generator().manual_seed(1)))
    with pytest.raises(ShapeError, match=re.escape(
            "camera: expected a PinholeCamera of height 40 and width 60 (the images'), got "
            "heights [40.0, 40.0] and widths [60.0, 64.0]")):
        pinhole.check_image((40, 60))
    weak = WeakPerspectiveCamera(torch.ones(1), torch.zeros(1, 2))
    weak.check_image((3, 5000))
    for cam in (pinhole, weak):
        with pytest.raises(ValueError, match="image_size"):
            cam.check_image((0, 4))


def test_check_values_names_the_parameter(generator):
    pinhole = random_pinhole([(40, 60)], generator)
    pinhole.intrinsics[0, 1, 1] = -5.0
    with pytest.raises(ValueCheckError, match=r"^cam.intrinsics: expected positive focal"):
        as_camera(pinhole).check_values("cam")
    with value_checks(False):
        as_camera(pinhole).check_values("cam")
        weak = WeakPerspectiveCamera(torch.tensor([-1.0]), torch.zeros(1, 2))
    with pytest.raises(ValueCheckError, match=r"^cam.scale: expected positive"):
        weak.check_values("cam")


def test_pinhole_adapter_refuses_bad_layouts_and_points(generator):
    with pytest.raises(TypeError, match=r"^camera.intrinsics: expected a floating-point"):
        PinholeAdapter(PinholeCamera(torch.eye(4, dtype=torch.int64)[None],
                                     torch.eye(4, dtype=torch.int64)[None],
                                     torch.ones(1), torch.ones(1)))
    with pytest.raises(TypeError, match=r"^camera.extrinsics: expected dtype torch.float64"):
        PinholeAdapter(PinholeCamera(torch.eye(4, dtype=torch.float64)[None], torch.eye(4)[None],
                                     torch.ones(1), torch.ones(1)))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # kornia's (B, N, 4, 4) layout
        stacked = PinholeCamera(torch.eye(4)[None, None], torch.eye(4)[None, None],
                                torch.ones(1), torch.ones(1))
    with pytest.raises(ShapeError, match=r"^camera.intrinsics: expected shape \(B, 4, 4\)"):
        as_camera(stacked)
    cam = as_camera(random_pinhole([(40, 60), (40, 60)], generator))
    # the error types of WeakPerspectiveCamera's for the same mistakes
    with pytest.raises(ShapeError, match="camera: expected a PinholeCamera of batch 3"):
        cam.project(random_points(3, 4, generator))
    with pytest.raises(TypeError, match=r"camera: expected intrinsics of dtype "
                       r"torch.float32 \(that of the points; .*\), got torch.float64"):
        cam.to_screen(random_points(2, 4, generator, torch.float32), (40, 60))
    with pytest.raises(ShapeError, match="points"):
        cam.camera_frame(torch.zeros(2, 4, 2, dtype=torch.float64))
    with pytest.raises(TypeError, match="dtype: expected a floating-point dtype"):
        cam.to(dtype=torch.int32)


def test_pinhole_adapter_to_casts_every_parameter(generator):
    cam = as_camera(random_pinhole([(40, 60)], generator)).to(dtype=torch.float32)
    p = cam.pinhole
    assert {p.intrinsics.dtype, p.extrinsics.dtype, p.height.dtype, p.width.dtype} == {
        torch.float32}
    assert cam.dtype == torch.float32 and isinstance(cam, PinholeAdapter)


def test_project_is_differentiable_wrt_the_pinhole_parameters(generator):
    pinhole = random_pinhole([(40, 60)], generator)
    intrinsics = pinhole.intrinsics.clone().requires_grad_(True)
    extrinsics = pinhole.extrinsics.clone().requires_grad_(True)
    points = random_points(1, 6, generator).requires_grad_(True)

    def project(k, e, x):
        return as_camera(PinholeCamera(k, e, pinhole.height, pinhole.width)).project(x)

    assert torch.autograd.gradcheck(project, (intrinsics, extrinsics, points))


class Delegating:
    """A camera of one's own: implements the protocol by delegation, subclassing nothing."""

    def __init__(self, inner):
        self.inner = inner

    perspective = property(lambda self: self.inner.perspective)
    batch_size = property(lambda self: self.inner.batch_size)
    dtype = property(lambda self: self.inner.dtype)
    device = property(lambda self: self.inner.device)

    def camera_frame(self, points):
        return self.inner.camera_frame(points)

    def to_screen(self, points, image_size):
        return self.inner.to_screen(points, image_size)

    def project(self, points):
        return self.inner.project(points)

    def project_pixels(self, points, image_size=None):
        return self.inner.project_pixels(points, image_size)

    def check_image(self, image_size, name="camera"):
        self.inner.check_image(image_size, name)

    def check_values(self, name="camera"):
        self.inner.check_values(name)

    def to(self, device=None, dtype=None):
        return Delegating(self.inner.to(device, dtype))


@pytest.mark.parametrize("perspective", [False, True], ids=["weak", "pinhole"])
def test_every_layer_takes_a_camera_of_ones_own(perspective):
    """Render, rasterize, texture maps, their sampling half and the keypoint loss see
    only the protocol: a delegating camera gives exactly what the camera it wraps gives."""
    from kornia_tpose.body.synthetic import synthetic_smpl, synthetic_uv
    from kornia_tpose.losses import keypoint_loss
    from kornia_tpose.render import Lighting, rasterize_mesh, render_mesh
    from kornia_tpose.texture import TextureMapper, UVAtlas, extract_texture_maps

    model = synthetic_smpl(dtype=torch.float64)
    pose = torch.zeros(1, 24, 3, dtype=torch.float64)
    pose[0, 0, 0] = np.pi
    out = model(pose=pose)
    weak = WeakPerspectiveCamera(torch.tensor([0.9], dtype=torch.float64),
                                 torch.tensor([[0.05, -0.02]], dtype=torch.float64))
    size = (128, 96)
    inner = as_camera(weak.to_pinhole(240.0, size)) if perspective else weak
    mine = Delegating(inner)
    assert isinstance(mine, Camera)
    g = torch.Generator().manual_seed(0)
    images = torch.rand(1, 3, *size, generator=g, dtype=torch.float64)
    uv, uv_faces = synthetic_uv()
    atlas = UVAtlas.from_arrays(uv, uv_faces, 64, faces=model.faces.numpy())
    faces = model.faces
    mask = (torch.rand(1, 1, *size, generator=g) > 0.3).double()

    def outputs(cam):
        frags = rasterize_mesh(out.vertices, faces, cam, size)
        shaded = render_mesh(out.vertices, faces, cam, size, lighting=Lighting(),
                             vertex_colors=torch.ones_like(out.vertices))
        maps = extract_texture_maps(images, out.vertices, faces, cam, atlas,
                                    min_cos_angle=0.1, erode=1, person_mask=mask)
        sampled = TextureMapper(faces, atlas).sample(images, out.vertices, cam)
        kp = keypoint_loss(out.joints, torch.zeros(1, 24, 2, dtype=torch.float64), camera=cam)
        return [frags.pix_to_face, frags.zbuf, shaded.image, maps.texture, maps.visibility,
                sampled, kp]

    got, want = outputs(mine), outputs(inner)
    assert got[4].sum() > 200  # texels seen
    for a, b in zip(got, want):
        assert torch.equal(a, b)


def test_pinhole_screen_depth_is_the_camera_frame_z_under_autocast(generator):
    # a depth by one batched product was cast to bfloat16 by autocast (9.7e-3 m at 3 m)
    # while the pixels stayed float32; the z-buffer of render_mesh reads it
    cam = as_camera(random_pinhole([(48, 48), (48, 48)], generator, torch.float32))
    points = random_points(2, 50, generator, torch.float32)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        screen = cam.to_screen(points, (48, 48))
    assert screen.dtype == torch.float32
    torch.testing.assert_close(screen[..., 2], cam.camera_frame(points)[..., 2], rtol=0, atol=0)
