import importlib
import math

import numpy as np
import pytest
import torch
from kornia.geometry.camera import PinholeCamera

from kornia_tpose.core.check import ShapeError
from kornia_tpose.geometry import WeakPerspectiveCamera, axis_angle_to_rotmat
from kornia_tpose.render import rasterize, rasterize_mesh, rasterize_naive


def _tri(points, depth=1.0, dtype=torch.float64, device="cpu"):
    verts = torch.tensor([[p[0], p[1], depth] for p in points], dtype=dtype, device=device)
    return verts[None]


def _faces(rows, device="cpu"):
    return torch.tensor(rows, dtype=torch.int64, device=device)


def random_mesh(gen, batch, num_verts, num_faces, size, dtype, device, depth=(0.5, 2.5)):
    """Random triangles over (and a bit beyond) the image; no two faces share all corners."""
    height, width = size
    low = torch.tensor([-3.0, -3.0, depth[0]], dtype=torch.float64)
    span = torch.tensor([width + 6.0, height + 6.0, depth[1] - depth[0]], dtype=torch.float64)
    verts = torch.rand(batch, num_verts, 3, generator=gen, dtype=torch.float64) * span + low
    faces = set()
    while len(faces) < num_faces:
        face = torch.randperm(num_verts, generator=gen)[:3].tolist()
        if frozenset(face) not in {frozenset(f) for f in faces}:
            faces.add(tuple(face))
    return verts.to(dtype=dtype, device=device), _faces(sorted(faces), device)


def assert_same_fragments(fast, slow, atol):
    """Face images equal except near-ties (both depths within atol: the two implementations
    each found a face at the same depth) or edge pixels (a barycentric within atol of 0)."""
    differ = fast.pix_to_face != slow.pix_to_face
    tie = (fast.zbuf - slow.zbuf).abs() <= atol
    edge = (fast.bary.min(-1).values <= atol) & (slow.bary.min(-1).values <= atol)
    assert not (differ & ~(tie | edge)).any()
    assert differ.float().mean() < 0.01
    same = ~differ & (fast.pix_to_face >= 0)
    torch.testing.assert_close(fast.bary[same], slow.bary[same], atol=atol, rtol=0)
    torch.testing.assert_close(fast.zbuf[same], slow.zbuf[same], atol=atol, rtol=atol)
    assert torch.equal(fast.zbuf[fast.pix_to_face < 0],
                       torch.full_like(fast.zbuf[fast.pix_to_face < 0], math.inf))


def test_convention_edge_through_pixel_centres(dtype, device):
    # Legs on x = 0 and y = 0, hypotenuse x + y = 4: all pass through pixel centres.
    verts = _tri([(0, 0), (4, 0), (0, 4)], dtype=dtype, device=device)
    ys, xs = torch.meshgrid(torch.arange(6), torch.arange(6), indexing="ij")
    expected = (xs + ys <= 4).to(device)
    for order in ([0, 1, 2], [0, 2, 1]):  # both windings
        frags = rasterize(verts, _faces([order], device), (6, 6))
        assert torch.equal(frags.pix_to_face[0] >= 0, expected)
        naive = rasterize_naive(verts, _faces([order], device), (6, 6))
        assert torch.equal(naive.pix_to_face, frags.pix_to_face)


def test_convention_one_pixel_triangle(dtype, device):
    # A small triangle around the centre (x=2, y=3) covers exactly pixel row 3, column 2.
    verts = _tri([(1.8, 2.8), (2.3, 2.8), (1.8, 3.3)], dtype=dtype, device=device)
    frags = rasterize(verts, _faces([[0, 1, 2]], device), (5, 4))
    expected = torch.full((5, 4), -1, device=device)
    expected[3, 2] = 0
    assert torch.equal(frags.pix_to_face[0], expected)
    # Between four centres: no pixel at all.
    verts = _tri([(2.1, 2.1), (2.9, 2.1), (2.1, 2.9)], dtype=dtype, device=device)
    assert (rasterize(verts, _faces([[0, 1, 2]], device), (5, 4)).pix_to_face < 0).all()


