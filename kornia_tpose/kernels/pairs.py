"""The texture-consistency loss's sums over pairs of frames (native kernel on the CPU).

:func:`pair_residual_sums` is the core of
:func:`kornia_tpose.losses.texture_consistency_loss`: per pair of frames, the weighted
penalty of the texture difference over the co-visible texels and their weight. The
plain PyTorch expression materialises every pair's ``(C, H, W)`` difference several
times over (selected copies, the residual, the penalty, the weighted penalty, and as
many again in the backward: for the training step's 126 pairs of 3 x 128 x 128 maps,
about ten tensors of 25 MB); the kernel (``kornia_tpose.kernels._pairs``) makes one pass
over the texels for the values and one for the gradient, in float64, on the calling
thread's OpenMP team. It runs for float32 and float64 CPU tensors with the kernel built,
outside graph capture and ``KORNIA_TPOSE_NATIVE=0``; elsewhere the PyTorch expression
runs. Double backward (``create_graph=True``) goes through the PyTorch expression of
the gradient.
"""

from __future__ import annotations

import os

import torch

from kornia_tpose.kernels import parallel
from kornia_tpose.kernels._capture import capture_active

try:
    from kornia_tpose.kernels import _pairs as _native
except ImportError:  # not built (no compiler at install, another architecture)
    _native = None

__all__ = ["native_pairs_available", "pair_residual_sums", "pair_residual_sums_reference"]

_PENALTIES = {"l1": 0, "l2": 1, "charbonnier": 2}


def _penalty(x: torch.Tensor, penalty: str, eps: float) -> torch.Tensor:
    """The penalties of :func:`kornia_tpose.losses.penalties.apply_penalty`.

    Written out here: the speed layer does not import the losses (the loss checks the
    name and the width first).
    """
    if penalty == "l1":
        return x.abs()
    if penalty == "l2":
        return x * x
    return torch.sqrt(x * x + eps * eps) - eps


def _penalty_slope(x: torch.Tensor, penalty: str, eps: float) -> torch.Tensor:
    if penalty == "l1":
        return torch.sign(x)
    if penalty == "l2":
        return 2.0 * x
    return x / torch.sqrt(x * x + eps * eps)


def _residual(texture, weight, i, j, gain, bias):
    """``(mask (P, 1, H, W), seen, x (P, C, H, W))`` of the reference expression."""
    mask = weight.index_select(0, i) * weight.index_select(0, j)
    seen = mask > 0
    # Selected, not multiplied: a texel outside the co-visibility (NaN or not) reaches
    # neither the value nor the gradient.
    source = torch.where(seen, texture.index_select(0, i), 0.0)
    target = torch.where(seen, texture.index_select(0, j), 0.0)
    if gain is not None:
        source = gain[..., None, None] * source + bias[..., None, None]
    return mask, seen, source - target


