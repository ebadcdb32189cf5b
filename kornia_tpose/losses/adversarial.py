"""The adversarial pose and shape prior of HMR (paper §3.4, Eq. 4): the LSGAN losses.

The discriminator network itself is
:class:`kornia_tpose.models.discriminator.PoseShapeDiscriminator`; the losses here
take its ``(B, D)`` score tensors (``D = 23 + 1 + 1``: one score per joint, the full
pose, the shape), one least-squares GAN term per column. The real samples come from
:class:`kornia_tpose.training.prior.real_poses.RealPoseSampler`.
"""

from __future__ import annotations

import torch

from kornia_tpose.core.check import (
    check_finite,
    check_floating,
    check_same_device,
    check_shape,
)
from kornia_tpose.losses.reduction import Reduction, ReductionLoss, check_reduction, reduce_loss

__all__ = [
    "LSGANDiscriminatorLoss",
    "LSGANGeneratorLoss",
    "lsgan_discriminator_loss",
    "lsgan_generator_loss",
]

def _mean_over_batch(x: torch.Tensor) -> torch.Tensor:
    """Per-column mean over the batch; an empty batch gives zeros (no NaN)."""
    return x.sum(dim=0) / max(x.shape[0], 1)


def lsgan_generator_loss(
    fake_scores: torch.Tensor, *, reduction: Reduction = "mean"
) -> torch.Tensor:
    """Generator loss ``sum_k mean_b (D_k(fake_b) - 1)^2``.

    Args:
        fake_scores: ``(B, D)`` discriminator scores of the predicted poses and shapes
            (gradient flowing back to the predictions).
        reduction: ``"mean"`` (the scalar above) or ``"none"``: ``(B,)`` each sample's
            ``sum_k (D_k(fake_b) - 1)^2``, whose plain mean over the batch is the
            ``"mean"`` value (an empty batch gives ``(0,)``).

    Returns:
        A scalar, the sum over the ``D`` discriminators of the batch mean, or ``(B,)``
        with ``reduction="none"``.

    Raises:
        ValueError: when ``reduction`` is not ``"mean"`` or ``"none"``.
        TypeError: when ``fake_scores`` is not a floating-point tensor.
        ShapeError: when ``fake_scores`` is not ``(B, D)``.
        ValueCheckError: when ``fake_scores`` holds NaN or infinite values (a value
            check, see :mod:`kornia_tpose.core.check`).

    Example:
        >>> import torch
        >>> lsgan_generator_loss(torch.zeros(4, 25))
        tensor(25.)
        >>> lsgan_generator_loss(torch.zeros(2, 25), reduction="none")
        tensor([25., 25.])
    """
    check_reduction(reduction)
    check_floating(fake_scores, "fake_scores")
    check_shape(fake_scores, ["B", "D"], "fake_scores")
    check_finite(fake_scores, "fake_scores")  # a value check, see kornia_tpose.core.check
    return reduce_loss((fake_scores - 1.0) ** 2, reduction)


def lsgan_discriminator_loss(
    real_scores: torch.Tensor, fake_scores: torch.Tensor, *, reduction: Reduction = "mean"
) -> torch.Tensor:
    """Discriminator loss ``sum_k [mean_b (D_k(real_b) - 1)^2 + mean_b D_k(fake_b)^2]``.

    Args:
        real_scores: ``(B_real, D)`` scores of real samples (e.g. from
            :class:`~kornia_tpose.training.prior.real_poses.RealPoseSampler`).
        fake_scores: ``(B_fake, D)`` scores of **detached** predictions (the
            discriminator step must not update the regressor).
        reduction: ``"mean"`` (the scalar above) or ``"none"``: ``(B_real + B_fake,)``,
            one value per scored sample, the real ones first: ``sum_k (D_k(real_b) -
            1)^2``, then ``sum_k D_k(fake_b)^2``. The ``"mean"`` value is the plain
            mean of the first ``B_real`` values plus that of the last ``B_fake``
            (an empty part adds ``0``).

    Returns:
        A scalar tensor, or ``(B_real + B_fake,)`` with ``reduction="none"``.

    Raises:
        ValueError: when ``reduction`` is not ``"mean"`` or ``"none"``, or the two
            tensors are on different devices.
        TypeError: when ``real_scores`` is not a floating-point tensor or
            ``fake_scores`` not one of its dtype.
        ShapeError: when either is not 2-D or their numbers of columns ``D`` differ.
        ValueCheckError: when either holds NaN or infinite values (a value check, see
            :mod:`kornia_tpose.core.check`).

    Example:
        >>> import torch
        >>> lsgan_discriminator_loss(torch.ones(3, 25), torch.zeros(5, 25))
        tensor(0.)
        >>> lsgan_discriminator_loss(torch.ones(1, 25), torch.ones(2, 25), reduction="none")
        tensor([ 0., 25., 25.])
    """
    check_reduction(reduction)
    check_floating(real_scores, "real_scores")
    dims = check_shape(real_scores, ["B_real", "D"], "real_scores")
    check_floating(fake_scores, "fake_scores", real_scores.dtype)
    check_shape(fake_scores, ["B_fake", "D"], "fake_scores", dims)
    check_same_device({"real_scores": real_scores, "fake_scores": fake_scores})
    check_finite(real_scores, "real_scores")  # value checks, see kornia_tpose.core.check
    check_finite(fake_scores, "fake_scores")
    real, fake = (real_scores - 1.0) ** 2, fake_scores**2
    if reduction == "none":
        return torch.cat([reduce_loss(real, "none"), reduce_loss(fake, "none")])
    # Each part's batch mean per discriminator (as reduce_loss's mean), added per
    # discriminator, then summed over them.
    return (_mean_over_batch(real) + _mean_over_batch(fake)).sum()


class LSGANGeneratorLoss(ReductionLoss):
    """Module form of :func:`lsgan_generator_loss`; stores only its ``reduction``.

    Args:
        reduction: ``"mean"`` (default) or ``"none"``.

    Raises:
        ValueError: when ``reduction`` is not ``"mean"`` or ``"none"``.
    """

    def forward(self, fake_scores: torch.Tensor) -> torch.Tensor:
        """See :func:`lsgan_generator_loss`.

        Args:
            fake_scores: ``(B, D)`` discriminator scores of the predictions.

        Raises:
            TypeError: when ``fake_scores`` is not a floating-point tensor.
            ShapeError: when ``fake_scores`` is not ``(B, D)``.
            ValueCheckError: when ``fake_scores`` holds NaN or infinite values (a
                value check).
        """
        return lsgan_generator_loss(fake_scores, reduction=self.reduction)


class LSGANDiscriminatorLoss(ReductionLoss):
    """Module form of :func:`lsgan_discriminator_loss`; stores only its ``reduction``.

    Args:
        reduction: ``"mean"`` (default) or ``"none"``.

    Raises:
        ValueError: when ``reduction`` is not ``"mean"`` or ``"none"``.
    """

    def forward(self, real_scores: torch.Tensor, fake_scores: torch.Tensor) -> torch.Tensor:
        """See :func:`lsgan_discriminator_loss`.

        Args:
            real_scores: ``(B_real, D)`` scores of real samples.
            fake_scores: ``(B_fake, D)`` scores of detached predictions.

        Raises:
            ValueError: when the two tensors are on different devices.
            TypeError: when ``real_scores`` is not a floating-point tensor or
                ``fake_scores`` not one of its dtype.
            ShapeError: when either is not 2-D or their numbers of columns differ.
            ValueCheckError: when either holds NaN or infinite values (a value check).
        """
        return lsgan_discriminator_loss(real_scores, fake_scores, reduction=self.reduction)