def test_convention_image_spans_half_pixel_borders(device):
    # A quad over [-0.5, W - 0.5] x [-0.5, H - 0.5] (OpenCV: the image's outer border)
    # covers every pixel; moving its left side just past the first column's centres
    # (u = 0) uncovers that column only.
    height, width = 3, 5
    corners = [(-0.5, -0.5), (width - 0.5, -0.5), (width - 0.5, height - 0.5), (-0.5, height - 0.5)]
    verts = _tri(corners, device=device)
    faces = _faces([[0, 1, 2], [0, 2, 3]], device)
    assert (rasterize(verts, faces, (height, width)).pix_to_face >= 0).all()
    verts[0, [0, 3], 0] = 0.01
    frags = rasterize(verts, faces, (height, width))
    assert (frags.pix_to_face[0, :, 0] < 0).all() and (frags.pix_to_face[0, :, 1:] >= 0).all()


def test_convention_nearest_wins_then_lower_index(dtype, device):
    near = _tri([(0, 0), (6, 0), (0, 6)], depth=1.0, dtype=dtype, device=device)[0]
    far = near.clone()
    far[:, 2] = 2.0
    verts = torch.cat([far, near])[None]
    faces = _faces([[0, 1, 2], [3, 4, 5]], device)
    frags = rasterize(verts, faces, (4, 4))
    assert (frags.pix_to_face[frags.pix_to_face >= 0] == 1).all()
    assert (frags.zbuf[frags.pix_to_face >= 0] == 1.0).all()
    # Equal depths: the lower face index wins, whatever the order of the corners.
    verts = torch.cat([near, near.flip(0)])[None]
    for chunk in (1 << 22, 1):  # one group, or one face per group
        frags = rasterize(verts, faces, (4, 4), max_candidates=chunk)
        assert (frags.pix_to_face[frags.pix_to_face >= 0] == 0).all()
    swapped = rasterize(verts, faces.flip(0), (4, 4), max_candidates=1)
    assert (swapped.pix_to_face[swapped.pix_to_face >= 0] == 0).all()


def test_convention_cull_backfaces_keeps_camera_facing(device):
    # A camera-frame triangle whose right-hand normal points to the camera (-z)...
    points = torch.tensor([[[0.0, 0.0, 0.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]]], device=device)
    normal = torch.linalg.cross(points[0, 1] - points[0, 0], points[0, 2] - points[0, 0])
    assert normal[2] < 0
    camera = WeakPerspectiveCamera(torch.ones(1, device=device), torch.zeros(1, 2, device=device))
    front = rasterize_mesh(points, _faces([[0, 1, 2]], device), camera, (8, 8),
                           cull_backfaces=True)
    back = rasterize_mesh(points, _faces([[0, 2, 1]], device), camera, (8, 8),
                          cull_backfaces=True)
    both = rasterize_mesh(points, _faces([[0, 2, 1]], device), camera, (8, 8))
    assert front.mask.any() and not back.mask.any()
    assert torch.equal(both.mask, front.mask)


def test_barycentrics_follow_the_face_vertex_order(dtype, device):
    verts = _tri([(0, 0), (8, 0), (0, 8)], dtype=dtype, device=device)
    verts[0, :, 2] = torch.tensor([1.0, 2.0, 3.0], dtype=dtype)
    frags = rasterize(verts, _faces([[1, 2, 0]], device), (9, 9))
    # pixel (x=2, y=4): corner weights w.r.t. (v1, v2, v0) = (x/8, y/8, 1 - x/8 - y/8).
    expected = torch.tensor([2 / 8, 4 / 8, 2 / 8], dtype=dtype, device=device)
    torch.testing.assert_close(frags.bary[0, 4, 2], expected)
    torch.testing.assert_close(frags.zbuf[0, 4, 2], torch.tensor(1 + 2 / 8 + 2 * 4 / 8,
                                                                 dtype=dtype, device=device))


@pytest.mark.parametrize("perspective", [False, True])
@pytest.mark.parametrize("cull", [False, True])
def test_matches_naive_on_random_meshes(dtype, device, perspective, cull):
    gen = torch.Generator().manual_seed(1)
    atol = 1e-4 if dtype == torch.float32 else 1e-9
    for _ in range(3):
        size = (int(torch.randint(5, 20, (1,), generator=gen)),
                int(torch.randint(5, 20, (1,), generator=gen)))
        verts, faces = random_mesh(gen, 2, 14, 12, size, dtype, device)
        fast = rasterize(verts, faces, size, perspective=perspective, cull_backfaces=cull)
        slow = rasterize_naive(verts, faces, size, perspective=perspective, cull_backfaces=cull)
        assert fast.pix_to_face.dtype == torch.int64 and fast.bary.dtype == dtype
        assert fast.pix_to_face.device == verts.device
        assert_same_fragments(fast, slow, atol)


