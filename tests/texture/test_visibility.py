from dataclasses import replace

import numpy as np
import pytest
import torch
from texture_scenes import camera, two_spheres

from kornia_tpose.core.check import ShapeError
from kornia_tpose.geometry import screen_vertices_for
from kornia_tpose.texture import (
    UVAtlas,
    extract_texture_maps,
    front_facing,
    inside_image,
    texel_occlusion,
    texel_occlusion_naive,
    texel_points,
)


@pytest.fixture(params=["native", "pytorch"], autouse=True)
def occlusion_path(request, monkeypatch):
    """Every test here runs on both occlusion paths: the CPU's native kernel (where it is
    built) and the PyTorch path that every other device takes."""
    if request.param == "pytorch":
        monkeypatch.setenv("KORNIA_TPOSE_NATIVE", "0")
    return request.param


def _sphere_scene(batch, dtype=torch.float64, perspective=False):
    verts, faces, uv, uv_faces = two_spheres(6, 8)
    atlas = UVAtlas.from_arrays(uv, uv_faces, 24, faces=faces)
    _, texel_faces, bary = atlas.texels()
    v = torch.from_numpy(verts).to(dtype)[None].expand(batch, -1, -1)
    f = torch.from_numpy(faces)
    cam = camera(3, batch=batch, dtype=dtype)
    size = (40, 36)
    if perspective:
        cam = cam.to_pinhole(80.0, size)
    screen, _ = screen_vertices_for(v, cam, size)
    texels, _ = screen_vertices_for(texel_points(v, f, texel_faces, bary.to(dtype)), cam, size)
    return texels, screen, f, size


@pytest.mark.parametrize("perspective", [False, True])
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_texel_occlusion_matches_naive_loop(dtype, perspective):
    texels, screen, f, size = _sphere_scene(2, dtype, perspective)
    tol = torch.tensor([1e-4, 0.03], dtype=dtype)
    active = torch.rand(texels.shape[:2], generator=torch.Generator().manual_seed(0)) > 0.2
    fast = texel_occlusion(texels, screen, f, tol, size, perspective, active=active)
    slow = texel_occlusion_naive(texels, screen, f, tol, size, perspective, active=active)
    assert slow.any() and not slow.all()
    assert not (fast & ~active).any()
    torch.testing.assert_close(fast, slow)


def test_texel_occlusion_finds_sub_pixel_occluders():
    # a triangle far smaller than a pixel, between pixel centres, in front of a big one
    screen = torch.tensor([[[0.0, 0.0, 2.0], [9.0, 0.0, 2.0], [0.0, 9.0, 2.0],
                            [3.3, 3.3, 1.0], [3.5, 3.3, 1.0], [3.3, 3.5, 1.0]]])
    faces = torch.tensor([[0, 1, 2], [3, 4, 5]])
    texels = torch.tensor([[[3.35, 3.35, 2.0], [3.6, 3.6, 2.0], [3.35, 3.35, 0.5]]])
    out = texel_occlusion(texels, screen, faces, torch.tensor([1e-3]), (10, 10))
    assert out.tolist() == [[True, False, False]]


def test_texel_occlusion_edges_are_covered_and_tolerance_is_strict():
    screen = torch.tensor([[[0.0, 0.0, 1.0], [4.0, 0.0, 1.0], [0.0, 4.0, 1.0]]],
                          dtype=torch.float64)
    faces = torch.tensor([[0, 1, 2]])
    # on the hypotenuse, on a corner, just outside (all 1.0 behind the face); inside,
    # exactly the tolerance behind it
    texels = torch.tensor([[[2.0, 2.0, 2.0], [0.0, 0.0, 2.0], [2.01, 2.0, 2.0],
                            [1.0, 1.0, 1.5]]], dtype=torch.float64)
    out = texel_occlusion(texels, screen, faces, torch.tensor([0.5], dtype=torch.float64),
                          (5, 5))
    assert out.tolist() == [[True, True, False, False]]  # nearer by exactly 0.5: not hidden


