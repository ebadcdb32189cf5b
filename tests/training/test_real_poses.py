"""RealPoseSampler: the real-sample pool of the adversarial prior."""

import math

import numpy as np
import pytest
import torch

from kornia_tpose.core.check import ShapeError, ValueCheckError
from kornia_tpose.geometry.rotations import axis_angle_to_rotmat, rotmat_to_rot6d
from kornia_tpose.training.prior.real_poses import RealPoseSampler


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


def test_real_pose_pools_with_bad_values_are_refused():
    # a NaN shape in the pool was drawn as it was; a zero 6D pose became a zero matrix
    betas = torch.zeros(10, 10)
    betas[4, 2] = math.nan
    with pytest.raises(ValueCheckError, match=r"^betas: expected finite values, got 1 NaN"):
        RealPoseSampler(torch.zeros(10, 72), betas)
    g = torch.Generator().manual_seed(0)
    pool = rotmat_to_rot6d(axis_angle_to_rotmat(torch.randn(10, 24, 3, generator=g)))
    pool[:, 7] = 0.0
    sampler = RealPoseSampler(pool, pose_type="rot6d")
    with pytest.raises(ValueCheckError, match=r"pose_type='rot6d'\): expected two linearly "
                       r"independent 3-vectors per rotation, got 4 of 92 zero or parallel"):
        sampler.sample(4, generator=torch.Generator().manual_seed(0))


def test_sampler_says_whether_it_has_shapes():
    pose = torch.zeros(6, 72)
    with_shapes = RealPoseSampler(pose, torch.randn(6, 10))
    without = RealPoseSampler(pose)
    assert with_shapes.has_betas and with_shapes.sample(2).betas is not None
    assert not without.has_betas and without.sample(2).betas is None


@pytest.mark.parametrize("pose_type, pose", [
    ("axis_angle", torch.zeros(5, 69)),      # SMPL's body_pose
    ("axis_angle", torch.zeros(5, 23, 3)),
    ("rot6d", torch.zeros(5, 23, 6)),
])
def test_a_pool_without_the_root_gets_the_hint(pose_type, pose):
    # a (M, 69) pool was refused with no word of has_root=False, num_joints=23
    with pytest.raises(ShapeError, match=r"got \(5, .*\); it holds 23 rotations per pose: "
                       r"for a pool without the global orientation \(such as SMPL's "
                       r"body_pose\) pass has_root=False, num_joints=23$"):
        RealPoseSampler(pose, pose_type=pose_type)
    if pose_type == "axis_angle":  # the hint works
        assert RealPoseSampler(pose, has_root=False, num_joints=23).num_joints == 23
    # a pool of another size altogether gets no such hint
    with pytest.raises(ShapeError, match=r"got \(5, 70\)$"):
        RealPoseSampler(torch.zeros(5, 70))