def test_chunking_does_not_change_the_result(dtype, device):
    # float32 reduces one packed key per chunk, float64 keeps two reductions over chunks.
    gen = torch.Generator().manual_seed(2)
    verts, faces = random_mesh(gen, 3, 30, 40, (24, 31), dtype, device)
    whole = rasterize(verts, faces, (24, 31))
    small = rasterize(verts, faces, (24, 31), max_candidates=7)
    assert torch.equal(whole.pix_to_face, small.pix_to_face)
    assert torch.equal(whole.bary, small.bary) and torch.equal(whole.zbuf, small.zbuf)


def test_batch_equals_views_one_by_one(device):
    gen = torch.Generator().manual_seed(3)
    verts, faces = random_mesh(gen, 4, 30, 40, (17, 23), torch.float32, device)
    whole = rasterize(verts, faces, (17, 23))
    for b in range(4):
        one = rasterize(verts[b:b + 1], faces, (17, 23))
        assert torch.equal(whole.pix_to_face[b], one.pix_to_face[0])
        assert torch.equal(whole.bary[b], one.bary[0])


def test_view_chunks_on_threads_equal_one_chunk(monkeypatch, dtype):
    module = importlib.import_module("kornia_tpose.render.rasterize")  # not the function
    gen = torch.Generator().manual_seed(5)
    verts, faces = random_mesh(gen, 5, 30, 40, (17, 23), dtype, "cpu")
    whole = rasterize(verts, faces, (17, 23))
    monkeypatch.setattr(module, "_FACES_PER_CHUNK", 1)  # one view per chunk, two threads
    chunked = rasterize(verts, faces, (17, 23))
    assert torch.equal(whole.pix_to_face, chunked.pix_to_face)
    assert torch.equal(whole.bary, chunked.bary) and torch.equal(whole.zbuf, chunked.zbuf)
    assert_same_fragments(chunked, rasterize_naive(verts, faces, (17, 23)),
                          1e-4 if dtype == torch.float32 else 1e-9)


def test_launches_on_a_device_do_not_grow_with_the_batch():
    # On a device every chunk of views costs launches and host waits: one chunk there
    # (the CPU's cache-sized chunks would hold 2 of these views each).
    from tests.simulated_device import SimulatedDevice

    counts = []
    for batch in (2, 16):
        gen = torch.Generator().manual_seed(6)
        # 12000 small triangles (as a body mesh's) over the image, in 1 to 3 depth units
        centre = torch.rand(batch, 12000, 1, 3, generator=gen) * torch.tensor([28.0, 24.0, 2.0])
        corner = centre + torch.rand(batch, 12000, 3, 3, generator=gen) * 3.0 - 1.5
        verts = corner.add(torch.tensor([0.0, 0.0, 2.5])).reshape(batch, -1, 3)
        faces = torch.arange(36000).view(12000, 3)
        expected = rasterize(verts, faces, (24, 28))
        with SimulatedDevice() as sim:
            frags = rasterize(verts.to(sim.device), faces.to(sim.device), (24, 28))
            counts.append((sum(sim.ops.values()), sim.synchronisations))
            got = frags.pix_to_face.cpu(), frags.bary.cpu(), frags.zbuf.cpu()
        assert torch.equal(got[0], expected.pix_to_face) and (got[0] >= 0).any()
        assert torch.equal(got[1], expected.bary) and torch.equal(got[2], expected.zbuf)
    assert counts[1] == counts[0]


def test_perspective_barycentrics_match_ray_plane_intersection(dtype, device):
    gen = torch.Generator().manual_seed(4)
    size = (32, 40)
    fx, fy, cx, cy = 50.0, 45.0, 19.5, 15.5
    corners = torch.tensor([[-0.6, -0.5, 2.0], [0.7, -0.3, 4.0], [0.1, 0.6, 3.0]],
                           dtype=torch.float64)
    corners = corners + 0.05 * torch.randn(3, 3, generator=gen, dtype=torch.float64)
    screen = torch.stack([fx * corners[:, 0] / corners[:, 2] + cx,
                          fy * corners[:, 1] / corners[:, 2] + cy, corners[:, 2]], 1)
    frags = rasterize(screen[None].to(dtype=dtype, device=device), _faces([[0, 1, 2]], device),
                      size, perspective=True)
    ys, xs = torch.nonzero(frags.pix_to_face[0] >= 0, as_tuple=True)
    assert len(xs) > 50
    # Ray through each covered pixel centre, intersected with the triangle's plane.
    rays = torch.stack([(xs.double().cpu() - cx) / fx, (ys.double().cpu() - cy) / fy,
                        torch.ones(len(xs), dtype=torch.float64)], 1)
    normal = torch.linalg.cross(corners[1] - corners[0], corners[2] - corners[0])
    t = (corners[0] @ normal) / (rays @ normal)
    hits = rays * t[:, None]
    # Barycentrics of the 3D hit: solve hit = sum_i b_i corner_i with sum b_i = 1.
    system = torch.cat([corners.t(), torch.ones(1, 3, dtype=torch.float64)])
    rhs = torch.cat([hits.t(), torch.ones(1, len(xs), dtype=torch.float64)])
    bary = torch.linalg.lstsq(system, rhs).solution.t()
    tol = 1e-4 if dtype == torch.float32 else 1e-9
    torch.testing.assert_close(frags.bary[0, ys, xs].cpu().double(), bary, atol=tol, rtol=0)
    torch.testing.assert_close(frags.zbuf[0, ys, xs].cpu().double(), hits[:, 2], atol=tol,
                               rtol=tol)


