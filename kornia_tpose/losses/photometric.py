"""Per-pair photometric normalisation: a gain and bias fitted on co-visible texels."""

from __future__ import annotations

import math

import torch

from kornia_tpose.core.check import (
    check_finite,
    check_floating,
    check_range,
    check_same_device,
)

__all__ = ["fit_gain_bias", "fit_gain_bias_naive"]


def fit_gain_bias(
    source: torch.Tensor, target: torch.Tensor, weight: torch.Tensor, *, eps: float = 1e-4
) -> tuple[torch.Tensor, torch.Tensor]:
    """Fit ``target ~ gain * source + bias`` per item and channel by weighted least squares.

    For each item ``p`` and channel ``c`` the fit minimises, over the texels ``t``,

    ``sum_t w_t (g a_t + b - b_t)^2 / n + eps (g - 1)^2``,  with ``n = sum_t w_t``,

    a weighted least-squares fit with a small ridge that pulls the gain towards 1
    (so a flat or unseen texture gives ``g = 1``; with ``eps = 0`` a flat source
    also gives ``g = 1``). The closed form is
    ``g = (cov + eps) / (var + eps)`` and ``b = mean_target - g * mean_source``, with
    the weighted means, variance of ``source`` and covariance on the texels. With no
    weight at all (``n = 0``) the result is the identity ``g = 1, b = 0``.

    Args:
        source: ``(P, C, ...)`` values to be mapped (the texture of the first frame).
        target: ``(P, C, ...)`` values to match, the same shape.
        weight: ``(P, 1, ...)`` non-negative texel weights (the co-visibility).
        eps: the ridge strength, ``>= 0``, in squared texture units.

    Returns:
        ``(gain, bias)``, each ``(P, C)``.

    Raises:
        TypeError: when ``source`` is not a floating-point tensor, or ``target`` or
            ``weight`` not one of its dtype.
        ValueError: when ``source`` has fewer than 2 dimensions, ``target`` is not of
            its shape, ``weight`` not ``(P, 1, ...)``, the tensors are on different
            devices, or ``eps`` is not a finite number >= 0.
        ValueCheckError: on negative or non-finite weights, or non-finite ``source``
            or ``target`` values where the weight is > 0 (value checks, see
            :mod:`kornia_tpose.core.check`).

    Example:
        >>> import torch
        >>> a = torch.tensor([[[0.0, 1.0, 2.0]]])
        >>> g, b = fit_gain_bias(a, 2 * a + 1, torch.ones(1, 1, 3), eps=0.0)
        >>> g, b
        (tensor([[2.]]), tensor([[1.]]))
    """
    check_floating(source, "source")
    if source.dim() < 2:
        raise ValueError(f"source: expected shape (P, C, ...), got {tuple(source.shape)}")
    if target.shape != source.shape:
        raise ValueError(
            f"target: expected the shape of source {tuple(source.shape)}, got {tuple(target.shape)}"
        )
    check_floating(target, "target", source.dtype)
    check_floating(weight, "weight", source.dtype)
    expected = (source.shape[0], 1, *source.shape[2:])
    if tuple(weight.shape) != expected:
        raise ValueError(f"weight: expected shape {expected}, got {tuple(weight.shape)}")
    check_same_device({"source": source, "target": target, "weight": weight})
    if not eps >= 0 or not math.isfinite(eps):
        raise ValueError(f"eps: expected a finite non-negative number, got {eps!r}")
    check_range(weight, "weight", 0.0, None)  # value checks, see kornia_tpose.core.check
    seen = weight > 0
    what = "on texels of weight > 0"
    check_finite(source, "source", seen, what)
    check_finite(target, "target", seen, what)
    # Selected, not multiplied: values of weight 0 (NaN included) are never read.
    w = weight.flatten(2)
    src = torch.where(seen, source, 0.0).flatten(2)
    tgt = torch.where(seen, target, 0.0).flatten(2)
    n = w.sum(-1)
    safe_n = torch.where(n > 0, n, torch.ones_like(n))
    mean_s = (w * src).sum(-1) / safe_n
    mean_t = (w * tgt).sum(-1) / safe_n
    ds = src - mean_s[..., None]
    dt = tgt - mean_t[..., None]
    var = (w * ds * ds).sum(-1) / safe_n
    cov = (w * ds * dt).sum(-1) / safe_n
    denom = var + eps
    fitted = denom > 0
    gain = torch.where(fitted, (cov + eps) / torch.where(fitted, denom, 1.0), 1.0)
    bias = mean_t - gain * mean_s
    return gain, bias


def fit_gain_bias_naive(
    source: torch.Tensor, target: torch.Tensor, weight: torch.Tensor, *, eps: float = 1e-4
) -> tuple[torch.Tensor, torch.Tensor]:
    """Slow reference for :func:`fit_gain_bias`: solves the 2 x 2 normal equations per item.

    The normal equations of ``sum_t w_t (g a_t + b - b_t)^2 + eps n (g - 1)^2`` are
    ``[[S_aa + eps n, S_a], [S_a, n]] [g, b] = [S_ab + eps n, S_b]``, solved in a loop.
    The inputs are not checked.

    Args:
        source: ``(P, C, ...)`` values to be mapped.
        target: ``(P, C, ...)`` values to match, the same shape.
        weight: ``(P, 1, ...)`` non-negative texel weights.
        eps: the ridge strength, ``>= 0``.

    Returns:
        ``(gain, bias)``, each ``(P, C)``.
    """
    gains = torch.ones(source.shape[:2], dtype=source.dtype, device=source.device)
    biases = torch.zeros(source.shape[:2], dtype=source.dtype, device=source.device)
    for p in range(source.shape[0]):
        w = weight[p, 0].flatten().double()
        n = float(w.sum())
        if n == 0:
            continue
        for c in range(source.shape[1]):
            a = source[p, c].flatten().double()
            b = target[p, c].flatten().double()
            lhs = torch.tensor(
                [[float((w * a * a).sum()) + eps * n, float((w * a).sum())],
                 [float((w * a).sum()), n]],
                dtype=torch.float64,
            )
            rhs = torch.tensor(
                [float((w * a * b).sum()) + eps * n, float((w * b).sum())], dtype=torch.float64
            )
            g, bb = torch.linalg.lstsq(lhs, rhs[:, None]).solution[:, 0].tolist()
            gains[p, c] = g
            biases[p, c] = bb
    return gains, biases
