"""The texture-consistency loss of TexturePose (paper §3.3, Eq. 2)."""

from __future__ import annotations

import torch
from torch import nn

from kornia_tpose.core.check import (
    check_channels_first,
    check_finite,
    check_floating,
    check_nonnegative,
    check_range,
    check_same_device,
    check_shape,
)
from kornia_tpose.core.display import settings_repr
from kornia_tpose.kernels.pairs import pair_residual_sums
from kornia_tpose.losses.pairs import (
    PairMode,
    check_group,
    check_pairs,
    group_pairs,
    group_pairs_naive,
)
from kornia_tpose.losses.penalties import Penalty, apply_penalty, check_penalty
from kornia_tpose.losses.photometric import fit_gain_bias, fit_gain_bias_naive
from kornia_tpose.losses.reduction import Reduction, check_reduction, reduce_loss

__all__ = [
    "TextureConsistencyLoss",
    "texture_consistency_loss",
    "texture_consistency_loss_naive",
]


def _pair_weights(
    texture: torch.Tensor,
    visibility: torch.Tensor,
    group: torch.Tensor,
    texel_weight: torch.Tensor | None,
) -> torch.Tensor:
    """Check the arguments; return the detached per-image texel weights ``(B, 1, H, W)``."""
    check_floating(texture, "texture")
    if texture.ndim == 4:
        check_channels_first(texture, "texture")
    dims = check_shape(texture, ["B", "C", "H", "W"], "texture")
    check_shape(visibility, ["B", 1, "H", "W"], "visibility", dims)
    if not (visibility.is_floating_point() or visibility.dtype == torch.bool):
        raise TypeError(f"visibility: expected a float or bool tensor, got {visibility.dtype}")
    check_group(group, dims["B"])
    check_same_device({"texture": texture, "visibility": visibility, "group": group})
    check_range(visibility, "visibility", 0.0, 1.0)  # value checks: kornia_tpose.core.check
    weight = visibility.detach().to(texture.dtype)
    if texel_weight is not None:
        check_floating(texel_weight, "texel_weight")
        check_shape(texel_weight, ["B", 1, "H", "W"], "texel_weight", dims)
        check_same_device({"texture": texture, "texel_weight": texel_weight})
        check_range(texel_weight, "texel_weight", 0.0, None)
        weight = weight * texel_weight.detach().to(texture.dtype)
    check_finite(texture, "texture", weight > 0, "on texels of weight > 0 (visible)")
    return weight


def _check_options(pairs: object, penalty: str, eps: float, photometric: object,
                   photometric_eps: float, reduction: object) -> None:
    check_pairs(pairs)
    check_penalty(penalty, eps)
    check_reduction(reduction)
    if not isinstance(photometric, bool):
        raise TypeError(f"photometric: expected a bool, got {photometric!r}")
    check_nonnegative(photometric_eps, "photometric_eps")


