"""Property tests of MPJPE, PA-MPJPE and the Procrustes alignment against numpy and scipy.

References, both in float64: a textbook per-sample similarity Procrustes written with
numpy (Umeyama 1991: centre, SVD of the cross-covariance, reflection excluded by
``diag(1, 1, sign det(U V^T))``, ``s = tr(D S) / var(x)``, ``s = 0`` for a set whose
points coincide), cross-checked on non-degenerate sets with scipy's
``Rotation.align_vectors`` (the Kabsch rotation, always proper) followed by the
least-squares scale; and an explicit loop over samples and joints for MPJPE (and
N-MPJPE, the prediction scaled by ``<x, y> / <x, x>``).

Degenerate sets (collinear, coplanar, identical to the target, collapsed to one
point) have several optimal rotations but one set of aligned points (the rotation
is free only about a line or plane that the points do not leave), so the aligned
points and the error are compared there, the rotation only where the singular values
of the cross-covariance are well separated.

Tolerances: the aligned points carry a rounding of a few ``eps`` times the size of
the sets, amplified by the SVD by at most the ratio of the covariance's norm to a
gap of its singular values; since the rotation is free exactly where a gap closes,
and an error of the rotation moves a point only by its spread across that gap, the
amplification stays bounded (the spread shrinks with the gap). The tests allow
``256 eps M`` with ``M = |source| s + |target|`` (the largest coordinates), times
1000 for millimetres.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import torch

hypothesis = pytest.importorskip("hypothesis")
scipy_rotation = pytest.importorskip("scipy.spatial.transform")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402
from hypothesis.extra import numpy as hnp  # noqa: E402
from property_settings import DTYPES, EPS, normal_floats, property_settings  # noqa: E402

from kornia_tpose.metrics import mpjpe, n_mpjpe, pa_mpjpe  # noqa: E402
from kornia_tpose.metrics.procrustes import procrustes_align  # noqa: E402

Rotation = scipy_rotation.Rotation
SETTINGS = property_settings(40, HealthCheck.filter_too_much)
COORD = normal_floats(-2.0, 2.0)
KINDS = ["generic", "generic", "coplanar", "collinear", "identical", "similar", "collapsed",
         "collapsed_target"]


def umeyama(x, y):
    """Similarity Procrustes of one sample ``(N, 3) -> (N, 3)``: ``(aligned, s, R, t)``."""
    mx, my = x.mean(0), y.mean(0)
    xc, yc = x - mx, y - my
    n = x.shape[0]
    cov = yc.T @ xc / n
    var = (xc ** 2).sum() / n
    u, d, vt = np.linalg.svd(cov)
    fix = np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt)) or 1.0])
    rot = u @ fix @ vt
    # the documented s = 0 where the points of a set coincide (exactly: a centroid's
    # rounding must not make a spread of them)
    collapsed = bool(np.all(x == x[0])) or bool(np.all(y == y[0]))
    scale = 0.0 if collapsed else np.trace(np.diag(d) @ fix) / var
    trans = my - scale * rot @ mx
    return (scale * x @ rot.T + trans), scale, rot, trans, d


def kabsch_scipy(x, y):
    """The same alignment with scipy's Kabsch rotation and the least-squares scale."""
    xc, yc = x - x.mean(0), y - y.mean(0)
    if not (xc ** 2).sum() > 0:
        return np.broadcast_to(y.mean(0), y.shape)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        rot = Rotation.align_vectors(yc, xc)[0].as_matrix()  # min sum |yc - R xc|^2
    turned = xc @ rot.T
    scale = (turned * yc).sum() / (xc ** 2).sum()
    return scale * turned + y.mean(0)


