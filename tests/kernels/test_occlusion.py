"""The native occlusion kernel against the loop reference, bit for bit."""

from __future__ import annotations

import pytest
import torch

import kornia_tpose.kernels.occlusion as occlusion
from kornia_tpose.texture import texel_occlusion, texel_occlusion_naive

needs_kernel = pytest.mark.skipif(not occlusion.native_occlusion_available(),
                                  reason="the native occlusion kernel is not built")

SIZE = (24, 32)


def triangle_soup(seed, batch, faces, texels, dtype, perspective):
    """Random overlapping triangles and texels on a screen of ``SIZE``, with hard cases.

    Corners and texels partly on a half-pixel lattice (texels exactly on edges and
    corners), texels at a corner's depth with no tolerance (ties), a few faces of zero
    area, for a perspective camera a few corners behind it, and texels outside the
    image.
    """
    gen = torch.Generator().manual_seed(seed)
    n = 3 * faces
    height, width = SIZE
    verts = torch.rand(batch, n, 3, generator=gen, dtype=torch.float64)
    verts[..., 0] = verts[..., 0] * (width + 4) - 2
    verts[..., 1] = verts[..., 1] * (height + 4) - 2
    verts[..., 2] = 1.0 + 3.0 * verts[..., 2]
    lattice = torch.rand(batch, n, generator=gen) < 0.3
    verts[..., :2] = torch.where(lattice[..., None], (verts[..., :2] * 2).round() / 2,
                                 verts[..., :2])
    tris = torch.arange(n).reshape(faces, 3)
    tris[:3, 2] = tris[:3, 1]  # zero area
    if perspective:
        verts[:, 3 * 3:3 * 5, 2] *= -1.0  # corners behind the camera
    points = torch.rand(batch, texels, 3, generator=gen, dtype=torch.float64)
    points[..., 0] = points[..., 0] * (width + 2) - 1
    points[..., 1] = points[..., 1] * (height + 2) - 1
    points[..., 2] = 1.0 + 4.0 * points[..., 2]
    on_lattice = torch.rand(batch, texels, generator=gen) < 0.3
    points[..., :2] = torch.where(on_lattice[..., None], (points[..., :2] * 2).round() / 2,
                                  points[..., :2])
    points[:, :texels // 8, :2] = verts[:, :texels // 8, :2]  # on corners
    tolerance = torch.rand(batch, generator=gen, dtype=torch.float64) * 0.05
    # depth ties: at its corner a face's depth is the corner's exactly; no tolerance
    points[0, :texels // 16, 2] = verts[0, :texels // 16, 2]
    tolerance[0] = 0.0
    active = torch.rand(batch, texels, generator=gen) > 0.1
    return (points.to(dtype), verts.to(dtype), tris, tolerance.to(dtype), active)


@needs_kernel
@pytest.mark.parametrize("perspective", [False, True], ids=["weak", "perspective"])
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64], ids=["float32", "float64"])
@pytest.mark.parametrize("seed", [0, 1])
def test_kernel_is_the_loop_reference_bit_for_bit(seed, dtype, perspective, monkeypatch):
    points, verts, tris, tolerance, active = triangle_soup(seed, 3, 60, 300, dtype, perspective)
    args = (points, verts, tris, tolerance, SIZE, perspective)
    slow = texel_occlusion_naive(*args, active=active)
    assert slow.any() and not slow.all()
    calls = []
    original = occlusion.occlusion_of_checked_inputs

    def spy(*a):
        calls.append(1)
        return original(*a)

    import kornia_tpose.texture.visibility as visibility
    monkeypatch.setattr(visibility, "occlusion_of_checked_inputs", spy)
    fast = texel_occlusion(*args, active=active)
    assert calls and fast.dtype == torch.bool
    assert torch.equal(fast, slow)


@needs_kernel
def test_views_shared_out_over_a_team_give_the_same_result(stand_in_team):
    """A stand-in for ``GOMP_parallel`` runs the views on three threads at once."""
    points, verts, tris, tolerance, active = triangle_soup(5, 5, 60, 300, torch.float32, False)

    args = (points, verts, tris, tolerance, SIZE)
    stand_in_team.alone()
    alone = texel_occlusion(*args, active=active)
    stand_in_team.use(3)
    shared = texel_occlusion(*args, active=active)
    assert stand_in_team.requested == [(3, 0)]
    assert torch.equal(shared, alone)
    assert torch.equal(alone, texel_occlusion_naive(*args, active=active))


@needs_kernel
def test_the_pytorch_path_runs_where_the_kernel_is_turned_off(monkeypatch):
    points, verts, tris, tolerance, active = triangle_soup(2, 2, 40, 200, torch.float64, False)
    args = (points, verts, tris, tolerance, SIZE)
    native = texel_occlusion(*args, active=active)
    monkeypatch.setenv("KORNIA_TPOSE_NATIVE", "0")
    assert not occlusion.native_occlusion_available()
    assert occlusion.native_occlusion(points, verts, tris, tolerance, False, active) is None
    assert torch.equal(texel_occlusion(*args, active=active), native)


@needs_kernel
def test_empty_inputs_and_other_dtypes():
    points, verts, tris, tolerance, active = triangle_soup(3, 2, 20, 50, torch.float32, False)
    none = torch.zeros_like(active)
    assert not occlusion.native_occlusion(points, verts, tris, tolerance, False, none).any()
    out = occlusion.native_occlusion(points, verts, tris[:0], tolerance, False, active)
    assert out.shape == active.shape and not out.any()
    out = occlusion.native_occlusion(points[:0], verts[:0], tris, tolerance[:0], False,
                                     active[:0])
    assert out.shape == (0, active.shape[1])
    half = (points.half(), verts.half(), tris, tolerance.half(), False, active)
    assert occlusion.native_occlusion(*half) is None  # texel_occlusion casts to float32 first