def test_texel_occlusion_finds_back_facing_occluders():
    # Faces are tested in two passes (front-facing, then back-facing against the points
    # still seen, windows wholly in front of a face skipped): a back-facing face nearer
    # by just more than the tolerance, a front-facing one, and a back-facing one behind.
    screen = torch.tensor([[[0.0, 0.0, 1.998], [0.0, 8.0, 1.998], [8.0, 0.0, 1.998],
                            [10.0, 0.0, 1.0], [18.0, 0.0, 1.0], [10.0, 8.0, 1.0],
                            [20.0, 0.0, 2.5], [20.0, 8.0, 2.5], [28.0, 0.0, 2.5]]])
    faces = torch.tensor([[0, 2, 1], [3, 5, 4], [6, 8, 7]])
    assert front_facing(screen, faces).tolist() == [[False, True, False]]
    texels = torch.tensor([[[2.0, 2.0, 2.0], [12.0, 2.0, 2.0], [22.0, 2.0, 2.0],
                            [2.0, 2.0, 1.9985]]])
    out = texel_occlusion(texels, screen, faces, torch.tensor([1e-3]), (10, 30))
    assert out.tolist() == [[True, True, False, False]]
    naive = texel_occlusion_naive(texels, screen, faces, torch.tensor([1e-3]), (10, 30))
    assert naive.tolist() == out.tolist()


def test_texel_occlusion_ignores_points_outside_the_image_and_degenerate_faces():
    screen = torch.tensor([[[0.0, 0.0, 1.0], [8.0, 0.0, 1.0], [0.0, 8.0, 1.0],
                            [1.0, 1.0, 0.5], [2.0, 2.0, 0.5], [3.0, 3.0, 0.5]]])
    faces = torch.tensor([[0, 1, 2], [3, 4, 5]])  # the second has zero area
    texels = torch.tensor([[[2.0, 2.0, 3.0], [-0.5, 2.0, 3.0], [2.0, 2.0, 0.9]]])
    out = texel_occlusion(texels, screen, faces, torch.tensor([0.0]), (9, 9))
    assert out.tolist() == [[True, False, False]]


def test_texel_occlusion_bad_input():
    texels, screen, f, size = _sphere_scene(1)
    tol = torch.tensor([0.01], dtype=torch.float64)
    with pytest.raises(ValueError, match="texel_screen"):
        texel_occlusion(texels[..., :2], screen, f, tol, size)
    with pytest.raises(TypeError, match="screen_vertices"):
        texel_occlusion(texels, screen.float(), f, tol, size)
    with pytest.raises(TypeError, match="faces"):
        texel_occlusion(texels, screen, f.int(), tol, size)
    with pytest.raises(ValueError, match="tolerance"):
        texel_occlusion(texels, screen, f, tol.expand(2), size)
    with pytest.raises(ValueError, match="image_size"):
        texel_occlusion(texels, screen, f, tol, (0, 10))
    with pytest.raises(TypeError, match="active"):
        texel_occlusion(texels, screen, f, tol, size, active=torch.ones(texels.shape[:2]))


def test_convention_front_facing_ccw_outward_faces_camera():
    # a CCW triangle in the body frame whose normal points at the camera (-z, OpenCV)
    verts = torch.tensor([[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, -1.0, 0.0]]])
    normal = torch.linalg.cross(verts[0, 1] - verts[0, 0], verts[0, 2] - verts[0, 0])
    assert normal[2] < 0
    cam = camera(0).to(dtype=torch.float32)
    cam = type(cam)(cam.scale, cam.translation, None)
    screen = cam.to_screen(verts, (8, 8))
    faces = torch.tensor([[0, 1, 2], [0, 2, 1]])
    assert front_facing(screen, faces).tolist() == [[True, False]]


def test_convention_inside_image_pixel_centres():
    pts = torch.tensor([[0.0, 0.0], [9.0, 4.0], [9.01, 4.0], [-0.01, 2.0], [4.0, 4.01]])
    assert inside_image(pts, (5, 10)).tolist() == [True, True, False, False, False]


@pytest.mark.parametrize("size", [5, (5,), (5, 0), (5.0, 10), (True, 10), torch.tensor([5, 10])])
def test_inside_image_refuses_an_image_size_that_is_no_pair_of_positive_ints(size):
    # the reproducer: inside_image(screen, 5) failed with "cannot unpack non-iterable int"
    with pytest.raises(ValueError, match=r"^image_size: expected a pair of (positive )?ints"):
        inside_image(torch.zeros(3, 2), size)


@pytest.mark.parametrize("screen, error, message", [
    ([[0.0, 0.0]], TypeError, r"^screen: expected a torch.Tensor, got list$"),
    (torch.zeros(3, 1), ShapeError, r"^screen: expected shape \(\.\.\., 2\+\) \(pixel "
                                    r"coordinates u, v, \.\.\.\), got \(3, 1\)$"),
    (torch.zeros(()), ShapeError, r"^screen: expected shape \(\.\.\., 2\+\)"),
    (torch.zeros(3, 2, dtype=torch.int64), TypeError,
     r"^screen: expected a floating-point tensor, got torch.int64$"),
])
def test_inside_image_refuses_a_screen_that_is_no_floating_point_coordinates(screen, error,
                                                                            message):
    with pytest.raises(error, match=message):
        inside_image(screen, (5, 10))