@st.composite
def point_pairs(draw, dtype):
    """``(source (B, N, 3), target (B, N, 3))`` with degenerate samples mixed in."""
    batch, count = draw(st.integers(1, 3)), draw(st.integers(1, 9))
    sources, targets, kinds = [], [], []
    for _ in range(batch):
        kind = draw(st.sampled_from(KINDS))
        y = draw(hnp.arrays(np.float64, (count, 3), elements=COORD))
        x = draw(hnp.arrays(np.float64, (count, 3), elements=COORD))
        quat = draw(hnp.arrays(np.float64, 4, elements=st.floats(-1.0, 1.0)))
        hypothesis.assume(np.linalg.norm(quat) > 1e-3)
        rot = Rotation.from_quat(quat).as_matrix()
        if kind == "coplanar":  # both sets in (rotated) planes
            x[:, 2] = 0.0
            x = x @ rot.T
            y[:, 1] = 0.5
        elif kind == "collinear":
            a = draw(hnp.arrays(np.float64, (count, 1), elements=COORD))
            x = a * rot[0] + 0.25
        elif kind == "identical":
            x = y.copy()
        elif kind == "similar":  # an exact similarity of the target
            x = 0.7 * y @ rot.T - 0.3
        elif kind == "collapsed":  # dyadic: the centroid of the copies is exact
            x = np.broadcast_to(np.round(x[:1] * 8) / 8, x.shape).copy()
        elif kind == "collapsed_target":
            y = np.broadcast_to(y[:1], y.shape).copy()
        sources.append(x)
        targets.append(y)
        kinds.append(kind)
    to = lambda a: torch.from_numpy(np.stack(a)).to(dtype)  # noqa: E731
    return to(sources), to(targets), kinds


def _tol(dtype, x, y, scale=1.0):
    size = float(np.abs(x).max()) * max(scale, 1.0) + float(np.abs(y).max()) + 1e-300
    return 256 * EPS[dtype] * size


@SETTINGS
@given(data=st.data(), dtype=st.sampled_from(DTYPES))
def test_procrustes_align_is_umeyama(data, dtype):
    source, target, kinds = data.draw(point_pairs(dtype))
    result = procrustes_align(source, target)
    for b, kind in enumerate(kinds):
        x, y = source[b].double().numpy(), target[b].double().numpy()
        aligned, scale, rot, trans, d = umeyama(x, y)
        tol = _tol(dtype, x, y, scale)
        got = result.aligned[b].double().numpy()
        assert np.isfinite(got).all()
        # the optimum: the residual of the reference's alignment (every optimal rotation
        # has it, also where the optimal rotation is not unique)
        cost, best = ((got - y) ** 2).sum(), ((aligned - y) ** 2).sum()
        size = float(np.abs(y).max()) + float(np.abs(got).max()) + tol
        np.testing.assert_allclose(cost, best, rtol=0, atol=4 * x.shape[0] * tol * size,
                                   err_msg=kind)
        # the aligned points themselves where the optimum is one: a collapsed set (s = 0),
        # or distinct singular values of which at most the last is zero (coplanar sets
        # included: det R = +1 fixes the third axis); a rank-one covariance (a target
        # whose points all but one coincide, collinear sets) leaves the rotation free
        # about an axis, and the aligned points with it
        unique = scale == 0.0 or (d[1] > 1e-2 * d[0]
                                  and min(d[0] - d[1], d[1] - d[2]) > 1e-2 * d[0])
        if unique:
            np.testing.assert_allclose(got, aligned, rtol=0, atol=tol, err_msg=kind)
        np.testing.assert_allclose(float(result.scale[b]), scale, rtol=0,
                                   atol=tol / max(float(np.abs(x).max()), 1e-300), err_msg=kind)
        r = result.rotation[b].double().numpy()
        np.testing.assert_allclose(r.T @ r, np.eye(3), rtol=0, atol=64 * EPS[dtype])
        np.testing.assert_allclose(np.linalg.det(r), 1.0, rtol=0, atol=64 * EPS[dtype])
        # the stated relation between the fields
        np.testing.assert_allclose(
            got, float(result.scale[b]) * x @ r.T + result.translation[b].double().numpy(),
            rtol=0, atol=tol)
        # a unique rotation: well-separated singular values, none zero
        if d[2] > 1e-2 * d[0] and min(d[0] - d[1], d[1] - d[2]) > 1e-2 * d[0]:
            np.testing.assert_allclose(r, rot, rtol=0, atol=tol * 1e2 / max(d[0], 1e-300))
        if unique and kind in ("generic", "similar") and x.shape[0] >= 4:
            np.testing.assert_allclose(got, kabsch_scipy(x, y), rtol=0, atol=tol * 1e2)


