"""Property tests of per-texel occlusion on random small meshes.

Two references: an independent numpy brute force written from the docstring of
:func:`kornia_tpose.texture.texel_occlusion` (every queried texel inside the image
against every face: covered where its barycentric coordinates are all ``>= 0``, faces
of zero screen area and, for a perspective camera, faces with a corner at ``z <= 0``
skipped, occluded where the face's depth there, ``sum w z`` or ``1 / sum (w / z)``,
is below the texel's depth minus the tolerance), and the library's loop reference
:func:`~kornia_tpose.texture.visibility.texel_occlusion_naive`, which the native
kernel is documented to equal bit for bit (so that comparison is exact, on scenes
with texels on half-pixel lattices, on corners and at a corner's depth: the ties).

The brute force computes the same quantities in another order, so where a texel lies
within rounding of an edge or of the depth threshold the two may differ: such texels
(a barycentric coordinate or the depth margin within ``1e-9`` of zero, relative to
the scene's size) are left out of that comparison (exactly on an edge either answer
is one of the two roundings); the exact comparison with the loop reference covers
them.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import given  # noqa: E402
from hypothesis import strategies as st  # noqa: E402
from property_settings import property_settings  # noqa: E402

from kornia_tpose.texture import texel_occlusion, texel_occlusion_naive  # noqa: E402

SETTINGS = property_settings(100)


@st.composite
def scenes(draw, lattice):
    """Random triangle meshes and texels on a small screen (values from a drawn seed).

    Half the texels are put on the faces (random barycentric points, at the face's
    depth plus an offset in ``[-1, 1]``), so that occlusion and its absence are both
    common.
    """
    height, width = draw(st.integers(1, 12)), draw(st.integers(1, 12))
    batch, verts = draw(st.integers(1, 3)), draw(st.integers(3, 12))
    count, nfaces = draw(st.integers(1, 30)), draw(st.integers(1, 10) | st.just(0))
    perspective = draw(st.booleans())
    gen = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    faces = gen.integers(0, verts, (nfaces, 3))
    v = gen.random((batch, verts, 3))
    p = gen.random((batch, count, 3))
    for a in (v, p):
        a[..., 0] = a[..., 0] * (width + 3) - 1.5
        a[..., 1] = a[..., 1] * (height + 3) - 1.5
    v[..., 2] = v[..., 2] * 4 - (0.5 if perspective else 2.0)  # some corners behind (z <= 0)
    p[..., 2] = p[..., 2] * 4 + 0.5
    if nfaces:
        on_face = gen.random((batch, count)) < 0.5
        weights = gen.dirichlet(np.ones(3), (batch, count))
        chosen = faces[gen.integers(0, nfaces, (batch, count))]  # (B, M, 3)
        corners = np.take_along_axis(v[:, None], chosen[..., None], axis=2)  # (B, M, 3, 3)
        inside = (weights[..., None] * corners).sum(2)
        inside[..., 2] += gen.random((batch, count)) * 2 - 1
        p = np.where(on_face[..., None], inside, p)
    if lattice:
        snap = gen.random((batch, verts)) < 0.4
        v[..., :2] = np.where(snap[..., None], np.round(v[..., :2] * 2) / 2, v[..., :2])
        snap = gen.random((batch, count)) < 0.4
        p[..., :2] = np.where(snap[..., None], np.round(p[..., :2] * 2) / 2, p[..., :2])
        on = min(count, verts) // 2
        p[:, :on, :2] = v[:, :on, :2]  # texels on corners
        p[:, :on // 2, 2] = v[:, :on // 2, 2]  # at a corner's depth: ties
    tolerance = np.where(gen.random(batch) < 0.3, 0.0, gen.random(batch))
    active = gen.random((batch, count)) < 0.9
    return (torch.from_numpy(p), torch.from_numpy(v), torch.from_numpy(faces),
            torch.from_numpy(tolerance), (height, width), perspective, torch.from_numpy(active))


def brute_force(points, verts, faces, tolerance, size, perspective, active):
    """``(occluded, ambiguous)`` ``(B, M)`` bool, per the docstring (numpy, float64)."""
    p, v, f = points.numpy(), verts.numpy(), faces.numpy()
    height, width = size
    batch, count = p.shape[:2]
    occluded = np.zeros((batch, count), bool)
    ambiguous = np.zeros((batch, count), bool)
    scale = 1e-9 * (max(height, width) + 4) ** 2
    for b in range(batch):
        for m in range(count):
            u, w_, z = p[b, m]
            if not (active[b, m] and 0 <= u <= width - 1 and 0 <= w_ <= height - 1):
                continue
            for face in f:
                (ax, ay, az), (bx, by, bz), (cx, cy, cz) = v[b, face]
                area = (bx - ax) * (cy - ay) - (cx - ax) * (by - ay)
                if area == 0 or (perspective and min(az, bz, cz) <= 0):
                    continue
                # barycentric coordinates as signed sub-areas over the area
                l0 = ((bx - u) * (cy - w_) - (cx - u) * (by - w_))
                l1 = ((cx - u) * (ay - w_) - (ax - u) * (cy - w_))
                l2 = ((ax - u) * (by - w_) - (bx - u) * (ay - w_))
                bary = np.array([l0, l1, l2]) / area
                near_edge = np.any(np.abs([l0, l1, l2]) <= scale)
                if np.all(bary >= 0) or near_edge:
                    depth = 1.0 / (bary[0] / az + bary[1] / bz + bary[2] / cz) if perspective \
                        else bary[0] * az + bary[1] * bz + bary[2] * cz
                    margin = (z - tolerance[b].item()) - depth
                    if near_edge or abs(margin) <= 1e-9 * (abs(z) + abs(depth) + 1):
                        ambiguous[b, m] = True
                    elif margin > 0:
                        occluded[b, m] = True
    return occluded, ambiguous & ~occluded


@SETTINGS
@given(scene=scenes(lattice=False), dtype=st.sampled_from([torch.float64, torch.float32]))
def test_occlusion_is_the_brute_force(scene, dtype):
    points, verts, faces, tolerance, size, perspective, active = scene
    points, verts, tolerance = points.to(dtype), verts.to(dtype), tolerance.to(dtype)
    got = texel_occlusion(points, verts, faces, tolerance, size, perspective, active=active)
    assert got.dtype == torch.bool and got.shape == active.shape
    ref, ambiguous = brute_force(points.double(), verts.double(), faces, tolerance.double(),
                                 size, perspective, active)
    hypothesis.event(f"occluded texels: {int(ref.sum()) > 0}")
    keep = ~ambiguous
    hypothesis.event(f"texels within rounding of an edge or the depth: {bool(ambiguous.any())}")
    np.testing.assert_array_equal(got.numpy()[keep], ref[keep])


@SETTINGS
@given(scene=scenes(lattice=True), dtype=st.sampled_from([torch.float64, torch.float32]))
def test_occlusion_is_the_loop_reference_bit_for_bit_with_ties(scene, dtype):
    points, verts, faces, tolerance, size, perspective, active = scene
    args = (points.to(dtype), verts.to(dtype), faces, tolerance.to(dtype), size, perspective)
    got = texel_occlusion(*args, active=active)
    slow = texel_occlusion_naive(*args, active=active)
    assert torch.equal(got, slow)