def texture_consistency_loss(
    texture: torch.Tensor,
    visibility: torch.Tensor,
    group: torch.Tensor,
    *,
    pairs: PairMode = "all",
    penalty: Penalty = "l1",
    eps: float = 1e-3,
    photometric: bool = False,
    photometric_eps: float = 1e-4,
    texel_weight: torch.Tensor | None = None,
    reduction: Reduction = "mean",
) -> torch.Tensor:
    r"""Texture consistency ``||V_ij ⊙ (A_i - A_j)||`` over the pairs of each group.

    The pairs ``(i, j)``, ``i < j``, of frames of the same group come from
    :func:`~kornia_tpose.losses.pairs.group_pairs`; frames of different groups are
    never compared. With the per-image texel weights ``w_i = V_i`` (times
    ``texel_weight`` when given) and ``m_ij = w_i ⊙ w_j`` (the co-visibility),

    .. math::

        L = \frac{\sum_{(i,j)} \sum_{c,t} m_{ij,t}\, \rho(A_{i,c,t} - A_{j,c,t})}
                 {C \sum_{(i,j)} \sum_t m_{ij,t}},

    the mean penalty per co-visible texel and channel, pooled over all pairs of the
    batch (a pair counts in proportion to its co-visible area). The scale therefore
    does not depend on how much of the body is visible. With no co-visible texel
    (no pair, single-frame groups, zero visibility) the loss is exactly ``0`` with a
    zero gradient.

    The visibility and the texel weights are detached (they only select texels, as
    in the paper): what a texel outside the co-visibility holds (NaN included)
    affects neither the value nor the gradient. The gradient reaches the poses
    through the texture values.

    With ``photometric=True``, for each pair and channel a gain ``g`` and bias ``b``
    are fitted on the co-visible texels (closed-form weighted least squares,
    :func:`~kornia_tpose.losses.photometric.fit_gain_bias`) so that
    ``g A_i + b ~ A_j``, and the penalty compares ``g A_i + b`` with ``A_j``: a
    global change of illumination between the frames costs nothing. The fit is
    **not differentiated** (computed without gradient, then held constant, like the
    visibility), so the network cannot lower the loss by degrading the fit.

    Args:
        texture: ``(B, C, R, R)`` texture maps ``A`` (``(B, C, H, W)`` in general).
        visibility: ``(B, 1, R, R)`` per-texel visibility ``V``, float (``{0, 1}`` or
            soft weights in ``[0, 1]``) or bool.
        group: ``(B,)`` integer group ids.
        pairs: ``"all"`` pairs within a group or ``"consecutive"`` ones (batch order).
        penalty: ``"l1"`` (the default; the paper writes an unspecified
            norm), ``"l2"`` (squared) or ``"charbonnier"``.
        eps: the Charbonnier width (texture units); used only by ``"charbonnier"``.
        photometric: fit a gain and bias per pair and channel (see above).
        photometric_eps: ridge of the gain towards 1 in the photometric fit.
        texel_weight: optional ``(B, 1, R, R)`` non-negative weights per image (a
            blur or confidence map), multiplied into the visibility; detached.
        reduction: ``"mean"`` (the scalar above) or ``"none"``: the ``(P,)`` loss of
            each pair of :func:`~kornia_tpose.losses.pairs.group_pairs` (its own
            normalisation; ``0`` for a pair
            without co-visible texels).

    Returns:
        A scalar, or ``(P,)`` with ``reduction="none"``.

    Raises:
        ValueError: on a ``reduction``, ``pairs`` or ``penalty`` not listed above, an
            ``eps`` that is not finite and > 0 with ``"charbonnier"``, a
            ``photometric_eps`` that is not a finite number >= 0, a ``group`` on the
            meta device, or tensors on different devices.
        TypeError: when ``texture`` or ``texel_weight`` is not a floating-point
            tensor, ``visibility`` not a float or bool tensor, ``group`` not an integer
            tensor, or ``photometric`` not a bool.
        ShapeError: on mismatched shapes, or texture maps laid out channels-last.
        ValueCheckError: on a visibility outside ``[0, 1]``, a negative or
            non-finite ``texel_weight``, or non-finite texture values on texels of
            positive weight (value checks, see :mod:`kornia_tpose.core.check`).

    Example:
        >>> import torch
        >>> texture = torch.zeros(3, 3, 4, 4)
        >>> texture[1] = 0.5  # frames 0 and 1 disagree by 0.5; frame 2 is another person
        >>> loss = texture_consistency_loss(
        ...     texture, torch.ones(3, 1, 4, 4), torch.tensor([0, 0, 1])
        ... )
        >>> loss
        tensor(0.5000)
    """
    _check_options(pairs, penalty, eps, photometric, photometric_eps, reduction)
    weight = _pair_weights(texture, visibility, group, texel_weight)
    i, j = group_pairs(group, pairs)
    gain = bias = None
    if photometric:
        with torch.no_grad():
            # index_select: its backward (index_add) is much faster than advanced indexing's
            mask = weight.index_select(0, i) * weight.index_select(0, j)
            # Selected, not multiplied: a texel outside the co-visibility (NaN or not)
            # reaches neither the fit, nor the value, nor the gradient.
            seen = mask > 0
            source = torch.where(seen, texture.index_select(0, i), 0.0)
            target = torch.where(seen, texture.index_select(0, j), 0.0)
            gain, bias = fit_gain_bias(source, target, mask, eps=photometric_eps)
    # the pairs' sums, by the native kernel on the CPU (kornia_tpose.kernels.pairs)
    numerator, denominator = pair_residual_sums(texture, weight, i, j, penalty=penalty,
                                                eps=eps, gain=gain, bias=bias)
    return reduce_loss(numerator, reduction, weight=denominator * texture.shape[1])