@SETTINGS
@given(data=st.data(), dtype=st.sampled_from(DTYPES), reduction=st.sampled_from(["mean", "none"]))
def test_pa_mpjpe_is_the_mean_error_after_umeyama(data, dtype, reduction):
    source, target, kinds = data.draw(point_pairs(dtype))
    got = pa_mpjpe(source, target, reduction=reduction).double().numpy()
    per_sample, tols = [], []
    for b in range(source.shape[0]):
        x, y = source[b].double().numpy(), target[b].double().numpy()
        aligned, scale, *_ = umeyama(x, y)
        per_sample.append(1000 * np.linalg.norm(aligned - y, axis=-1).mean())
        tols.append(1000 * _tol(dtype, x, y, scale))
    ref = np.mean(per_sample) if reduction == "mean" else np.array(per_sample)
    np.testing.assert_allclose(got, ref, rtol=0, atol=max(tols), err_msg=str(kinds))
    for b, kind in enumerate(kinds):
        if kind in ("identical", "similar"):  # an exact similarity: no error left
            value = got if reduction == "mean" and len(kinds) == 1 else \
                pa_mpjpe(source[b:b + 1], target[b:b + 1])
            assert float(value) <= tols[b], (kind, float(value))


@SETTINGS
@given(data=st.data(), dtype=st.sampled_from(DTYPES),
       root=st.sampled_from([None, 0, -1, (0, 1), [1, 0, 1]]),
       subset=st.sampled_from([None, [0], [0, 1], [1, 0, 1], [-1]]))
def test_mpjpe_is_the_loop_over_joints(data, dtype, root, subset):
    source, target, _ = data.draw(point_pairs(dtype))
    count = source.shape[1]
    roots = None if root is None else ([root] if isinstance(root, int) else list(root))
    hypothesis.assume(all(-count <= j < count for j in (roots or []) + (subset or [])))
    got = mpjpe(source, target, root=root, joints=subset, reduction="none").double().numpy()
    scaled = n_mpjpe(source, target, root=root, joints=subset,
                     reduction="none").double().numpy()
    for b in range(source.shape[0]):
        x, y = source[b].double().numpy(), target[b].double().numpy()
        if roots is not None:
            x = x - sum(x[j] for j in roots) / len(roots)
            y = y - sum(y[j] for j in roots) / len(roots)
        keep = list(range(count)) if subset is None else subset
        total = 0.0
        for j in keep:
            total += np.sqrt(sum((x[j, k] - y[j, k]) ** 2 for k in range(3)))
        ref = 1000 * total / len(keep)
        np.testing.assert_allclose(got[b], ref, rtol=0, atol=1000 * 16 * EPS[dtype] * 8)
        # N-MPJPE: the prediction scaled by <x, y> / <x, x> (0 for a prediction of zeros)
        xs, ys = x[keep], y[keep]
        norm = float((xs * xs).sum())
        scale = float((xs * ys).sum()) / norm if norm > 0 else 0.0
        ref_n = 1000 * np.linalg.norm(scale * xs - ys, axis=-1).mean()
        # the scale's rounding (a few eps relative) moves points of size <= 8 by 8 s eps
        np.testing.assert_allclose(scaled[b], ref_n, rtol=0,
                                   atol=1000 * 16 * EPS[dtype] * 8 * max(abs(scale), 1.0))
    mean = float(mpjpe(source, target, root=root, joints=subset))
    np.testing.assert_allclose(mean, got.mean(), rtol=16 * EPS[dtype], atol=0)


