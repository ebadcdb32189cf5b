"""Which way the shared discriminator update pushes the real and the fake scores."""

import torch

from kornia_tpose.geometry.rotations import axis_angle_to_rotmat
from kornia_tpose.models.discriminator import PoseShapeDiscriminator
from kornia_tpose.training.prior.adversarial import discriminator_step, generator_term
from kornia_tpose.training.prior.real_poses import RealPoseSampler


def _setup(seed=0):
    torch.manual_seed(seed)
    disc = PoseShapeDiscriminator(23, 10, pose_hidden=32)
    g = torch.Generator().manual_seed(seed)
    real = RealPoseSampler(0.2 * torch.randn(256, 24, 3, generator=g),
                           0.5 * torch.randn(256, 10, generator=g))
    # fakes far from the real pool: large rotations, large shapes
    fake_rotmats = axis_angle_to_rotmat(1.5 * torch.randn(16, 23, 3, generator=g))
    fake_betas = 3.0 * torch.randn(16, 10, generator=g)
    return disc, real, fake_rotmats, fake_betas


def _mean_scores(disc, real, fake_rotmats, fake_betas):
    with torch.no_grad():
        sample = real.sample(256, generator=torch.Generator().manual_seed(99))
        return (float(disc(sample.rotmats, sample.betas).mean()),
                float(disc(fake_rotmats, fake_betas).mean()))


def test_discriminator_step_raises_real_and_lowers_fake_scores():
    disc, real, fake_rotmats, fake_betas = _setup()
    optimiser = torch.optim.Adam(disc.parameters(), lr=3e-3)
    real_before, fake_before = _mean_scores(disc, real, fake_rotmats, fake_betas)
    g = torch.Generator().manual_seed(1)
    for _ in range(60):
        discriminator_step(disc, optimiser, real, fake_rotmats, fake_betas, g, 64)
    real_after, fake_after = _mean_scores(disc, real, fake_rotmats, fake_betas)
    # LSGAN targets: real -> 1, fake -> 0 (the fakes start near 0 already)
    assert real_after > real_before + 0.3
    assert real_after > 0.5 > fake_after
    assert (real_after - fake_after) > (real_before - fake_before) + 0.3


def test_generator_term_pulls_fakes_towards_real_scores():
    disc, real, fake_rotmats, fake_betas = _setup(1)
    optimiser = torch.optim.Adam(disc.parameters(), lr=1e-3)
    g = torch.Generator().manual_seed(2)
    for _ in range(30):
        discriminator_step(disc, optimiser, real, fake_rotmats, fake_betas, g, 64)
    betas = fake_betas.clone().requires_grad_()
    before = generator_term(disc, fake_rotmats, betas)
    before.backward()
    with torch.no_grad():
        stepped = betas - 0.5 * betas.grad / betas.grad.norm()
        after = generator_term(disc, fake_rotmats, stepped)
        score_before = disc(fake_rotmats, fake_betas)[:, -1].mean()
        score_after = disc(fake_rotmats, stepped)[:, -1].mean()
    # a step down the generator term raises the shape discriminator's score of the fakes
    assert float(after) < float(before)
    assert float(score_after) > float(score_before)
