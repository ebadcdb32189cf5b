"""The texture-consistency loss's sums over pairs of frames (native kernel on the CPU).

:func:`pair_residual_sums` is the core of
:func:`kornia_tpose.losses.texture_consistency_loss`: per pair of frames, the weighted
penalty of the texture difference over the co-visible texels and their weight. The
plain PyTorch expression materialises every pair's ``(C, H, W)`` difference several
times over (selected copies, the residual, the penalty, the weighted penalty, and as
many again in the backward: for the training step's 126 pairs of 3 x 128 x 128 maps,
about ten tensors of 25 MB); the kernel (``kornia_tpose.kernels._pairs``) makes one pass
over the texels for the values and one for the gradient, in float64, on the calling
thread's OpenMP team. It runs for float32 and float64 CPU tensors (the weights, gain
and bias of the texture's dtype) of at most :data:`MAX_CHANNELS` channels with the
kernel built, outside graph capture and ``KORNIA_TPOSE_NATIVE=0``; elsewhere (more
channels included) the PyTorch expression runs. Double backward (``create_graph=True``)
goes through the PyTorch expression of the gradient.

:func:`pair_residual_sums` checks its arguments on every path before anything reads
them (the kernel reads raw memory): the shapes (metadata), the devices, the index
dtype and, by one ``aminmax`` over the ``2 P`` pair indices, that every index names a
frame. A mistake raises an error that names the argument.
"""

from __future__ import annotations

import os

import torch

from kornia_tpose.core.check import check_floating, check_shape, check_tensor
from kornia_tpose.kernels import parallel
from kornia_tpose.kernels._capture import capture_active

try:
    from kornia_tpose.kernels import _pairs as _native
except ImportError:  # not built (no compiler at install, another architecture)
    _native = None

__all__ = ["MAX_CHANNELS", "native_pairs_available", "pair_residual_sums",
           "pair_residual_sums_reference"]

_PENALTIES = {"l1": 0, "l2": 1, "charbonnier": 2}