def pair_residual_sums_reference(
    texture: torch.Tensor, weight: torch.Tensor, i: torch.Tensor, j: torch.Tensor, *,
    penalty: str = "l1", eps: float = 1e-3, gain: torch.Tensor | None = None,
    bias: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """The plain PyTorch expression :func:`pair_residual_sums` equals (up to rounding)."""
    mask, _, x = _residual(texture, weight, i, j, gain, bias)
    numerator = (mask * _penalty(x, penalty, eps)).sum(dim=(1, 2, 3))
    return numerator, mask.sum(dim=(1, 2, 3))


def pair_residual_sums(
    texture: torch.Tensor,
    weight: torch.Tensor,
    i: torch.Tensor,
    j: torch.Tensor,
    *,
    penalty: str = "l1",
    eps: float = 1e-3,
    gain: torch.Tensor | None = None,
    bias: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Per pair ``p = (i[p], j[p])``: the weighted penalty of the texture difference.

    Reference (the plain PyTorch expression it equals up to rounding), with
    ``m = weight[i] * weight[j]`` and ``rho`` the penalty::

        seen = m > 0
        x = where(seen, gain * texture[i] + bias, 0) - where(seen, texture[j], 0)
        numerator = (m * rho(x)).sum((1, 2, 3))    # differentiable in texture
        denominator = m.sum((1, 2, 3))

    (``gain`` and ``bias`` ``(P, C)`` broadcast over the texels; ``1`` and ``0`` when
    ``None``).

    Args:
        texture: ``(B, C, H, W)`` the frames' texture maps.
        weight: ``(B, 1, H, W)`` their texel weights ``>= 0`` (detached; visibility).
        i: ``(P,)`` int64 the first frame of each pair.
        j: ``(P,)`` int64 the second.
        penalty: ``"l1"``, ``"l2"`` (squared) or ``"charbonnier"`` (width ``eps``).
        eps: the Charbonnier width.
        gain: optional ``(P, C)`` (detached) gain on the first frame, with ``bias``.
        bias: optional ``(P, C)`` (detached) bias.

    Returns:
        ``(numerator (P,), denominator (P,))`` in the texture's dtype.
    """
    if not _kernel_applies(texture, weight, i, j, gain, bias):
        return pair_residual_sums_reference(texture, weight, i, j, penalty=penalty, eps=eps,
                                            gain=gain, bias=bias)
    sums = _PairSums.apply(texture, weight.detach(), i, j, penalty, float(eps),
                           None if gain is None else gain.detach(),
                           None if bias is None else bias.detach())
    return sums[:, 0], sums[:, 1].detach()


def native_pairs_available() -> bool:
    """Whether the kernel is built and not turned off (``KORNIA_TPOSE_NATIVE=0``)."""
    return _native is not None and os.environ.get("KORNIA_TPOSE_NATIVE", "1") != "0"


def _kernel_applies(texture, weight, i, j, gain, bias) -> bool:
    if not native_pairs_available() or capture_active():
        return False
    if texture.dtype not in (torch.float32, torch.float64) or texture.dim() != 4:
        return False
    floats = [t for t in (texture, weight, gain, bias) if t is not None]
    if any(t.dtype != texture.dtype or t.device.type != "cpu" for t in floats):
        return False
    if i.device.type != "cpu" or j.device.type != "cpu" or (gain is None) != (bias is None):
        return False
    return not bool((i == j).any())  # a frame paired with itself: the kernel's outputs alias


def _pointers(texture, weight, i, j, gain, bias):
    b, c, h, w = texture.shape
    return (b, c, h * w, i.shape[0], texture.data_ptr(), weight.data_ptr(),
            0 if gain is None else gain.data_ptr(), 0 if bias is None else bias.data_ptr(),
            i.data_ptr(), j.data_ptr(), int(texture.dtype == torch.float64))


class _PairSums(torch.autograd.Function):
    """``(P, 2)`` numerators and denominators by the kernel; its backward by the kernel too."""

    @staticmethod
    def forward(ctx, texture, weight, i, j, penalty, eps, gain, bias):
        inputs = [t.contiguous() if t is not None else None
                  for t in (texture.detach(), weight, i.to(torch.int64), j.to(torch.int64),
                            gain, bias)]
        out = torch.empty(i.shape[0], 2, dtype=torch.float64)
        _native.forward(*_pointers(*inputs), _PENALTIES[penalty], eps, out.data_ptr(),
                        *parallel.openmp_team())
        ctx.save_for_backward(texture, weight, i, j, gain, bias)
        ctx.penalty, ctx.eps = penalty, eps
        return out.to(texture.dtype)

    @staticmethod
    def backward(ctx, grad):
        texture, weight, i, j, gain, bias = ctx.saved_tensors
        upstream = grad[:, 0]
        if torch.is_grad_enabled():  # create_graph: the gradient's PyTorch expression
            mask, seen, x = _residual(texture, weight, i, j, gain, bias)
            slope = upstream[:, None, None, None] * mask * _penalty_slope(x, ctx.penalty,
                                                                          ctx.eps)
            slope = torch.where(seen, slope, 0.0)
            first = slope if gain is None else slope * gain[..., None, None]
            result = torch.zeros_like(texture).index_add(0, i, first).index_add(0, j, -slope)
            return result, None, None, None, None, None, None, None
        inputs = [t.contiguous() if t is not None else None
                  for t in (texture.detach(), weight, i.to(torch.int64), j.to(torch.int64),
                            gain, bias)]
        result = torch.empty_like(inputs[0])  # the kernel zeroes it, slab by slab
        upstream = upstream.to(torch.float64).contiguous()
        _native.backward(*_pointers(*inputs), _PENALTIES[ctx.penalty], ctx.eps,
                         upstream.data_ptr(), result.data_ptr(), *parallel.openmp_team())
        return result, None, None, None, None, None, None, None