@pytest.mark.parametrize("seed", [0, 1])
def test_visibility_agrees_with_open3d_ray_casting(seed):
    o3d = pytest.importorskip("open3d")  # optional (the reference extra): skip without it
    verts, faces, uv, uv_faces = two_spheres(24, 32)
    atlas = UVAtlas.from_arrays(uv, uv_faces, 128, faces=faces)
    v = torch.from_numpy(verts)[None]
    f = torch.from_numpy(faces)
    cam = camera(seed)
    size = (224, 224)
    maps = extract_texture_maps(torch.zeros(1, 1, *size, dtype=torch.float64), v, f, cam, atlas)
    flat, texel_faces, bary = atlas.texels()
    ours = maps.visibility.reshape(-1)[flat].bool().numpy()
    points = texel_points(v, f, texel_faces, bary)
    cam_pts = (points @ cam.rotation.transpose(1, 2))[0].numpy()
    cam_verts = (v @ cam.rotation.transpose(1, 2))[0].numpy()
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(cam_verts.astype(np.float32)),
                        o3d.core.Tensor(faces.astype(np.uint32)))
    origins = cam_pts - [0.0, 0.0, 1e-4]
    rays = np.concatenate([origins, np.tile([0.0, 0.0, -1.0], (len(origins), 1))], 1)
    hit = scene.cast_rays(o3d.core.Tensor(rays.astype(np.float32)))["t_hit"].numpy()
    ref = ~np.isfinite(hit) & inside_image(cam.to_screen(points, size)[0], size).numpy()
    assert 0.3 < ref.mean() < 0.7
    agreement = (ours == ref).mean()
    print(f"visibility agreement with open3d: {agreement:.4%}")
    assert agreement >= 0.999  # exact ray casting: only rounding at edges may differ


def test_texel_occlusion_chunks_threads_and_index_widths_change_nothing(monkeypatch):
    import kornia_tpose.texture.visibility as visibility

    texels, screen, f, size = _sphere_scene(3)
    tol = torch.tensor([1e-4, 0.01, 0.03], dtype=torch.float64)
    whole = texel_occlusion(texels, screen, f, tol, size)
    budget = visibility._CPU_BUDGET
    monkeypatch.setattr(visibility, "_CPU_BUDGET", replace(budget, points=1))  # a view a chunk
    chunked = texel_occlusion(texels, screen, f, tol, size)
    monkeypatch.setattr(visibility, "_CPU_BUDGET", replace(budget, points=1, windows=7))
    blocked = texel_occlusion(texels, screen, f, tol, size)  # and many small blocks
    monkeypatch.setattr(visibility, "_INT32_LIMIT", 0)  # and int64 indices throughout
    wide = texel_occlusion(texels, screen, f, tol, size)
    torch.testing.assert_close(chunked, whole)
    torch.testing.assert_close(blocked, whole)
    torch.testing.assert_close(wide, whole)
    torch.testing.assert_close(whole, texel_occlusion_naive(texels, screen, f, tol, size))


def test_texel_occlusion_never_mixes_views():
    # view 0: a triangle over the whole image in front; view 1: the same face far behind.
    # View 0's one texel (bottom right) comes last in view 0's sorted points, so a face of
    # view 0 tested on a window of points past it would reach view 1's texels (top left).
    screen = torch.tensor([[[-50.0, -50.0, 1.0], [100.0, -50.0, 1.0], [-50.0, 100.0, 1.0]],
                           [[-50.0, -50.0, 3.0], [100.0, -50.0, 3.0], [-50.0, 100.0, 3.0]]])
    faces = torch.tensor([[0, 1, 2]])
    texels = torch.tensor([[[9.0, 9.0, 2.0], [9.0, 9.0, 2.0], [9.0, 9.0, 2.0]],
                           [[0.0, 0.0, 2.0], [0.5, 0.0, 2.0], [1.0, 0.0, 2.0]]])
    out = texel_occlusion(texels, screen, faces, torch.tensor([1e-3, 1e-3]), (10, 10))
    assert out.tolist() == [[True, True, True], [False, False, False]]
