"""Similarity (Procrustes) and scale-only alignment of point sets."""

from __future__ import annotations

from dataclasses import dataclass

import torch

from kornia_tpose.core.check import check_floating, check_same_device, check_shape
from kornia_tpose.core.display import dataclass_repr
from kornia_tpose.core.precision import HALF_DTYPES, own_precision

__all__ = ["ProcrustesResult", "procrustes_align", "procrustes_align_naive", "scale_align"]


@dataclass
class ProcrustesResult:
    """The similarity transform aligning ``source`` to ``target`` and its result.

    Attributes:
        aligned: ``(B, N, 3)`` the transformed source,
            ``aligned[b, n] = scale[b] * rotation[b] @ source[b, n] + translation[b]``.
        scale: ``(B,)`` the scale ``s >= 0``.
        rotation: ``(B, 3, 3)`` a proper rotation (``det = +1``).
        translation: ``(B, 3)``.
    """

    __repr__ = dataclass_repr

    aligned: torch.Tensor
    scale: torch.Tensor
    rotation: torch.Tensor
    translation: torch.Tensor


def _check_pair(source: torch.Tensor, target: torch.Tensor) -> None:
    check_floating(source, "source")
    dims = check_shape(source, ["B", "N", 3], "source")
    check_floating(target, "target", source.dtype)
    check_shape(target, ["B", "N", 3], "target", dims)
    check_same_device({"source": source, "target": target})


def _unit_scale(x: torch.Tensor) -> torch.Tensor:
    """A per-sample power of two near the largest magnitude of ``(B, N, D)`` points: ``(B, 1, 1)``.

    ``x / _unit_scale(x)`` has its largest magnitude in ``[1, 2)``. Dividing by a power
    of two (and multiplying back) is exact in floating point, so a scale-equivariant
    computation run on the normalised points gives the same result, bit for bit, on
    ordinary inputs, and a finite one where squares of very large (``1e20`` in
    float32) or very small coordinates would overflow or underflow. The factor is 1
    where the largest magnitude is zero, not finite or too close to the ends of the
    dtype's normal range; it is detached (a constant for autograd).
    """
    if x.shape[1] == 0 or x.shape[2] == 0:
        return torch.ones(x.shape[0], 1, 1, dtype=x.dtype, device=x.device)
    peak = x.detach().abs().amax(dim=(1, 2), keepdim=True)
    finfo = torch.finfo(x.dtype)
    usable = (peak >= 4 * finfo.tiny) & (peak <= finfo.max / 4)  # False for NaN, inf, 0
    mantissa = torch.frexp(peak).mantissa  # peak = mantissa * 2**e, mantissa in [0.5, 1)
    # (peak / 2) / mantissa = 2**(e - 1), exactly: peak / 2**(e - 1) is in [1, 2).
    return torch.where(usable, (peak * 0.5) / torch.where(usable, mantissa, 1.0), 1.0)


def _centroid(points: torch.Tensor) -> torch.Tensor:
    """The mean of ``(..., N, D)`` points over ``N``, ``(..., 1, D)``, exact for coinciding points.

    Taken as ``p_0 + mean(p - p_0)``: where every point is ``p_0`` the differences are
    exactly 0 and so is each point minus the centroid (a plain mean of three 0.1 is
    0.1 + 1.4e-17, whose residue a scale or a variance would then blow up); otherwise
    it is the mean, rounded as accurately.
    """
    first = points[..., :1, :]
    return first + (points - first).mean(dim=-2, keepdim=True)