def test_empty_and_off_screen_meshes(device):
    verts = torch.rand(2, 5, 3, device=device)
    empty = rasterize(verts, torch.zeros(0, 3, dtype=torch.int64, device=device), (4, 6))
    assert empty.pix_to_face.shape == (2, 4, 6) and (empty.pix_to_face == -1).all()
    assert torch.isinf(empty.zbuf).all() and (empty.bary == 0).all()
    off = _tri([(10, 10), (20, 10), (10, 20)], device=device)
    assert not rasterize(off, _faces([[0, 1, 2]], device), (4, 6)).mask.any()
    left = _tri([(-20, 0), (-1, 0), (-20, 5)], device=device)
    assert not rasterize(left, _faces([[0, 1, 2]], device), (4, 6)).mask.any()
    # Behind the camera (depth <= 0) with perspective, or non-finite: skipped.
    behind = _tri([(0, 0), (5, 0), (0, 5)], depth=-1.0, device=device)
    assert not rasterize(behind, _faces([[0, 1, 2]], device), (4, 6), perspective=True).mask.any()
    assert rasterize(behind, _faces([[0, 1, 2]], device), (4, 6)).mask.any()
    nan = _tri([(0, 0), (5, 0), (0, math.nan)], device=device)
    assert not rasterize(nan, _faces([[0, 1, 2]], device), (4, 6)).mask.any()
    flat = _tri([(0, 0), (2, 2), (4, 4)], device=device)
    assert not rasterize(flat, _faces([[0, 1, 2]], device), (6, 6)).mask.any()


def test_huge_triangle_covers_the_image(device):
    verts = _tri([(-1e4, -1e4), (1e4, -1e4), (0, 1e4)], device=device)
    frags = rasterize(verts.float(), _faces([[0, 1, 2]], device), (7, 9))
    assert frags.mask.all()
    torch.testing.assert_close(frags.bary.sum(-1), torch.ones(1, 7, 9, device=device))


def test_runs_without_gradients():
    verts = _tri([(0, 0), (4, 0), (0, 4)]).requires_grad_(True)
    frags = rasterize(verts, _faces([[0, 1, 2]]), (5, 5))
    assert not frags.bary.requires_grad and not frags.zbuf.requires_grad


def test_bad_inputs_raise_clear_errors():
    verts = torch.rand(1, 4, 3)
    faces = _faces([[0, 1, 2]])
    with pytest.raises(ShapeError, match="screen_vertices"):
        rasterize(torch.rand(4, 3), faces, (4, 4))
    with pytest.raises(TypeError, match="screen_vertices"):
        rasterize(verts.long(), faces, (4, 4))
    with pytest.raises(ShapeError, match="faces"):
        rasterize(verts, _faces([[0, 1, 2, 3]]), (4, 4))
    with pytest.raises(TypeError, match="faces"):
        rasterize(verts, faces.int(), (4, 4))
    with pytest.raises(ValueError, match=r"faces: expected vertex indices in \[0, 3\]"):
        rasterize(verts, _faces([[0, 1, 4]]), (4, 4))
    with pytest.raises(ValueError, match="image_size"):
        rasterize(verts, faces, (4, 0))
    with pytest.raises(ValueError, match="image_size"):
        rasterize(verts, faces, 4)
    with pytest.raises(ValueError, match="max_candidates"):
        rasterize(verts, faces, (4, 4), max_candidates=0)
    # a bool is no count (True was taken as 1), as for the library's other int options
    for flag in (True, False, np.bool_(True)):
        with pytest.raises(ValueError, match=r"^max_candidates: expected a positive int, got "
                           rf"{flag!r}$"):
            rasterize(verts, faces, (4, 4), max_candidates=flag)
    # a numpy int is a count: the same fragments as the Python int
    numpy_count = rasterize(verts, faces, (4, 4), max_candidates=np.int64(1))
    python_count = rasterize(verts, faces, (4, 4), max_candidates=1)
    assert torch.equal(numpy_count.pix_to_face, python_count.pix_to_face)
    # a string flag counted as True ("no" rasterized in perspective)
    for option in ("perspective", "cull_backfaces"):
        with pytest.raises(TypeError, match=rf"^{option}: expected a bool, got 'no'$"):
            rasterize(verts, faces, (4, 4), **{option: "no"})
    with pytest.raises(TypeError, match="camera"):
        rasterize_mesh(verts, faces, "camera", (4, 4))
    pinhole = PinholeCamera(torch.eye(4)[None].repeat(2, 1, 1), torch.eye(4)[None].repeat(2, 1, 1),
                            torch.ones(2), torch.ones(2))
    # the user's arguments are named (vertices and camera), not the camera's internals
    with pytest.raises(ShapeError, match=r"^camera: expected one camera per sample of "
                       r"vertices \(1\), got a batch of 2 cameras$"):
        rasterize_mesh(verts, faces, pinhole, (4, 4))


