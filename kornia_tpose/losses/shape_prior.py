"""The shape prior ``||beta||^2``: keeps the betas near the mean shape."""

from __future__ import annotations

import torch

from kornia_tpose.core.check import check_finite, check_floating, check_shape
from kornia_tpose.losses.reduction import Reduction, ReductionLoss, check_reduction, reduce_loss

__all__ = ["ShapePriorLoss", "shape_prior_loss"]


def shape_prior_loss(betas: torch.Tensor, *, reduction: Reduction = "mean") -> torch.Tensor:
    """Mean over the batch of ``||beta||^2``.

    The betas are coefficients of a PCA basis whose components have unit variance,
    so this is the negative log-likelihood of the shape under the body model's
    Gaussian (up to a constant and a factor 2).

    Args:
        betas: ``(B, K)`` shape coefficients.
        reduction: ``"mean"`` (the scalar above) or ``"none"``: ``(B,)``, each
            sample's ``||beta_b||^2``, whose plain mean is the ``"mean"`` value.

    Returns:
        A scalar (0 for an empty batch), or ``(B,)`` with ``reduction="none"``.

    Raises:
        ValueError: when ``reduction`` is not ``"mean"`` or ``"none"``.
        TypeError: when ``betas`` is not a floating-point tensor.
        ShapeError: when ``betas`` is not ``(B, K)``.
        ValueCheckError: on NaN or infinite betas (a value check, see
            :mod:`kornia_tpose.core.check`).

    Example:
        >>> import torch
        >>> shape_prior_loss(torch.tensor([[3.0, 4.0], [0.0, 0.0]]))
        tensor(12.5000)
        >>> shape_prior_loss(torch.tensor([[3.0, 4.0], [0.0, 0.0]]), reduction="none")
        tensor([25.,  0.])
    """
    check_reduction(reduction)
    check_floating(betas, "betas")
    check_shape(betas, ["B", "K"], "betas")
    check_finite(betas, "betas")  # a value check, see kornia_tpose.core.check
    return reduce_loss(betas.square().sum(-1), reduction)


class ShapePriorLoss(ReductionLoss):
    """Module form of :func:`shape_prior_loss`; stores only its ``reduction``.

    Args:
        reduction: ``"mean"`` (default) or ``"none"``.

    Raises:
        ValueError: when ``reduction`` is not ``"mean"`` or ``"none"``.
    """

    def forward(self, betas: torch.Tensor) -> torch.Tensor:
        """See :func:`shape_prior_loss`.

        Args:
            betas: ``(B, K)`` shape coefficients.

        Raises:
            TypeError: when ``betas`` is not a floating-point tensor.
            ShapeError: when ``betas`` is not ``(B, K)``.
            ValueCheckError: on NaN or infinite betas (a value check).
        """
        return shape_prior_loss(betas, reduction=self.reduction)
