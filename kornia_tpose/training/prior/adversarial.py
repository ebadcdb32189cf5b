"""The two halves of the HMR adversarial game, shared by fitting and training.

The least-squares GAN losses are :mod:`kornia_tpose.losses.adversarial`'s; these
helpers score with a :class:`~kornia_tpose.models.PoseShapeDiscriminator` and take
one discriminator step, as in HMR: real samples pushed to 1, the (detached)
current estimates to 0.
"""

from __future__ import annotations

import torch
from torch import nn

from kornia_tpose.losses.adversarial import lsgan_discriminator_loss, lsgan_generator_loss
from kornia_tpose.training.prior.real_poses import RealPoseSampler

__all__ = ["generator_term", "discriminator_step"]


def generator_term(disc: nn.Module, rotmats: torch.Tensor, betas: torch.Tensor) -> torch.Tensor:
    """The generator's adversarial term ``sum_k (D_k(theta) - 1)^2`` (paper Eq. 4).

    Args:
        disc: the discriminator.
        rotmats: ``(B, J - 1, 3, 3)`` relative rotations of the non-root joints.
        betas: ``(B, K)`` shapes.
    """
    return lsgan_generator_loss(disc(rotmats, betas))


def discriminator_step(
    disc: nn.Module,
    optimiser: torch.optim.Optimizer,
    real: RealPoseSampler,
    fake_rotmats: torch.Tensor,
    fake_betas: torch.Tensor,
    generator: torch.Generator | None = None,
    real_batch: int | None = None,
) -> float:
    """One discriminator update on real samples vs. detached estimates; returns its loss.

    Args:
        disc: the discriminator.
        optimiser: its optimiser.
        real: the pool of real poses (and shapes; zeros when it has none).
        fake_rotmats: ``(B, J - 1, 3, 3)`` the current estimates (detached here).
        fake_betas: ``(B, K)``.
        generator: random source of the real draw.
        real_batch: real samples per step; ``B`` when ``None``.
    """
    batch = fake_rotmats.shape[0] if real_batch is None else real_batch
    sample = real.sample(
        batch, generator=generator, device=fake_rotmats.device, dtype=fake_rotmats.dtype
    )
    real_betas = sample.betas
    if real_betas is None:
        real_betas = fake_betas.new_zeros(batch, fake_betas.shape[1])
    loss = lsgan_discriminator_loss(
        disc(sample.rotmats, real_betas), disc(fake_rotmats.detach(), fake_betas.detach())
    )
    optimiser.zero_grad(set_to_none=True)
    loss.backward()
    optimiser.step()
    return float(loss.detach())
