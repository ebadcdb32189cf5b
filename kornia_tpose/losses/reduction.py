"""The ``reduction`` option shared by the losses: one type, one check, one way to apply it.

Every loss with a ``reduction`` takes ``"mean"`` (the default: a scalar) or ``"none"``:
one value per sample, ``(B,)``, or per pair ``(P,)`` for the losses that compare the
frames of a group (texture, shape and mesh consistency). Each loss's docstring says
what its unit is and how the ``"none"`` values combine into the ``"mean"`` one.
"""

from __future__ import annotations

import math
from typing import Literal

import torch
from torch import nn

from kornia_tpose.core.check import check_choice
from kornia_tpose.core.display import settings_repr

__all__ = ["REDUCTIONS", "Reduction", "ReductionLoss", "check_reduction", "reduce_loss"]

#: The reductions every loss accepts.
Reduction = Literal["mean", "none"]
REDUCTIONS = ("mean", "none")


def check_reduction(reduction: object) -> None:
    """Check a ``reduction`` option (``"mean"`` or ``"none"``).

    Args:
        reduction: the option given.

    Raises:
        ValueError: naming ``reduction``, what was expected and what came.

    Example:
        >>> check_reduction("sum")
        Traceback (most recent call last):
        ...
        ValueError: reduction: expected one of ['mean', 'none'], got 'sum'
    """
    check_choice(reduction, REDUCTIONS, "reduction")


def _row_sums(x: torch.Tensor) -> torch.Tensor:
    """``(B,)`` the sum of each row of ``x`` (``x`` itself when it is 1-D)."""
    return x if x.dim() == 1 else x.flatten(1).sum(1)


def reduce_loss(
    numerator: torch.Tensor,
    reduction: Reduction,
    *,
    weight: torch.Tensor | float | None = None,
) -> torch.Tensor:
    """Reduce a loss given, per sample (row), its weighted terms and their weights.

    ``numerator`` is ``(B, ...)``: row ``b`` holds the terms of sample (or pair) ``b``,
    already multiplied by their weights. ``weight`` says how they are normalised:

    - a tensor (the shape of ``numerator``, or broadcastable to it): the weights of the
      terms. ``"mean"`` is the pooled weighted mean ``sum numerator / sum weight``
      (each sample counts by its total weight ``W_b``); ``"none"`` is ``(B,)``,
      ``L_b = sum_row numerator / W_b``, each sample's value as a batch of one. So
      ``"mean" = sum_b W_b L_b / sum_b W_b``. A zero total weight gives ``0`` (with a
      zero gradient): for the mean, and for a sample in ``"none"``.
    - a number ``w``: every term has the weight ``w`` (counts kept exact, as Python
      numbers); otherwise as a tensor.
    - ``None``: every sample has the weight 1 and its value is the **sum** of its
      terms: ``"none"`` is ``(B,)``, ``L_b = sum_row numerator``, and ``"mean"`` is
      their plain mean over the ``B`` samples (computed per term, then summed); an
      empty batch gives ``0``.

    Args:
        numerator: ``(B, ...)`` the weighted terms of each sample.
        reduction: ``"mean"`` or ``"none"``.
        weight: the terms' weights (see above).

    Returns:
        A scalar, or ``(B,)`` with ``reduction="none"``.

    Raises:
        ValueError: on a ``reduction`` other than ``"mean"`` and ``"none"``.

    Example:
        >>> import torch
        >>> terms = torch.tensor([[1.0, 3.0], [0.0, 0.0]])
        >>> weights = torch.tensor([[1.0, 1.0], [0.0, 0.0]])  # sample 1 has no weight
        >>> reduce_loss(terms, "none", weight=weights)
        tensor([2., 0.])
        >>> reduce_loss(terms, "mean", weight=weights)
        tensor(2.)
        >>> reduce_loss(terms, "mean")  # the mean over the samples of their sums
        tensor(2.)
    """
    check_reduction(reduction)
    if weight is None:
        if reduction == "none":
            return _row_sums(numerator)
        return (numerator.sum(dim=0) / max(numerator.shape[0], 1)).sum()
    if isinstance(weight, torch.Tensor):
        weight = weight.expand_as(numerator)
        if reduction == "none":
            total = _row_sums(weight)
            seen = total > 0
            return torch.where(seen, _row_sums(numerator) / torch.where(seen, total, 1.0), 0.0)
        total = weight.sum()
        return numerator.sum() / torch.where(total > 0, total, torch.ones_like(total))
    if reduction == "none":
        count = weight * math.prod(numerator.shape[1:])
        return _row_sums(numerator) / (count if count > 0 else 1)
    count = weight * numerator.numel()
    return numerator.sum() / (count if count > 0 else 1)


class ReductionLoss(nn.Module):
    """The base of the loss Modules whose only option is ``reduction``.

    Keeps ``reduction`` (checked by :func:`check_reduction`) and shows it in
    ``print(module)``; a subclass defines ``forward``, calling its function with
    ``reduction=self.reduction``.

    Args:
        reduction: ``"mean"`` (default) or ``"none"``.

    Raises:
        ValueError: when ``reduction`` is not ``"mean"`` or ``"none"``.
    """

    def __init__(self, *, reduction: Reduction = "mean") -> None:
        super().__init__()
        check_reduction(reduction)
        self.reduction = reduction

    def extra_repr(self) -> str:
        """The settings shown by ``print(module)``."""
        return settings_repr(reduction=self.reduction)
