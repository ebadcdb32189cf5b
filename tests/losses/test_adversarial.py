import pytest
import torch

from kornia_tpose.core.check import ShapeError
from kornia_tpose.geometry.rotations import axis_angle_to_rotmat
from kornia_tpose.losses import (
    LSGANDiscriminatorLoss,
    LSGANGeneratorLoss,
    lsgan_discriminator_loss,
    lsgan_generator_loss,
)
from kornia_tpose.models.discriminator import PoseShapeDiscriminator
from kornia_tpose.training.prior.real_poses import RealPoseSampler


def test_generator_loss_matches_loop(dtype, device):
    scores = torch.randn(6, 25, generator=torch.Generator().manual_seed(0))
    scores = scores.to(dtype=dtype, device=device)
    expected = sum(
        sum((float(scores[b, k]) - 1.0) ** 2 for b in range(6)) / 6 for k in range(25)
    )
    torch.testing.assert_close(float(lsgan_generator_loss(scores)), expected, rtol=1e-5, atol=0)
    torch.testing.assert_close(LSGANGeneratorLoss()(scores), lsgan_generator_loss(scores))


def test_discriminator_loss_matches_loop():
    g = torch.Generator().manual_seed(1)
    real = torch.randn(4, 25, generator=g, dtype=torch.float64)
    fake = torch.randn(7, 25, generator=g, dtype=torch.float64)
    expected = sum(
        sum((float(real[b, k]) - 1.0) ** 2 for b in range(4)) / 4
        + sum(float(fake[b, k]) ** 2 for b in range(7)) / 7
        for k in range(25)
    )
    torch.testing.assert_close(float(lsgan_discriminator_loss(real, fake)), expected)
    torch.testing.assert_close(LSGANDiscriminatorLoss()(real, fake),
                               lsgan_discriminator_loss(real, fake))


def test_gradcheck_and_empty_batch():
    scores = torch.randn(3, 25, dtype=torch.float64, requires_grad=True)
    real = torch.randn(2, 25, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lsgan_generator_loss, (scores,))
    assert torch.autograd.gradcheck(lsgan_discriminator_loss, (real, scores))
    assert float(lsgan_generator_loss(torch.zeros(0, 25))) == 0.0


def test_with_the_discriminator_scores():
    disc = PoseShapeDiscriminator(pose_hidden=32)
    sampler = RealPoseSampler(0.3 * torch.randn(50, 24, 3), torch.randn(50, 10))
    real = sampler.sample(8, generator=torch.Generator().manual_seed(0))
    fake_rot = axis_angle_to_rotmat(0.3 * torch.randn(8, 23, 3)).requires_grad_()
    fake_betas = torch.randn(8, 10)
    gen = lsgan_generator_loss(disc(fake_rot, fake_betas))
    gen.backward()
    assert fake_rot.grad is not None and bool(torch.isfinite(fake_rot.grad).all())
    d_loss = lsgan_discriminator_loss(
        disc(real.rotmats, real.betas), disc(fake_rot.detach(), fake_betas)
    )
    assert d_loss.ndim == 0 and torch.isfinite(d_loss)


def test_bad_scores():
    with pytest.raises(ShapeError, match="fake_scores"):
        lsgan_generator_loss(torch.zeros(4))
    with pytest.raises(ShapeError, match="fake_scores"):
        lsgan_discriminator_loss(torch.zeros(4, 25), torch.zeros(4, 24))