def procrustes_align(source: torch.Tensor, target: torch.Tensor) -> ProcrustesResult:
    """Per-sample similarity Procrustes: the ``s, R, t`` minimising ``sum ||s R x + t - y||^2``.

    Umeyama's closed form (1991): with the centred sets ``X, Y``, the SVD
    ``Y^T X / N = U D V^T`` and ``S = diag(1, 1, sign det(U V^T))`` (the reflection
    fix: ``R`` is always a proper rotation), ``R = U S V^T``,
    ``s = tr(D S) / var(X)`` and ``t = mean(y) - s R mean(x)``.

    Degenerate sets give finite results and finite gradients: a source or a target
    whose points all coincide gets ``s = 0`` (every point lands on the target's
    centroid; no gradient through the rotation); collinear, coplanar or symmetric
    sets get one of their optimal rotations. The function is differentiable
    (through ``torch.linalg.svd``); its gradient is exact for distinct singular
    values of ``Y^T X``. Where two of them coincide (to ``1e3`` machine epsilons,
    relative) the SVD's gradient is undefined: the rotation is then held constant
    (detached) and the gradient flows through the scale and translation only.
    float16 and bfloat16 sets are aligned in float32 and the results cast back; under
    ``torch.autocast`` the alignment runs with autocast off, in the sets' dtype (see
    :mod:`kornia_tpose.core.precision`).

    Args:
        source: ``(B, N, 3)`` points to align (the prediction).
        target: ``(B, N, 3)`` points to align to (the ground truth).

    Returns:
        A :class:`ProcrustesResult`.

    Raises:
        TypeError: when ``source`` is not a floating-point tensor or ``target`` not one
            of its dtype.
        ShapeError: when ``source`` is not ``(B, N, 3)`` or ``target`` not of its shape.
        ValueError: when ``target`` is on another device than ``source``.

    Example:
        >>> import torch
        >>> x = torch.randn(1, 6, 3, dtype=torch.float64)
        >>> rot = torch.tensor([[[0.0, -1, 0], [1, 0, 0], [0, 0, 1]]], dtype=x.dtype)
        >>> y = 2.0 * x @ rot.transpose(1, 2) + 0.5
        >>> result = procrustes_align(x, y)
        >>> bool(torch.allclose(result.aligned, y)), round(float(result.scale), 6)
        (True, 2.0)
    """
    _check_pair(source, target)
    if source.dtype in HALF_DTYPES:  # no half-precision SVD: float32
        result = procrustes_align(source.float(), target.float())
        return ProcrustesResult(*(t.to(source.dtype) for t in (
            result.aligned, result.scale, result.rotation, result.translation)))
    # The alignment is scale-equivariant: it runs on both sets divided by a power of
    # two (exact), so that the covariance and the variances of very large or very
    # small coordinates neither overflow nor underflow (an SVD of infinite values).
    unit_s, unit_t = _unit_scale(source), _unit_scale(target)
    with own_precision(source):  # under autocast too: products in the sets' dtype
        result = _procrustes(source / unit_s, target / unit_t)
    return ProcrustesResult(
        result.aligned * unit_t,
        result.scale * (unit_t / unit_s)[:, 0, 0],
        result.rotation,
        result.translation * unit_t[:, 0],
    )


def _procrustes(source: torch.Tensor, target: torch.Tensor) -> ProcrustesResult:
    """:func:`procrustes_align` of checked float32 or float64 sets."""
    mean_s, mean_t = _centroid(source), _centroid(target)  # exact for a collapsed set
    x = source - mean_s
    y = target - mean_t
    count = source.shape[1]
    variance = (x * x).sum(dim=(1, 2)) / count
    spread = (y.detach() * y.detach()).sum(dim=(1, 2)) / count
    # A source or a target collapsed to one point has a zero covariance, whose SVD has
    # no stable gradient; its rotation is irrelevant (s = 0), so a fixed
    # well-conditioned matrix stands in and the gradient through it is zero.
    positive = (variance > 0) & (spread > 0)
    stand_in = torch.diag(torch.tensor([3.0, 2.0, 1.0], dtype=source.dtype, device=source.device))
    covariance = torch.where(positive[:, None, None], y.transpose(1, 2) @ x / count, stand_in)
    # Repeated singular values (symmetric sets, collinear ones, a prediction equal to a
    # symmetric target) leave the SVD's gradient undefined (1 / (d_i^2 - d_j^2)); there
    # the rotation is held constant (detached), which keeps the gradient finite.
    with torch.no_grad():
        d0 = torch.linalg.svdvals(covariance)
        gaps = torch.stack([d0[:, 0] - d0[:, 1], d0[:, 1] - d0[:, 2]], 1).amin(1)
        tiny = 1e3 * torch.finfo(source.dtype).eps
        repeated = gaps <= tiny * d0[:, 0].clamp(min=torch.finfo(source.dtype).tiny)
    svd_input = torch.where(repeated[:, None, None], covariance.detach(), covariance)
    u, d, vh = torch.linalg.svd(svd_input)
    sign = torch.where(torch.linalg.det(u @ vh) < 0, -1.0, 1.0).to(source.dtype)
    fix = torch.cat([torch.ones_like(d[:, :2]), sign[:, None]], dim=1)
    rotation = u @ (fix[:, :, None] * vh)
    # tr(D S) = <R, C>; with R held constant its gradient is still R (R maximises it).
    trace = torch.where(repeated, (rotation.detach() * covariance).sum(dim=(1, 2)),
                        (d * fix).sum(dim=1))
    scale = torch.where(positive, trace / torch.where(positive, variance, 1.0), 0.0)
    translation = mean_t[:, 0] - scale[:, None] * (rotation @ mean_s[:, 0, :, None])[..., 0]
    aligned = scale[:, None, None] * source @ rotation.transpose(1, 2) + translation[:, None]
    return ProcrustesResult(aligned, scale, rotation, translation)


