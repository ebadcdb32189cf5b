"""Property tests of the consistency and keypoint losses against loops over their formulas.

Each reference is a plain Python/numpy loop, in float64, written from the docstring
(and ``docs/conventions.rst``): the pairs ``i < j`` of one group (``"all"``: by ``i``
then ``j``; ``"consecutive"``: each frame with the next one of its group, by group
id then batch order), the penalties ``|x|``, ``x^2`` and ``sqrt(x^2 + eps^2) - eps``,
the texture loss's co-visibility ``m_ij = w_i w_j`` (``w = V * texel_weight``) and
its pooled normalisation ``C sum m``, the photometric gain and bias
``g = (cov + eps) / (var + eps)``, ``b = mean_t - g mean_s`` on the co-visible
texels, the keypoint loss's confidence-weighted mean of the per-keypoint sums (with a
weak-perspective camera, ``s Π(R X) + t``, or a kornia pinhole camera, whose OpenCV
pixels ``u`` become ``(u + 0.5) 2 / W - 1``), and the mesh loss's change of frame
``X_f = R_f R_b^T (X_b - t_b) + t_f``.

Hard cases drawn on purpose: groups of one frame, all-invisible texels (and NaN
there, which must not be read), zero confidences (NaN keypoints there), empty pair
lists. Tolerances: every loss is a ratio of two sums of ``n`` non-negative terms,
each computed with a few roundings, so its relative error is below ``2 (n + 4) eps``
(the recursive-summation bound for non-negative terms); the photometric fit
additionally divides by ``var + photometric_eps``, which amplifies the rounding of its
sums (``n eps`` relative to values of order 1) by at most ``1 / photometric_eps``
(drawn in ``[1e-4, 1]``, so that the ridge matters).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

hypothesis = pytest.importorskip("hypothesis")
scipy_rotation = pytest.importorskip("scipy.spatial.transform")
from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402
from hypothesis.extra import numpy as hnp  # noqa: E402
from property_settings import DTYPES, EPS, normal_floats, property_settings  # noqa: E402

from kornia_tpose.geometry import WeakPerspectiveCamera  # noqa: E402
from kornia_tpose.losses import (  # noqa: E402
    keypoint_loss,
    mesh_consistency_loss,
    shape_consistency_loss,
    texture_consistency_loss,
)

Rotation = scipy_rotation.Rotation
SETTINGS = property_settings(50)
PENALTIES = ["l1", "l2", "charbonnier"]
VALUES = normal_floats(-2.0, 2.0)


def rho(x, penalty, eps):
    if penalty == "l1":
        return abs(x)
    if penalty == "l2":
        return x * x
    return math.sqrt(x * x + eps * eps) - eps


def pairs_of(group, mode):
    ids = [int(g) for g in group]
    if mode == "all":
        return [(i, j) for i in range(len(ids)) for j in range(i + 1, len(ids))
                if ids[i] == ids[j]]
    out = []
    for gid in sorted(set(ids)):
        members = [k for k in range(len(ids)) if ids[k] == gid]
        out += list(zip(members[:-1], members[1:]))
    return out


def _rtol(dtype, terms):
    return 2 * (terms + 4) * EPS[dtype]


groups = st.lists(st.integers(0, 3), min_size=1, max_size=6).map(
    lambda g: torch.tensor(g, dtype=torch.int64))


@SETTINGS
@given(data=st.data(), group=groups, channels=st.integers(1, 3), height=st.integers(1, 4),
       width=st.integers(1, 4), pairs=st.sampled_from(["all", "consecutive"]),
       penalty=st.sampled_from(PENALTIES), eps=st.floats(1e-3, 1.0),
       dtype=st.sampled_from(DTYPES), weighted=st.booleans(),
       visibility_kind=st.sampled_from(["soft", "binary", "bool", "none_visible"]),
       photometric=st.booleans(), photometric_eps=st.floats(1e-4, 1.0))
def test_texture_consistency_is_the_loop_over_pairs_and_texels(
        data, group, channels, height, width, pairs, penalty, eps, dtype, weighted,
        visibility_kind, photometric, photometric_eps):
    batch = group.shape[0]
    texture = data.draw(hnp.arrays(np.float64, (batch, channels, height, width),
                                   elements=st.floats(0.0, 1.0)))
    vis = data.draw(hnp.arrays(np.float64, (batch, 1, height, width),
                               elements=st.floats(0.0, 1.0)))
    if visibility_kind in ("binary", "bool"):
        vis = (vis > 0.5).astype(np.float64)
    elif visibility_kind == "none_visible":
        vis = np.zeros_like(vis)
    weight = data.draw(hnp.arrays(np.float64, vis.shape, elements=st.floats(0.0, 3.0))) \
        if weighted else np.ones_like(vis)
    w = vis * weight
    # what a texel of weight 0 holds is never read: NaN there
    texture = np.where(w > 0, texture, np.nan)
    if photometric and dtype == torch.float32:
        dtype = torch.float64  # the fit's sums in float32 would need their own analysis
    tex_t = torch.from_numpy(texture).to(dtype)
    vis_t = torch.from_numpy(vis > 0.5) if visibility_kind == "bool" \
        else torch.from_numpy(vis).to(dtype)
    tw_t = torch.from_numpy(weight).to(dtype) if weighted else None
    kwargs = dict(pairs=pairs, penalty=penalty, eps=eps, photometric=photometric,
                  photometric_eps=photometric_eps, texel_weight=tw_t)
    mean = texture_consistency_loss(tex_t, vis_t, group, **kwargs)
    per_pair = texture_consistency_loss(tex_t, vis_t, group, reduction="none", **kwargs)
    tex = tex_t.double().numpy()
    w = (vis_t.double().numpy() * (weight if weighted else 1.0))
    num_total, den_total, ref_pairs = 0.0, 0.0, []
    for i, j in pairs_of(group, pairs):
        m = w[i, 0] * w[j, 0]
        gain, bias = np.ones(channels), np.zeros(channels)
        if photometric and m.sum() > 0:
            for c in range(channels):
                a, b = np.where(m > 0, tex[i, c], 0.0), np.where(m > 0, tex[j, c], 0.0)
                n = m.sum()
                ma, mb = (m * a).sum() / n, (m * b).sum() / n
                var = (m * (a - ma) ** 2).sum() / n
                cov = (m * (a - ma) * (b - mb)).sum() / n
                gain[c] = (cov + photometric_eps) / (var + photometric_eps)
                bias[c] = mb - gain[c] * ma
        num = 0.0
        for c in range(channels):
            for r in range(height):
                for q in range(width):
                    if m[r, q] > 0:
                        num += m[r, q] * rho(gain[c] * tex[i, c, r, q] + bias[c]
                                             - tex[j, c, r, q], penalty, eps)
        den = channels * m.sum()
        ref_pairs.append(num / den if den > 0 else 0.0)
        num_total += num
        den_total += den
    ref = num_total / den_total if den_total > 0 else 0.0
    terms = max(batch * batch * channels * height * width, 1)
    rtol = _rtol(dtype, terms) * (1 / photometric_eps if photometric else 1.0)
    assert mean.shape == () and per_pair.shape == (len(ref_pairs),)
    np.testing.assert_allclose(float(mean), ref, rtol=rtol, atol=rtol * 1e-3)
    np.testing.assert_allclose(per_pair.double().numpy(), np.array(ref_pairs), rtol=rtol,
                               atol=rtol * 1e-3)
    if den_total == 0:  # no co-visible texel: exactly 0
        assert float(mean) == 0.0


@SETTINGS
@given(data=st.data(), group=groups, k=st.integers(1, 5),
       pairs=st.sampled_from(["all", "consecutive"]), penalty=st.sampled_from(PENALTIES),
       eps=st.floats(1e-3, 1.0), dtype=st.sampled_from(DTYPES))
def test_shape_consistency_is_the_mean_over_pairs_and_coefficients(data, group, k, pairs,
                                                                   penalty, eps, dtype):
    betas = torch.from_numpy(data.draw(hnp.arrays(np.float64, (group.shape[0], k),
                                                  elements=VALUES))).to(dtype)
    got = float(shape_consistency_loss(betas, group, pairs=pairs, penalty=penalty, eps=eps))
    b = betas.double().numpy()
    found = pairs_of(group, pairs)
    total = sum(rho(b[i, c] - b[j, c], penalty, eps) for i, j in found for c in range(k))
    ref = total / (len(found) * k) if found else 0.0
    np.testing.assert_allclose(got, ref, rtol=_rtol(dtype, max(len(found) * k, 1)),
                               atol=EPS[dtype])


@SETTINGS
@given(data=st.data(), batch=st.integers(1, 4), k=st.integers(1, 6),
       penalty=st.sampled_from(PENALTIES), eps=st.floats(1e-3, 1.0),
       dtype=st.sampled_from(DTYPES), with_camera=st.booleans(), spin_style=st.booleans(),
       rotated=st.booleans(), reduction=st.sampled_from(["mean", "none"]))
def test_keypoint_loss_is_the_confidence_weighted_mean(data, batch, k, penalty, eps, dtype,
                                                       with_camera, spin_style, rotated,
                                                       reduction):
    dim = 3 if with_camera else 2
    points = data.draw(hnp.arrays(np.float64, (batch, k, dim), elements=VALUES))
    xy = data.draw(hnp.arrays(np.float64, (batch, k, 2), elements=VALUES))
    conf = data.draw(hnp.arrays(np.float64, (batch, k), elements=st.one_of(
        st.just(0.0), st.floats(0.0, 1.0))))
    xy = np.where(conf[..., None] > 0, xy, np.nan)  # missing keypoints: never read
    scale = data.draw(hnp.arrays(np.float64, batch, elements=st.floats(0.1, 2.0)))
    trans = data.draw(hnp.arrays(np.float64, (batch, 2), elements=VALUES))
    rot = None
    if rotated:
        quats = data.draw(hnp.arrays(np.float64, (batch, 4), elements=st.floats(-1.0, 1.0)))
        hypothesis.assume(np.all(np.linalg.norm(quats, axis=-1) > 1e-3))
        rot = Rotation.from_quat(quats).as_matrix()
    to = lambda a: torch.from_numpy(np.ascontiguousarray(a)).to(dtype)  # noqa: E731
    camera = WeakPerspectiveCamera(to(scale), to(trans), None if rot is None else to(rot)) \
        if with_camera else None
    if spin_style:
        keypoints, confidence = to(np.concatenate([xy, conf[..., None]], -1)), None
    else:
        keypoints, confidence = to(xy), to(conf)
    got = keypoint_loss(to(points), keypoints, confidence, camera=camera, penalty=penalty,
                        eps=eps, reduction=reduction).double().numpy()
    # the reference, from the (rounded) inputs in float64
    p = to(points).double().numpy()
    kp, c = to(xy).double().numpy(), to(conf).double().numpy()
    s, t = to(scale).double().numpy(), to(trans).double().numpy()
    r = None if rot is None else to(rot).double().numpy()
    nums, dens = np.zeros(batch), np.zeros(batch)
    for b in range(batch):
        for j in range(k):
            if c[b, j] == 0:
                continue
            if with_camera:
                cam = p[b, j] if r is None else r[b] @ p[b, j]
                proj = s[b] * cam[:2] + t[b]
            else:
                proj = p[b, j]
            nums[b] += c[b, j] * sum(rho(proj[d] - kp[b, j, d], penalty, eps) for d in range(2))
            dens[b] += c[b, j]
    if reduction == "none":
        ref = np.where(dens > 0, nums / np.where(dens > 0, dens, 1.0), 0.0)
    else:
        ref = nums.sum() / dens.sum() if dens.sum() > 0 else 0.0
    # a projected coordinate carries ~4 roundings of magnitude <= 2 * 3.5 + 2; the
    # penalty's derivative is at most 2 * 20 (l2 of residuals <= 20): absolute terms
    atol = 4 * 9 * 40 * EPS[dtype]
    np.testing.assert_allclose(got, ref, rtol=_rtol(dtype, batch * k * 2), atol=atol)


@SETTINGS
@given(data=st.data(), group=groups, count=st.integers(0, 5),
       pairs=st.sampled_from(["all", "consecutive"]), penalty=st.sampled_from(PENALTIES),
       eps=st.floats(1e-3, 1.0), dtype=st.sampled_from(DTYPES),
       extrinsics=st.sampled_from(["none", "rotation", "both"]), center=st.booleans(),
       reduction=st.sampled_from(["mean", "none"]))
def test_mesh_consistency_is_the_loop_in_the_first_view(data, group, count, pairs, penalty,
                                                        eps, dtype, extrinsics, center,
                                                        reduction):
    batch = group.shape[0]
    verts = data.draw(hnp.arrays(np.float64, (batch, count, 3), elements=VALUES))
    to = lambda a: torch.from_numpy(np.ascontiguousarray(a)).to(dtype)  # noqa: E731
    rot = trans = None
    if extrinsics != "none":
        quats = data.draw(hnp.arrays(np.float64, (batch, 4), elements=st.floats(-1.0, 1.0)))
        hypothesis.assume(np.all(np.linalg.norm(quats, axis=-1) > 1e-3))
        rot = Rotation.from_quat(quats).as_matrix()
    if extrinsics == "both":
        trans = data.draw(hnp.arrays(np.float64, (batch, 3), elements=VALUES))
    got = mesh_consistency_loss(to(verts), group, rotation=None if rot is None else to(rot),
                                translation=None if trans is None else to(trans),
                                center=center, pairs=pairs, penalty=penalty, eps=eps,
                                reduction=reduction).double().numpy()
    v = to(verts).double().numpy()
    r = None if rot is None else to(rot).double().numpy()
    t = np.zeros((batch, 3)) if trans is None else to(trans).double().numpy()
    ids = [int(g) for g in group]
    moved = v.copy()
    if r is not None:
        for b in range(batch):
            f = ids.index(ids[b])  # the first view of b's group
            for n in range(count):
                moved[b, n] = r[f] @ r[b].T @ (v[b, n] - t[b]) + t[f]
    if center and count:
        moved = moved - moved.mean(1, keepdims=True)
    found = pairs_of(group, pairs)
    per_pair = [sum(rho(moved[i, n, d] - moved[j, n, d], penalty, eps)
                    for n in range(count) for d in range(3)) / max(3 * count, 1)
                for i, j in found]
    ref = np.array(per_pair) if reduction == "none" else \
        (np.mean(per_pair) if per_pair else 0.0)
    # the change of frame: ~12 roundings of magnitude <= 2 * 3.5 + 2 per coordinate
    atol = 12 * 9 * 40 * EPS[dtype]
    np.testing.assert_allclose(got, ref, rtol=_rtol(dtype, max(len(found) * count * 3, 1)),
                               atol=atol)


@settings(SETTINGS, max_examples=30)
@given(data=st.data(), batch=st.integers(1, 3), k=st.integers(1, 6),
       penalty=st.sampled_from(PENALTIES), dtype=st.sampled_from(DTYPES),
       size=st.tuples(st.integers(8, 640), st.integers(8, 640)))
def test_keypoint_loss_with_a_pinhole_camera_normalises_its_pixels(data, batch, k, penalty,
                                                                   dtype, size):
    """kornia's ``PinholeCamera``: ``x = (u + 0.5) 2 / W - 1`` of its OpenCV pixels.

    The pixels are ``u = fx P_x / P_z + cx`` with ``P = R X + T`` (numpy); points lie
    at depths ``P_z >= 1.5`` and focal lengths in ``[W / 4, 2 W]``, so normalised
    coordinates stay below ``~10`` and each carries ~8 roundings of that size.
    """
    from kornia.geometry.camera import PinholeCamera

    height, width = size
    points = data.draw(hnp.arrays(np.float64, (batch, k, 3), elements=VALUES))
    xy = data.draw(hnp.arrays(np.float64, (batch, k, 2), elements=VALUES))
    conf = data.draw(hnp.arrays(np.float64, (batch, k), elements=st.one_of(
        st.just(0.0), st.floats(0.0, 1.0))))
    focal = data.draw(hnp.arrays(np.float64, (batch, 2), elements=st.floats(0.25, 2.0)))
    centre = data.draw(hnp.arrays(np.float64, (batch, 2), elements=st.floats(0.0, 1.0)))
    quats = data.draw(hnp.arrays(np.float64, (batch, 4), elements=st.floats(-1.0, 1.0)))
    hypothesis.assume(np.all(np.linalg.norm(quats, axis=-1) > 1e-3))
    rot = Rotation.from_quat(quats).as_matrix()
    trans = np.concatenate([data.draw(hnp.arrays(np.float64, (batch, 2), elements=VALUES)),
                            np.full((batch, 1), 5.0)], -1)
    intrinsics = np.tile(np.eye(4), (batch, 1, 1))
    intrinsics[:, 0, 0], intrinsics[:, 1, 1] = focal[:, 0] * width, focal[:, 1] * width
    intrinsics[:, 0, 2], intrinsics[:, 1, 2] = centre[:, 0] * width, centre[:, 1] * height
    extrinsics = np.tile(np.eye(4), (batch, 1, 1))
    extrinsics[:, :3, :3], extrinsics[:, :3, 3] = rot, trans
    to = lambda a: torch.from_numpy(np.ascontiguousarray(a)).to(dtype)  # noqa: E731
    camera = PinholeCamera(to(intrinsics), to(extrinsics), to(np.full(batch, float(height))),
                           to(np.full(batch, float(width))))
    got = float(keypoint_loss(to(points), to(xy), to(conf), camera=camera, penalty=penalty))
    p, kp, c = to(points).double().numpy(), to(xy).double().numpy(), to(conf).double().numpy()
    kk, ee = to(intrinsics).double().numpy(), to(extrinsics).double().numpy()
    num = den = 0.0
    for b in range(batch):
        for j in range(k):
            if c[b, j] == 0:
                continue
            cam = ee[b, :3, :3] @ p[b, j] + ee[b, :3, 3]
            u = kk[b, 0, 0] * cam[0] / cam[2] + kk[b, 0, 2]
            v = kk[b, 1, 1] * cam[1] / cam[2] + kk[b, 1, 2]
            x, y = (u + 0.5) * 2 / width - 1, (v + 0.5) * 2 / height - 1
            num += c[b, j] * (rho(x - kp[b, j, 0], penalty, 1e-3)
                              + rho(y - kp[b, j, 1], penalty, 1e-3))
            den += c[b, j]
    ref = num / den if den > 0 else 0.0
    atol = 8 * 10 * 2 * 12 * EPS[dtype]  # roundings x size x 2 coordinates x l2's slope
    np.testing.assert_allclose(got, ref, rtol=_rtol(dtype, batch * k * 2), atol=atol)