#: The most channels the kernel takes (its ``MAX_CHANNELS``: each pair's gain and bias
#: per channel are held in fixed arrays on the stack); more take the PyTorch expression.
MAX_CHANNELS = 64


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
    """The plain PyTorch expression :func:`pair_residual_sums` equals (up to rounding).

    Checks nothing: the inputs are those :func:`pair_residual_sums` accepts.

    Args:
        texture: ``(B, C, H, W)`` the frames' texture maps.
        weight: ``(B, 1, H, W)`` their texel weights ``>= 0``.
        i: ``(P,)`` integer the first frame of each pair, in ``[0, B - 1]``.
        j: ``(P,)`` integer the second, in ``[0, B - 1]``.
        penalty: ``"l1"``, ``"l2"`` (squared) or ``"charbonnier"`` (width ``eps``).
        eps: the Charbonnier width.
        gain: optional ``(P, C)`` gain on the first frame, with ``bias``.
        bias: optional ``(P, C)`` bias.

    Returns:
        ``(numerator (P,), denominator (P,))`` in the texture's dtype.
    """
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
        i: ``(P,)`` integer (int64 or int32) the first frame of each pair, in
            ``[0, B - 1]``.
        j: ``(P,)`` integer the second, in ``[0, B - 1]``.
        penalty: ``"l1"``, ``"l2"`` (squared) or ``"charbonnier"`` (width ``eps``).
        eps: the Charbonnier width.
        gain: optional ``(P, C)`` (detached) gain on the first frame, with ``bias``.
        bias: optional ``(P, C)`` (detached) bias.

    Returns:
        ``(numerator (P,), denominator (P,))`` in the texture's dtype.

    Raises:
        ShapeError: on shapes other than these (no broadcasting: a ``(B, C, H, W)``
            weight or a ``(P, 1)`` gain is refused, not read as another layout).
        TypeError: on a non-floating texture, indices that are not integers, a penalty
            that is no string.
        IndexError: on a pair index outside ``[0, B - 1]`` (negative ones included).
        ValueError: on an unknown penalty, a gain without a bias (or the reverse), or
            tensors on different devices.

    Example:
        >>> texture, weight = torch.zeros(3, 2, 4, 4), torch.ones(3, 1, 4, 4)
        >>> texture[1] = 0.5
        >>> numerator, denominator = pair_residual_sums(
        ...     texture, weight, torch.tensor([0, 0]), torch.tensor([1, 2]))
        >>> numerator, denominator
        (tensor([16.,  0.]), tensor([16., 16.]))
        >>> pair_residual_sums(texture, weight, torch.tensor([0]), torch.tensor([3]))
        Traceback (most recent call last):
        ...
        IndexError: j: expected frame indices in [0, 2] (of 3 frames), got values in [3, 3]
    """
    self_pair = _check_arguments(texture, weight, i, j, penalty, gain, bias)
    if self_pair or not _kernel_applies(texture, weight, i, j, gain, bias):
        return pair_residual_sums_reference(texture, weight, i, j, penalty=penalty, eps=eps,
                                            gain=gain, bias=bias)
    sums = _PairSums.apply(texture, weight.detach(), i, j, penalty, float(eps),
                           None if gain is None else gain.detach(),
                           None if bias is None else bias.detach())
    return sums[:, 0], sums[:, 1].detach()


def native_pairs_available() -> bool:
    """Whether the kernel is built and not turned off (``KORNIA_TPOSE_NATIVE=0``)."""
    return _native is not None and os.environ.get("KORNIA_TPOSE_NATIVE", "1") != "0"


def _check_arguments(texture, weight, i, j, penalty, gain, bias) -> bool:
    """Check :func:`pair_residual_sums`'s arguments; return whether a frame pairs with itself.

    Metadata, and one host synchronisation for the ``2 P`` indices (their range and the
    self-pairs together, which the kernel cannot take: its outputs would alias).
    """
    check_floating(texture, "texture")
    dims = check_shape(texture, ["B", "C", "H", "W"], "texture")
    check_shape(weight, ["B", 1, "H", "W"], "weight", dims)
    for name, index in (("i", i), ("j", j)):
        check_tensor(index, name)
        if index.dtype == torch.bool or index.is_floating_point() or index.is_complex():
            raise TypeError(f"{name}: expected an integer tensor (int64), got {index.dtype}")
        if index.layout != torch.strided:
            raise TypeError(f"{name}: expected a dense (strided) tensor, got {index.layout}")
    check_shape(i, ["P"], "i", dims)
    check_shape(j, ["P"], "j", dims)
    if (gain is None) != (bias is None):
        raise ValueError("gain, bias: expected both or neither, got "
                         f"{'gain' if bias is None else 'bias'} alone")
    if gain is not None:
        check_tensor(gain, "gain")
        check_tensor(bias, "bias")
        check_shape(gain, ["P", "C"], "gain", dims)
        check_shape(bias, ["P", "C"], "bias", dims)
    if not isinstance(penalty, str):
        raise TypeError(f"penalty: expected a string, got {type(penalty).__name__}")
    if penalty not in _PENALTIES:
        raise ValueError(f"penalty: expected one of {sorted(_PENALTIES)}, got {penalty!r}")
    for name, t in (("weight", weight), ("i", i), ("j", j), ("gain", gain), ("bias", bias)):
        if t is not None and t.device != texture.device:
            raise ValueError(f"{name}: expected a tensor on {texture.device} (the texture's "
                             f"device), got one on {t.device}")
    if dims["P"] == 0 or i.is_meta or j.is_meta:  # nothing to read
        return False
    both = torch.stack((i, j))
    low, high = torch.aminmax(both)
    low, high, self_pair = torch.stack((low, high, (i == j).any().to(low.dtype))).tolist()
    frames = dims["B"]
    if low < 0 or high >= frames:
        for name, index in (("i", i), ("j", j)):  # name the culprit (the error path only)
            first, last = (int(v) for v in torch.aminmax(index))
            if first < 0 or last >= frames:
                raise IndexError(
                    f"{name}: expected frame indices in [0, {frames - 1}] (of {frames} "
                    f"frames), got values in [{first}, {last}]")
    return bool(self_pair)


def _kernel_applies(texture, weight, i, j, gain, bias) -> bool:
    """Whether the kernel takes these (checked) arguments; self-pairs are the caller's."""
    if not native_pairs_available() or capture_active():
        return False
    if texture.dtype not in (torch.float32, torch.float64) or texture.shape[1] > MAX_CHANNELS:
        return False
    floats = [t for t in (texture, weight, gain, bias) if t is not None]
    return all(t.dtype == texture.dtype and t.device.type == "cpu"
               and t.layout == torch.strided for t in floats)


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
