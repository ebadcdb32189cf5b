"""SPIN's camera-scale term ``exp(-10 s)^2``: keeps the weak-perspective scale positive."""

from __future__ import annotations

import torch
from torch import nn

from kornia_tpose.core.check import check_finite, check_floating, check_positive, check_shape
from kornia_tpose.core.display import settings_repr
from kornia_tpose.losses.reduction import Reduction, check_reduction, reduce_loss

__all__ = ["CameraScaleLoss", "camera_scale_loss"]


def camera_scale_loss(
    scale: torch.Tensor, *, sharpness: float = 10.0, reduction: Reduction = "mean"
) -> torch.Tensor:
    """Mean over the batch of ``exp(-sharpness * s)^2``, SPIN's camera term.

    A weak-perspective scale ``s <= 0`` puts the camera behind the body (or
    collapses the image to one point); this term grows exponentially as ``s``
    falls below ``1 / sharpness`` and vanishes for the scales of a person in the
    crop (``exp(-18) ~ 1.5e-8`` at ``s = 0.9``, the mean camera). SPIN adds it with
    weight 1 (``sharpness=10``); it is the term that "forces the network to predict
    positive depth values" (a positive ``s`` is a positive depth ``2 f / (S s)``).

    Args:
        scale: ``(B,)`` predicted scales ``s`` (the first entry of the camera vector,
            the same in the paper's and SPIN's conventions).
        sharpness: how fast the penalty grows below ``s = 0``; SPIN's 10.
        reduction: ``"mean"`` (the scalar above) or ``"none"``: ``(B,)``, each
            sample's ``exp(-sharpness * s_b)^2``, whose plain mean is the ``"mean"``
            value.

    Returns:
        A scalar (0 for an empty batch), or ``(B,)`` with ``reduction="none"``.

    Raises:
        ValueError: when ``reduction`` is not ``"mean"`` or ``"none"``, or
            ``sharpness`` is not a finite number > 0.
        TypeError: when ``scale`` is not a floating-point tensor.
        ShapeError: when ``scale`` is not ``(B,)``.
        ValueCheckError: on non-finite scales (a value check, see
            :mod:`kornia_tpose.core.check`).

    Example:
        >>> import torch
        >>> camera_scale_loss(torch.tensor([0.0, 0.9]))
        tensor(0.5000)
        >>> camera_scale_loss(torch.tensor([0.0, 0.9]), reduction="none")
        tensor([1.0000e+00, 1.5230e-08])
    """
    check_reduction(reduction)
    check_floating(scale, "scale")
    check_shape(scale, ["B"], "scale")
    sharpness = check_positive(sharpness, "sharpness", "a finite positive number")
    check_finite(scale, "scale")
    return reduce_loss(torch.exp(-2.0 * float(sharpness) * scale), reduction)


class CameraScaleLoss(nn.Module):
    """Module form of :func:`camera_scale_loss`; stores only its options.

    Args:
        sharpness: how fast the penalty grows below ``s = 0``; SPIN's 10.
        reduction: ``"mean"`` (default) or ``"none"``.

    Raises:
        ValueError: when ``sharpness`` is not a finite number > 0 or ``reduction`` is
            not ``"mean"`` or ``"none"``.
    """

    def __init__(self, *, sharpness: float = 10.0, reduction: Reduction = "mean") -> None:
        super().__init__()
        check_positive(sharpness, "sharpness", "a finite positive number")
        check_reduction(reduction)
        self.sharpness = sharpness
        self.reduction = reduction

    def extra_repr(self) -> str:
        """The settings shown by ``print(module)``."""
        return settings_repr(sharpness=self.sharpness, reduction=self.reduction)

    def forward(self, scale: torch.Tensor) -> torch.Tensor:
        """See :func:`camera_scale_loss`.

        Args:
            scale: ``(B,)`` predicted weak-perspective scales ``s``.

        Raises:
            TypeError: when ``scale`` is not a floating-point tensor.
            ShapeError: when ``scale`` is not ``(B,)``.
            ValueCheckError: on non-finite scales (a value check).
        """
        return camera_scale_loss(scale, sharpness=self.sharpness, reduction=self.reduction)
