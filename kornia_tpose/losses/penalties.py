"""Elementwise penalties shared by the losses: L1, L2 (squared) and Charbonnier."""

from __future__ import annotations

import math
from typing import Literal

import torch

from kornia_tpose.core.check import check_choice, check_tensor

__all__ = ["Penalty", "PENALTIES", "apply_penalty", "charbonnier", "check_penalty"]

Penalty = Literal["l1", "l2", "charbonnier"]
PENALTIES = ("l1", "l2", "charbonnier")


def check_penalty(penalty: str, eps: float) -> None:
    """Check a penalty's name (``"l1"``, ``"l2"``, ``"charbonnier"``) and Charbonnier's width.

    Args:
        penalty: the penalty's name.
        eps: the Charbonnier width, checked with ``"charbonnier"`` only.

    Raises:
        ValueError: naming ``penalty`` or ``eps``, what was expected and what came.
    """
    check_choice(penalty, PENALTIES, "penalty")
    if penalty == "charbonnier":
        _check_width(eps)


def _check_width(eps: float) -> None:
    if not eps > 0 or not math.isfinite(eps):  # eps = inf gives inf - inf = NaN
        raise ValueError(f"eps: expected a finite positive number, got {eps!r}")


def charbonnier(x: torch.Tensor, eps: float = 1e-3) -> torch.Tensor:
    """The Charbonnier penalty ``sqrt(x^2 + eps^2) - eps`` (a smooth, robust L1).

    It is zero at ``x = 0``, quadratic (``x^2 / (2 eps)``) for ``|x| << eps`` and grows
    like ``|x|`` for ``|x| >> eps``; its gradient is finite everywhere.

    Args:
        x: any tensor of residuals.
        eps: the width of the quadratic region, finite and ``> 0``.

    Raises:
        ValueError: when ``eps`` is not a finite number > 0.

    Example:
        >>> import torch
        >>> charbonnier(torch.tensor([0.0, 3.0]), eps=4.0)
        tensor([0., 1.])
    """
    _check_width(eps)
    return torch.sqrt(x * x + eps * eps) - eps


def apply_penalty(x: torch.Tensor, penalty: Penalty, eps: float = 1e-3) -> torch.Tensor:
    """Apply a named elementwise penalty to residuals ``x``.

    Args:
        x: residuals, any shape.
        penalty: ``"l1"`` (``|x|``), ``"l2"`` (``x^2``, squared) or ``"charbonnier"``
            (:func:`charbonnier` with ``eps``).
        eps: the Charbonnier width (ignored by the other penalties).

    Returns:
        A tensor of the shape of ``x``.

    Raises:
        TypeError: when ``x`` is not a tensor.
        ValueError: when ``penalty`` is not one of these, or ``eps`` is not a finite
            number > 0 with ``"charbonnier"``.

    Example:
        >>> import torch
        >>> apply_penalty(torch.tensor([-2.0, 1.0]), "l2")
        tensor([4., 1.])
    """
    check_tensor(x, "x")
    check_choice(penalty, PENALTIES, "penalty")
    if penalty == "l1":
        return x.abs()
    if penalty == "l2":
        return x * x
    return charbonnier(x, eps)
