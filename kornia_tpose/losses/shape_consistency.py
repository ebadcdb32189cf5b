"""The shape-consistency loss ``||beta_i - beta_j||`` (paper §3.4, Eq. 3)."""

from __future__ import annotations

import torch
from torch import nn

from kornia_tpose.core.check import check_finite, check_floating, check_same_device, check_shape
from kornia_tpose.core.display import settings_repr
from kornia_tpose.losses.pairs import PairMode, check_group, check_pairs, pairwise_penalty
from kornia_tpose.losses.penalties import Penalty, check_penalty
from kornia_tpose.losses.reduction import Reduction, check_reduction

__all__ = ["ShapeConsistencyLoss", "shape_consistency_loss"]


def shape_consistency_loss(
    betas: torch.Tensor,
    group: torch.Tensor,
    *,
    pairs: PairMode = "all",
    penalty: Penalty = "l2",
    eps: float = 1e-3,
    reduction: Reduction = "mean",
) -> torch.Tensor:
    """Shape consistency: the mean penalty ``rho(beta_i - beta_j)`` over the pairs of each group.

    ``L = sum_(i,j) sum_k rho(beta_ik - beta_jk) / (P K)``: the mean over the ``P``
    pairs of :func:`~kornia_tpose.losses.pairs.group_pairs` and the ``K``
    coefficients. Frames of different groups are never compared; no pair gives ``0``
    with a zero gradient.

    With ``reduction="none"`` the result is ``(P,)``, one value per pair ``(i, j)`` of
    :func:`~kornia_tpose.losses.pairs.group_pairs` (in its order), as for the texture
    and mesh consistency: ``sum_k rho(beta_ik - beta_jk) / K``. The pair, not the
    frame, is the unit of a consistency loss (a frame's share of it depends on which
    other frames are in the batch). Every pair has the same ``K`` coefficients, so
    their plain mean is the ``"mean"`` value (no pair: ``(0,)``).

    Args:
        betas: ``(B, K)`` predicted shape coefficients.
        group: ``(B,)`` integer group ids (one person per group).
        pairs: ``"all"`` or ``"consecutive"``.
        penalty: ``"l2"`` (squared, default), ``"l1"`` or ``"charbonnier"``.
        eps: the Charbonnier width.
        reduction: ``"mean"`` (the scalar above) or ``"none"``: ``(P,)`` per pair.

    Returns:
        A scalar tensor, or ``(P,)`` with ``reduction="none"``.

    Raises:
        TypeError: when ``betas`` is not a floating-point tensor or ``group`` not an
            integer tensor.
        ShapeError: when ``betas`` is not ``(B, K)`` or ``group`` not ``(B,)``.
        ValueError: on a ``reduction``, ``pairs`` or ``penalty`` not listed above, an
            ``eps`` that is not finite and > 0 with ``"charbonnier"``, a ``group`` on
            the meta device, or tensors on different devices.
        ValueCheckError: on NaN or infinite betas (a value check, see
            :mod:`kornia_tpose.core.check`).

    Example:
        >>> import torch
        >>> betas = torch.tensor([[0.0, 0.0], [1.0, 0.0], [5.0, 5.0]])
        >>> shape_consistency_loss(betas, torch.tensor([0, 0, 1]))
        tensor(0.5000)
        >>> shape_consistency_loss(betas, torch.tensor([0, 0, 0]), reduction="none")
        tensor([ 0.5000, 25.0000, 20.5000])
    """
    check_reduction(reduction)
    check_floating(betas, "betas")
    dims = check_shape(betas, ["B", "K"], "betas")
    check_group(group, dims["B"])
    check_same_device({"betas": betas, "group": group})
    check_finite(betas, "betas")  # a value check, see kornia_tpose.core.check
    return pairwise_penalty(betas, group, pairs=pairs, penalty=penalty, eps=eps,
                            reduction=reduction)


class ShapeConsistencyLoss(nn.Module):
    """Module form of :func:`shape_consistency_loss`; stores only its options.

    Args:
        pairs: ``"all"`` (default) or ``"consecutive"``.
        penalty: ``"l2"`` (squared, default), ``"l1"`` or ``"charbonnier"``.
        eps: the Charbonnier width.
        reduction: ``"mean"`` (default) or ``"none"``.

    Raises:
        ValueError: when ``pairs``, ``penalty`` or ``reduction`` is not one of these,
            or ``eps`` is not finite and > 0 with ``"charbonnier"``.
    """

    def __init__(self, *, pairs: PairMode = "all", penalty: Penalty = "l2", eps: float = 1e-3,
                 reduction: Reduction = "mean"):
        super().__init__()
        check_pairs(pairs)
        check_penalty(penalty, eps)
        check_reduction(reduction)
        self.pairs = pairs
        self.penalty = penalty
        self.eps = eps
        self.reduction = reduction

    def extra_repr(self) -> str:
        """The settings shown by ``print(module)``."""
        return settings_repr(pairs=self.pairs, penalty=self.penalty, eps=self.eps,
                             reduction=self.reduction)

    def forward(self, betas: torch.Tensor, group: torch.Tensor) -> torch.Tensor:
        """See :func:`shape_consistency_loss`.

        Args:
            betas: ``(B, K)`` predicted shape coefficients.
            group: ``(B,)`` integer group ids.

        Raises:
            TypeError: when ``betas`` is not a floating-point tensor or ``group`` not an
                integer tensor.
            ShapeError: when ``betas`` is not ``(B, K)`` or ``group`` not ``(B,)``.
            ValueError: when ``group`` is on the meta device or the tensors are on
                different devices.
            ValueCheckError: on NaN or infinite betas (a value check).
        """
        return shape_consistency_loss(
            betas, group, pairs=self.pairs, penalty=self.penalty, eps=self.eps,
            reduction=self.reduction,
        )
