import numpy as np
import pytest
import torch

from kornia_tpose.core.check import ShapeError
from kornia_tpose.geometry.rotations import axis_angle_to_rotmat
from kornia_tpose.losses import (
    LSGANDiscriminatorLoss,
    LSGANGeneratorLoss,
    RealPoseSampler,
    lsgan_discriminator_loss,
    lsgan_generator_loss,
)
from kornia_tpose.models.discriminator import PoseShapeDiscriminator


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


@pytest.mark.parametrize("pose_type", ["axis_angle", "rotmat", "rot6d"])
def test_sampler_drops_root_and_converts(pose_type):
    aa = 0.5 * torch.randn(30, 24, 3, dtype=torch.float64)
    rot = axis_angle_to_rotmat(aa)
    pose = {"axis_angle": aa.reshape(30, 72), "rotmat": rot,
            "rot6d": rot[..., :2].reshape(30, 24, 6)}[pose_type]
    sampler = RealPoseSampler(pose, pose_type=pose_type)
    assert len(sampler) == 30 and sampler.num_joints == 23
    gen = torch.Generator().manual_seed(3)
    out = sampler.sample(5, generator=gen, dtype=torch.float64)
    index = torch.randint(30, (5,), generator=torch.Generator().manual_seed(3))
    torch.testing.assert_close(out.rotmats, rot[index, 1:])
    assert out.betas is None


def test_sampler_sources_agree(tmp_path):
    pose = 0.4 * torch.randn(12, 72)
    betas = torch.randn(12, 10)
    np.savez(tmp_path / "mosh.npz", pose=pose.numpy(), shape=betas.numpy())
    torch.save({"pose": pose, "betas": betas}, tmp_path / "poses.pt")
    dataset = [{"pose": pose[k].numpy(), "betas": betas[k]} for k in range(12)]
    samplers = [
        RealPoseSampler(pose, betas),
        RealPoseSampler.from_file(tmp_path / "mosh.npz", betas_key="shape"),
        RealPoseSampler.from_file(tmp_path / "poses.pt"),
        RealPoseSampler.from_dataset(dataset),
    ]
    draws = [s.sample(6, generator=torch.Generator().manual_seed(9)) for s in samplers]
    for d in draws[1:]:
        torch.testing.assert_close(d.rotmats, draws[0].rotmats)
        torch.testing.assert_close(d.betas, draws[0].betas)
    with pytest.raises(KeyError, match="betas"):
        RealPoseSampler.from_file(tmp_path / "mosh.npz")
    with pytest.raises(ValueError, match="path"):
        RealPoseSampler.from_file(tmp_path / "poses.txt")


def test_sampler_bad_input():
    with pytest.raises(ShapeError, match="pose"):
        RealPoseSampler(torch.zeros(5, 70))
    with pytest.raises(ValueError, match="pose"):
        RealPoseSampler(torch.zeros(0, 72))
    with pytest.raises(ShapeError, match="betas"):
        RealPoseSampler(torch.zeros(5, 72), torch.zeros(4, 10))
    with pytest.raises(ValueError, match="pose_type"):
        RealPoseSampler(torch.zeros(5, 72), pose_type="quaternion")
