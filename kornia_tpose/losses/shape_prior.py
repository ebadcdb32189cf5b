"""The shape prior ``||beta||^2``: keeps the betas near the mean shape."""

from __future__ import annotations

import torch
from torch import nn

from kornia_tpose.core.check import check_finite, check_floating, check_shape

__all__ = ["ShapePriorLoss", "shape_prior_loss"]


def shape_prior_loss(betas: torch.Tensor) -> torch.Tensor:
    """Mean over the batch of ``||beta||^2``.

    The betas are coefficients of a PCA basis whose components have unit variance,
    so this is the negative log-likelihood of the shape under the body model's
    Gaussian (up to a constant and a factor 2).

    Args:
        betas: ``(B, K)`` shape coefficients.

    Returns:
        A scalar; 0 for an empty batch.

    Example:
        >>> import torch
        >>> shape_prior_loss(torch.tensor([[3.0, 4.0], [0.0, 0.0]]))
        tensor(12.5000)
    """
    check_floating(betas, "betas")
    check_shape(betas, ["B", "K"], "betas")
    check_finite(betas, "betas")  # a value check, see kornia_tpose.core.check
    if betas.shape[0] == 0:
        return betas.sum() * 0
    return betas.square().sum(-1).mean()


class ShapePriorLoss(nn.Module):
    """Module form of :func:`shape_prior_loss` (no options)."""

    def forward(self, betas: torch.Tensor) -> torch.Tensor:
        """See :func:`shape_prior_loss`."""
        return shape_prior_loss(betas)