def procrustes_align_naive(source: torch.Tensor, target: torch.Tensor) -> ProcrustesResult:
    """Slow reference for :func:`procrustes_align`: one sample at a time, in float64.

    Follows the textbook steps (Umeyama 1991, Eqs. 38-42) per sample with explicit
    sums over the points.

    Args:
        source: ``(B, N, 3)`` points to align.
        target: ``(B, N, 3)`` points to align to.

    Returns:
        A :class:`ProcrustesResult`.

    Raises:
        TypeError: when ``source`` is not a floating-point tensor or ``target`` not one
            of its dtype.
        ShapeError: when ``source`` is not ``(B, N, 3)`` or ``target`` not of its shape.
        ValueError: when ``target`` is on another device than ``source``.
    """
    _check_pair(source, target)
    results = []
    for b in range(source.shape[0]):
        xs = source[b].double()
        ys = target[b].double()
        n = xs.shape[0]
        mx = sum(xs[k] for k in range(n)) / n
        my = sum(ys[k] for k in range(n)) / n
        cov = sum(torch.outer(ys[k] - my, xs[k] - mx) for k in range(n)) / n
        var = sum(float((xs[k] - mx) @ (xs[k] - mx)) for k in range(n)) / n
        u, d, vh = torch.linalg.svd(cov)
        s_fix = torch.eye(3, dtype=torch.float64, device=source.device)
        if float(torch.linalg.det(u) * torch.linalg.det(vh)) < 0:
            s_fix[2, 2] = -1.0
        rot = u @ s_fix @ vh
        scale = float(torch.trace(torch.diag(d) @ s_fix)) / var if var > 0 else 0.0
        trans = my - scale * rot @ mx
        aligned = torch.stack([scale * rot @ xs[k] + trans for k in range(n)])
        results.append((aligned, scale, rot, trans))
    dtype = source.dtype
    return ProcrustesResult(
        torch.stack([r[0] for r in results]).to(dtype),
        torch.tensor([r[1] for r in results], dtype=dtype, device=source.device),
        torch.stack([r[2] for r in results]).to(dtype),
        torch.stack([r[3] for r in results]).to(dtype),
    )


def scale_align(source: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Scale each source set by its optimal least-squares scale ``<x, y> / <x, x>``.

    The scale-only alignment of N-MPJPE (Rhodin et al. 2018); no centring is done
    here (centre both sets on their root first). A source of zeros stays zero.

    Args:
        source: ``(B, N, 3)``.
        target: ``(B, N, 3)``.

    Returns:
        ``(B, N, 3)`` the scaled source.

    Raises:
        TypeError: when ``source`` is not a floating-point tensor or ``target`` not one
            of its dtype.
        ShapeError: when ``source`` is not ``(B, N, 3)`` or ``target`` not of its shape.
        ValueError: when ``target`` is on another device than ``source``.

    Example:
        >>> import torch
        >>> scale_align(torch.ones(1, 2, 3), torch.full((1, 2, 3), 3.0))[0, 0]
        tensor([3., 3., 3.])
    """
    _check_pair(source, target)
    # On the sets divided by powers of two (exact; see _unit_scale), so that the dot
    # products of very large or very small coordinates neither overflow nor underflow.
    unit_s, unit_t = _unit_scale(source), _unit_scale(target)
    source, target = source / unit_s, target / unit_t
    dot = (source * target).sum(dim=(1, 2))
    norm = (source * source).sum(dim=(1, 2))
    positive = norm > 0
    scale = torch.where(positive, dot / torch.where(positive, norm, 1.0), 0.0)
    return (scale[:, None, None] * source) * unit_t