def texture_consistency_loss_naive(
    texture: torch.Tensor,
    visibility: torch.Tensor,
    group: torch.Tensor,
    *,
    pairs: PairMode = "all",
    penalty: Penalty = "l1",
    eps: float = 1e-3,
    photometric: bool = False,
    photometric_eps: float = 1e-4,
    texel_weight: torch.Tensor | None = None,
) -> torch.Tensor:
    """Slow reference for :func:`texture_consistency_loss` (``reduction="mean"``).

    A Python loop over the pairs of :func:`~kornia_tpose.losses.pairs.group_pairs_naive`,
    one pair at a time, with the photometric fit by
    :func:`~kornia_tpose.losses.photometric.fit_gain_bias_naive`. It shares no code with
    the fast path: the texel weights (visibility times ``texel_weight``, detached)
    are recomputed per pair here, so a mistake in either is seen by comparing them.
    The tensors are not checked.

    Args:
        texture: ``(B, C, H, W)`` texture maps.
        visibility: ``(B, 1, H, W)`` per-texel visibility.
        group: ``(B,)`` integer group ids.
        pairs: ``"all"`` or ``"consecutive"``.
        penalty: ``"l1"``, ``"l2"`` (squared) or ``"charbonnier"``.
        eps: the Charbonnier width.
        photometric: fit a gain and bias per pair and channel.
        photometric_eps: ridge of the gain towards 1 in the photometric fit.
        texel_weight: optional ``(B, 1, H, W)`` non-negative weights per image.

    Returns:
        A scalar, the ``"mean"`` value of :func:`texture_consistency_loss`.

    Raises:
        ValueError: on a ``pairs`` not listed above, or (when there is a pair) a
            ``penalty`` not listed above or an ``eps`` that is not finite and > 0
            with ``"charbonnier"``.
    """
    numerator = texture.new_zeros(())
    denominator = 0.0
    for i, j in group_pairs_naive(group, pairs):
        weight_i = visibility[i].detach().to(texture.dtype)
        weight_j = visibility[j].detach().to(texture.dtype)
        if texel_weight is not None:
            weight_i = weight_i * texel_weight[i].detach().to(texture.dtype)
            weight_j = weight_j * texel_weight[j].detach().to(texture.dtype)
        mask = weight_i * weight_j
        source = texture[i]
        if photometric:
            gain, bias = fit_gain_bias_naive(
                texture[i][None].detach(), texture[j][None].detach(), mask[None],
                eps=photometric_eps,
            )
            gain = gain[0, :, None, None].to(texture.dtype)
            source = gain * source + bias[0, :, None, None].to(texture.dtype)
        numerator = numerator + (mask * apply_penalty(source - texture[j], penalty, eps)).sum()
        denominator += float(mask.sum()) * texture.shape[1]
    if denominator == 0:
        return numerator * 0.0
    return numerator / denominator


class TextureConsistencyLoss(nn.Module):
    """Module form of :func:`texture_consistency_loss`; stores only its options.

    Args:
        pairs: ``"all"`` (default) or ``"consecutive"``.
        penalty: ``"l1"`` (default), ``"l2"`` (squared) or ``"charbonnier"``.
        eps: the Charbonnier width (texture units).
        photometric: fit a gain and bias per pair and channel.
        photometric_eps: ridge of the gain towards 1 in the photometric fit, ``>= 0``.
        reduction: ``"mean"`` (default) or ``"none"``.

    Raises:
        ValueError: when ``pairs``, ``penalty`` or ``reduction`` is not one of these,
            ``eps`` is not finite and > 0 with ``"charbonnier"``, or
            ``photometric_eps`` is not a finite number >= 0.
        TypeError: when ``photometric`` is not a bool.

    Example:
        >>> import torch
        >>> loss = TextureConsistencyLoss(penalty="charbonnier", photometric=True)
        >>> loss(torch.rand(4, 3, 8, 8), torch.ones(4, 1, 8, 8), torch.tensor([0, 0, 1, 1])).shape
        torch.Size([])
    """

    def __init__(
        self,
        *,
        pairs: PairMode = "all",
        penalty: Penalty = "l1",
        eps: float = 1e-3,
        photometric: bool = False,
        photometric_eps: float = 1e-4,
        reduction: Reduction = "mean",
    ) -> None:
        super().__init__()
        _check_options(pairs, penalty, eps, photometric, photometric_eps, reduction)
        self.pairs = pairs
        self.penalty = penalty
        self.eps = eps
        self.photometric = photometric
        self.photometric_eps = photometric_eps
        self.reduction = reduction

    def extra_repr(self) -> str:
        """The settings shown by ``print(module)``."""
        return settings_repr(pairs=self.pairs, penalty=self.penalty, eps=self.eps,
                             photometric=self.photometric, photometric_eps=self.photometric_eps,
                             reduction=self.reduction)

    def forward(
        self,
        texture: torch.Tensor,
        visibility: torch.Tensor,
        group: torch.Tensor,
        texel_weight: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """See :func:`texture_consistency_loss`.

        Args:
            texture: ``(B, C, H, W)`` texture maps.
            visibility: ``(B, 1, H, W)`` per-texel visibility, float or bool.
            group: ``(B,)`` integer group ids.
            texel_weight: optional ``(B, 1, H, W)`` non-negative weights per image.

        Raises:
            ValueError: on a ``group`` on the meta device, or tensors on different
                devices.
            TypeError: when ``texture`` or ``texel_weight`` is not a floating-point
                tensor, ``visibility`` not a float or bool tensor, or ``group`` not an
                integer tensor.
            ShapeError: on mismatched shapes, or texture maps laid out channels-last.
            ValueCheckError: on a visibility outside ``[0, 1]``, a negative or
                non-finite ``texel_weight``, or non-finite texture values on texels of
                positive weight (value checks).
        """
        return texture_consistency_loss(
            texture,
            visibility,
            group,
            pairs=self.pairs,
            penalty=self.penalty,
            eps=self.eps,
            photometric=self.photometric,
            photometric_eps=self.photometric_eps,
            texel_weight=texel_weight,
            reduction=self.reduction,
        )