@settings(SETTINGS, max_examples=15)
@given(data=st.data(), batch=st.integers(1, 2), count=st.integers(4, 7))
def test_pa_mpjpe_gradient_is_the_finite_difference_of_the_reference(data, batch, count):
    """The gradient where the singular values are distinct is exact.

    Central differences of the numpy reference with ``h = 1e-6`` (metres): truncation
    ``h^2 |f'''| / 6`` with ``|f'''| <= 1000 / r^2`` for residuals ``r >= 0.05`` and
    singular values separated by 5 % (the SVD's derivatives grow like the inverse
    gaps), ~1e-8 mm per metre; rounding ``1000 eps / h``, ~2e-7. The test allows
    ``1e-5`` of the gradient's scale.
    """
    shape = (batch, count, 3)
    base = data.draw(hnp.arrays(np.float64, shape, elements=COORD))
    ys = data.draw(hnp.arrays(np.float64, shape, elements=COORD))
    for b in range(batch):
        aligned, _, _, _, d = umeyama(base[b], ys[b])
        residual = np.linalg.norm(aligned - ys[b], axis=-1)
        hypothesis.assume(residual.min() > 0.05 and d[2] > 0.05 * d[0]
                          and min(d[0] - d[1], d[1] - d[2]) > 0.05 * d[0])
    x0 = torch.from_numpy(base.copy()).requires_grad_(True)
    pa_mpjpe(x0, torch.from_numpy(ys)).backward()
    grad = x0.grad.numpy()

    def reference(xs):
        return np.mean([1000 * np.linalg.norm(umeyama(xs[b], ys[b])[0] - ys[b], axis=-1).mean()
                        for b in range(batch)])

    h = 1e-6
    ref = np.zeros_like(grad)
    for idx in np.ndindex(*shape):
        up, down = base.copy(), base.copy()
        up[idx] += h
        down[idx] -= h
        ref[idx] = (reference(up) - reference(down)) / (2 * h)
    np.testing.assert_allclose(grad, ref, rtol=0, atol=1e-5 * max(np.abs(ref).max(), 1.0))


@settings(SETTINGS, max_examples=30)
@given(dtype=st.sampled_from(DTYPES), count=st.integers(2, 9),
       point=hnp.arrays(np.float64, 3, elements=COORD),
       target=hnp.arrays(np.float64, (9, 3), elements=COORD))
def test_a_collapsed_source_gets_scale_zero(dtype, count, point, target):
    """Documented: "a source whose points all coincide gets s = 0" (finite gradients)."""
    x = torch.from_numpy(np.broadcast_to(point, (1, count, 3)).copy()).to(dtype)
    y = torch.from_numpy(target[None, :count].copy()).to(dtype)
    result = procrustes_align(x, y)
    assert float(result.scale[0]) == 0.0, float(result.scale[0])
    centroid = y.double().numpy()[0].mean(0)
    np.testing.assert_allclose(result.aligned[0].double().numpy(),
                               np.broadcast_to(centroid, (count, 3)), rtol=0,
                               atol=_tol(dtype, x.numpy(), y.numpy()))
    x0 = x.clone().requires_grad_(True)
    value = pa_mpjpe(x0, y)
    ref = 1000 * np.linalg.norm(y.double().numpy()[0] - centroid, axis=-1).mean()
    np.testing.assert_allclose(float(value.detach()), ref, rtol=0,
                               atol=1000 * _tol(dtype, x.numpy(), y.numpy()))
    value.backward()
    assert bool(torch.isfinite(x0.grad).all()) and float(x0.grad.abs().max()) < 1e6


@settings(SETTINGS, max_examples=30)
@given(dtype=st.sampled_from(DTYPES), point=hnp.arrays(np.float64, 3, elements=COORD),
       target=hnp.arrays(np.float64, (7, 3), elements=COORD))
def test_n_mpjpe_of_a_collapsed_prediction_is_that_of_zeros(dtype, point, target):
    """Centred on any root, a prediction whose joints coincide is zero: ``s x = 0``."""
    x = torch.from_numpy(np.broadcast_to(point, (1, 7, 3)).copy()).to(dtype)
    y = torch.from_numpy(target[None].copy()).to(dtype)
    root = [0, 1, 2]
    yc = y.double().numpy()[0]
    yc = yc - yc[root].mean(0)
    ref = 1000 * np.linalg.norm(yc, axis=-1).mean()
    got = float(n_mpjpe(x, y, root=root))
    # a coordinate below sqrt(tiny) (1e-19 in float32) has a subnormal square, rounded to
    # within half a subnormal spacing d: a joint's norm is then off by up to sqrt(3 d)
    # (in metres) whatever its size, besides the relative rounding of _tol
    subnormal = float(np.finfo(np.float32 if dtype == torch.float32 else np.float64)
                      .smallest_subnormal)
    underflow = 1000 * np.sqrt(3 * subnormal)
    np.testing.assert_allclose(got, ref, rtol=0,
                               atol=1000 * _tol(dtype, x.numpy(), y.numpy()) + underflow)