def test_rasterize_mesh_weak_perspective_is_to_screen(device):
    gen = torch.Generator().manual_seed(5)
    verts = (torch.rand(2, 20, 3, generator=gen) - 0.5).to(device)
    faces = torch.randint(0, 20, (30, 3), generator=gen).to(device)
    rotation = axis_angle_to_rotmat(torch.randn(2, 3, generator=gen)).to(device)
    camera = WeakPerspectiveCamera(torch.full((2,), 1.5, device=device),
                                   torch.zeros(2, 2, device=device), rotation)
    frags = rasterize_mesh(verts, faces, camera, (16, 12))
    ref = rasterize(camera.to_screen(verts, (16, 12)), faces, (16, 12))
    assert torch.equal(frags.pix_to_face, ref.pix_to_face) and frags.mask.any()


def test_rasterize_mesh_pinhole_projects_with_intrinsics_and_extrinsics(device):
    gen = torch.Generator().manual_seed(6)
    verts = (torch.rand(1, 20, 3, generator=gen, dtype=torch.float64) - 0.5).to(device)
    faces = torch.randint(0, 20, (30, 3), generator=gen).to(device)
    rotation = axis_angle_to_rotmat(torch.randn(1, 3, generator=gen, dtype=torch.float64))
    intrinsics = torch.eye(4, dtype=torch.float64)[None]
    intrinsics[0, 0, 0], intrinsics[0, 1, 1], intrinsics[0, 0, 2], intrinsics[0, 1, 2] = (
        30.0, 28.0, 9.5, 7.0)
    extrinsics = torch.eye(4, dtype=torch.float64)[None]
    extrinsics[0, :3, :3] = rotation
    extrinsics[0, :3, 3] = torch.tensor([0.1, -0.1, 2.5], dtype=torch.float64)
    camera = PinholeCamera(intrinsics.to(device), extrinsics.to(device),
                           torch.full((1,), 16.0, dtype=torch.float64, device=device),
                           torch.full((1,), 20.0, dtype=torch.float64, device=device))
    frags = rasterize_mesh(verts, faces, camera, (16, 20))
    cam_points = verts @ rotation.to(device).transpose(1, 2) + extrinsics[:, :3, 3].to(device)
    screen = torch.stack([30.0 * cam_points[..., 0] / cam_points[..., 2] + 9.5,
                          28.0 * cam_points[..., 1] / cam_points[..., 2] + 7.0,
                          cam_points[..., 2]], -1)
    ref = rasterize_naive(screen, faces, (16, 20), perspective=True)
    assert_same_fragments(frags, ref, 1e-9)
    assert frags.mask.any()


def test_half_precision_is_rasterized_in_float32():
    gen = torch.Generator().manual_seed(7)
    verts, faces = random_mesh(gen, 1, 20, 20, (12, 12), torch.float32, "cpu")
    verts = verts.half()
    half = rasterize(verts, faces, (12, 12))
    full = rasterize(verts.float(), faces, (12, 12))
    assert half.bary.dtype == torch.float16 and half.zbuf.dtype == torch.float16
    assert torch.equal(half.pix_to_face, full.pix_to_face)
    torch.testing.assert_close(half.bary, full.bary.half())
