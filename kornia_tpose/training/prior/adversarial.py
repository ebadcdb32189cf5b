"""The two halves of the HMR adversarial game, shared by fitting and training.

The least-squares GAN losses are :mod:`kornia_tpose.losses.adversarial`'s; these
helpers score with a :class:`~kornia_tpose.models.PoseShapeDiscriminator` and take
one discriminator step, as in HMR: real samples pushed to 1, the (detached)
current estimates to 0.

Under data-parallel training (``torch.distributed`` initialised with several
processes, as Lightning's DDP strategy does) each process scores its own real and
fake samples; :func:`discriminator_step` averages the discriminator's gradients over
the processes before its optimiser steps (:func:`average_gradients`), as DDP does for
the regressor's, so every process keeps the same discriminator.
"""

from __future__ import annotations

import torch
import torch.distributed as dist
from torch import nn

from kornia_tpose.losses.adversarial import lsgan_discriminator_loss, lsgan_generator_loss
from kornia_tpose.training.prior.real_poses import RealPoseSampler

__all__ = ["average_gradients", "generator_term", "discriminator_step"]


def generator_term(disc: nn.Module, rotmats: torch.Tensor, betas: torch.Tensor) -> torch.Tensor:
    """The generator's adversarial term ``sum_k (D_k(theta) - 1)^2`` (paper Eq. 4).

    Args:
        disc: the discriminator.
        rotmats: ``(B, J - 1, 3, 3)`` relative rotations of the non-root joints.
        betas: ``(B, K)`` shapes.
    """
    return lsgan_generator_loss(disc(rotmats, betas))


def average_gradients(module: nn.Module, group: dist.ProcessGroup | None = None) -> None:
    """Average ``module``'s gradients over the processes of ``group`` (in place).

    A no-op unless ``torch.distributed`` is initialised with more than one process.
    The gradients go in one flat bucket per dtype (one ``all_reduce`` each), the sum
    divided by the number of processes; a parameter without a gradient counts as a
    zero gradient where another process has one (as DDP counts it), and stays without
    one where no process has one. Every process gets the same gradients, so the same
    optimiser step keeps the same weights everywhere. Every process must call it (it
    is a collective).

    Args:
        module: the module whose parameters' ``.grad`` are averaged.
        group: the process group; ``None`` for the default one.
    """
    if not (dist.is_available() and dist.is_initialized()):
        return
    world = dist.get_world_size(group)
    if world < 2:
        return
    params = [p for p in module.parameters() if p.requires_grad]
    by_dtype: dict[torch.dtype, list[nn.Parameter]] = {}
    for p in params:
        by_dtype.setdefault(p.dtype, []).append(p)
    for dtype in sorted(by_dtype, key=str):  # the same order on every process
        members = by_dtype[dtype]
        device = members[0].device
        flat = [p.grad.detach().reshape(-1).to(device) if p.grad is not None
                else torch.zeros(p.numel(), dtype=dtype, device=device) for p in members]
        present = torch.tensor([p.grad is not None for p in members], dtype=dtype,
                               device=device)
        bucket = torch.cat([*flat, present])
        dist.all_reduce(bucket, op=dist.ReduceOp.SUM, group=group)
        counts = bucket[-len(members):]
        offset = 0
        for p, count in zip(members, counts.tolist(), strict=True):
            size = p.numel()
            if count > 0:
                mean = (bucket[offset:offset + size] / world).view_as(p).to(p.device)
                if p.grad is None:
                    p.grad = mean
                else:
                    p.grad.copy_(mean)
            offset += size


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

    Under ``torch.distributed`` with several processes the gradients are averaged
    over them before the step (:func:`average_gradients`); the returned loss is this
    process's.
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
    average_gradients(disc)
    optimiser.step()
    return float(loss.detach())
