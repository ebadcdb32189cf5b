"""The two halves of the HMR adversarial game, shared by fitting and training.

The least-squares GAN losses are :mod:`kornia_tpose.losses.adversarial`'s; these
helpers score with a :class:`~kornia_tpose.models.PoseShapeDiscriminator` and take
one discriminator step, as in HMR: real samples pushed to 1, the (detached)
current estimates to 0.

Two choices HMR makes are options here:

* **Which estimates.** HMR scores the estimate of every iteration of its regressor
  (``src/trainer.py``: the rotations and shapes of all stages go to the
  discriminator, with as many real samples, and the generator's term averages over
  them all); :func:`iteration_samples` stacks an
  :class:`~kornia_tpose.models.IEFHead`'s iterations for that. Passing only the
  final estimate is the other choice.
* **The shape score.** HMR's real poses always come with shapes. When the pool of
  real poses has none, the shape's score (the discriminator's last column) has no
  real samples to learn from: ``shape=False`` leaves it out of the generator's term
  (:func:`generator_term`) and of the discriminator's loss
  (:func:`discriminator_step`), so neither learns from it.

Under data-parallel training (``torch.distributed`` initialised with several
processes, as Lightning's DDP strategy does) each process scores its own real and
fake samples; :func:`discriminator_step` averages the discriminator's gradients over
the processes before its optimiser steps (:func:`average_gradients`), as DDP does for
the regressor's, so every process keeps the same discriminator.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.distributed as dist
from torch import nn

from kornia_tpose.core.check import ShapeError
from kornia_tpose.losses.adversarial import lsgan_discriminator_loss, lsgan_generator_loss
from kornia_tpose.models.regressor import decode_parameters
from kornia_tpose.training.prior.real_poses import RealPoseSampler

__all__ = [
    "average_gradients",
    "discriminator_scores",
    "discriminator_step",
    "generator_term",
    "iteration_samples",
]


def discriminator_scores(
    disc: nn.Module, rotmats: torch.Tensor, betas: torch.Tensor, *, shape: bool = True
) -> torch.Tensor:
    """``disc``'s scores of ``rotmats`` and ``betas``, without the shape's when ``shape`` is False.

    Args:
        disc: the discriminator; its scores are ``(B, D)``, the shape's last (as
            :class:`~kornia_tpose.models.PoseShapeDiscriminator`'s, and HMR's).
        rotmats: ``(B, J - 1, 3, 3)`` relative rotations of the non-root joints.
        betas: ``(B, K)`` shapes.
        shape: keep the shape's score; ``False`` drops the last column, so that nothing
            learns from it (neither the discriminator nor the betas scored).

    Returns:
        ``(B, D)`` scores, or ``(B, D - 1)`` with ``shape=False``.

    Raises:
        ShapeError: the scores are not ``(B, D)`` with ``D >= 2`` when ``shape=False``.
    """
    scores = disc(rotmats, betas)
    if shape:
        return scores
    if not isinstance(scores, torch.Tensor) or scores.dim() != 2 or scores.shape[1] < 2:
        got = tuple(scores.shape) if isinstance(scores, torch.Tensor) else type(scores)
        raise ShapeError(f"disc: expected scores of shape (B, D) with D >= 2, the shape's "
                         f"last, to leave the shape's out (shape=False), got {got}")
    return scores[:, :-1]


def generator_term(
    disc: nn.Module, rotmats: torch.Tensor, betas: torch.Tensor, *, shape: bool = True
) -> torch.Tensor:
    """The generator's adversarial term ``sum_k mean_b (D_k(theta_b) - 1)^2`` (paper Eq. 4).

    Args:
        disc: the discriminator.
        rotmats: ``(B, J - 1, 3, 3)`` relative rotations of the non-root joints; the
            estimates of several iterations stacked (:func:`iteration_samples`) give
            HMR's term, the mean over every iteration's estimates.
        betas: ``(B, K)`` shapes.
        shape: count the shape's score (the last column); ``False`` when the real
            poses have no shapes (see :func:`discriminator_scores`).

    Returns:
        The scalar term.

    Raises:
        ShapeError: naming ``disc``, with ``shape=False``, when its scores are not
            ``(B, D)`` with ``D >= 2`` (see :func:`discriminator_scores`).
    """
    return lsgan_generator_loss(discriminator_scores(disc, rotmats, betas, shape=shape))


def iteration_samples(
    iterations: Sequence[torch.Tensor], num_joints: int, num_betas: int
) -> tuple[torch.Tensor, torch.Tensor]:
    """Every iteration's estimate, stacked, as the discriminator takes them (HMR's fakes).

    Args:
        iterations: ``T`` flat parameter vectors ``(B, 6J + K + 3)``, one per iteration
            in :class:`~kornia_tpose.models.IEFHead`'s layout (interleaved 6D): the
            ``iterations`` of :class:`~kornia_tpose.models.RegressorOutput`, or those
            :func:`~kornia_tpose.models.read_iterations` returns for any output (in
            that layout whatever the output's), decoded with
            :func:`~kornia_tpose.models.regressor.decode_parameters`.
        num_joints: ``J``, the body's rotations (the root first).
        num_betas: ``K``.

    Returns:
        ``(rotmats, betas)``: ``(T * B, J - 1, 3, 3)`` the relative rotations of the
        non-root joints and ``(T * B, K)`` the shapes, iteration ``t``'s estimates in
        rows ``t * B`` to ``(t + 1) * B - 1`` (the gradient flows back to each).

    Raises:
        ValueError: ``iterations`` is empty.
        ShapeError: an iteration is not ``(B, 6J + K + 3)`` with the first one's ``B``.
    """
    if len(iterations) == 0:
        raise ValueError("iterations: expected at least one parameter vector, got none")
    rotmats, betas = [], []
    for t, params in enumerate(iterations):
        if params.shape[:1] != iterations[0].shape[:1]:
            raise ShapeError(f"iterations[{t}]: expected batch size {iterations[0].shape[0]} "
                             f"(iterations[0]'s), got shape {tuple(params.shape)}")
        _, mats, shapes, _ = decode_parameters(params, num_joints, num_betas)
        rotmats.append(mats[:, 1:])
        betas.append(shapes)
    return torch.cat(rotmats), torch.cat(betas)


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
    *,
    shape: bool | None = None,
) -> float:
    """One discriminator update on real samples vs. detached estimates; returns its loss.

    Args:
        disc: the discriminator.
        optimiser: its optimiser.
        real: the pool of real poses (and shapes).
        fake_rotmats: ``(B, J - 1, 3, 3)`` the current estimates (detached here); the
            estimates of every iteration stacked (:func:`iteration_samples`) for HMR's.
        fake_betas: ``(B, K)``.
        generator: random source of the real draw.
        real_batch: real samples per step; ``B`` when ``None`` (as many as the fakes,
            HMR's balance, also when they stack several iterations).
        shape: train the shape's score (the discriminator's last column). With
            ``False`` it is left out of the loss and gets no gradient; ``None`` (the
            default) is ``real.has_betas``. Score the generator's term the same way
            (:func:`generator_term`'s ``shape``).

    Raises:
        ValueError: ``shape=True`` with a pool that has no shapes (its score would
            learn that only the mean shape is real).
        ShapeError: naming ``real``, when the pool's poses have another number of
            rotations, or its shapes another number of coefficients, than the
            discriminator takes (its ``num_joints`` and ``num_betas`` when it has
            them, else those of ``fake_rotmats`` and ``fake_betas``): a pool of
            another body model's shapes (SMPL's 10 betas for Anny's 6, say).

    Under ``torch.distributed`` with several processes the gradients are averaged
    over them before the step (:func:`average_gradients`); the returned loss is this
    process's.
    """
    if shape is None:
        shape = real.has_betas
    elif shape and not real.has_betas:
        raise ValueError("shape: True trains the discriminator's shape score on real shapes, "
                         "but the pool of real poses has none (RealPoseSampler.has_betas is "
                         "False): give the pool betas, or pass shape=False (or None)")
    batch = fake_rotmats.shape[0] if real_batch is None else real_batch
    sample = real.sample(
        batch, generator=generator, device=fake_rotmats.device, dtype=fake_rotmats.dtype
    )
    _check_pool_fits(disc, real, sample.rotmats, sample.betas, fake_rotmats, fake_betas)
    real_betas = sample.betas
    if real_betas is None:  # with shape=False only an input: its score is dropped
        real_betas = fake_betas.new_zeros(batch, fake_betas.shape[1])
    real_scores = discriminator_scores(disc, sample.rotmats, real_betas, shape=shape)
    fake_scores = discriminator_scores(disc, fake_rotmats.detach(), fake_betas.detach(),
                                       shape=shape)
    loss = lsgan_discriminator_loss(real_scores, fake_scores)
    optimiser.zero_grad(set_to_none=True)
    loss.backward()
    average_gradients(disc)
    optimiser.step()
    return float(loss.detach())


def _check_pool_fits(
    disc: nn.Module, real: RealPoseSampler, rotmats: torch.Tensor, betas: torch.Tensor | None,
    fake_rotmats: torch.Tensor, fake_betas: torch.Tensor,
) -> None:
    """Name the pool when its samples do not fit the discriminator (it would name betas)."""
    what = type(disc).__name__
    joints = getattr(disc, "num_joints", None)
    source = f"{what}.num_joints"
    if not isinstance(joints, int) or isinstance(joints, bool):
        joints, source = fake_rotmats.shape[1], f"fake_rotmats {tuple(fake_rotmats.shape)}"
    if rotmats.shape[1] != joints:
        raise ShapeError(
            f"real: expected a pool of real poses of {joints} rotations each (the "
            f"discriminator's, {source}), got {rotmats.shape[1]} per drawn pose (drawn "
            f"rotations of shape {tuple(rotmats.shape)}; RealPoseSampler's num_joints and "
            f"has_root say which rotations of the pool's poses are kept)"
        )
    if betas is None:
        return
    coefficients = getattr(disc, "num_betas", None)
    source = f"{what}.num_betas"
    if not isinstance(coefficients, int) or isinstance(coefficients, bool):
        coefficients, source = fake_betas.shape[1], f"fake_betas {tuple(fake_betas.shape)}"
    if betas.dim() != 2 or betas.shape[1] != coefficients:
        pool = getattr(real, "betas", None)
        held = (f" (RealPoseSampler.betas of shape {tuple(pool.shape)})"
                if isinstance(pool, torch.Tensor) else "")
        raise ShapeError(
            f"real: expected a pool of real shapes of {coefficients} coefficients (the "
            f"discriminator's, {source}), got {betas.shape[-1]}{held}: the pool's betas "
            f"must be the shapes of the body model the discriminator scores; build the "
            f"pool with those, or without betas (the shape's score is then left out, "
            f"shape=False)"
        )
