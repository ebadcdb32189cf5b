import pytest
import torch

from kornia_tpose.core.check import ShapeError
from kornia_tpose.geometry.rotations import axis_angle_to_rotmat
from kornia_tpose.models import PoseShapeDiscriminator
from tests.conftest import DEVICES


def _inputs(b=3, dtype=torch.float32, device="cpu", seed=0):
    g = torch.Generator().manual_seed(seed)
    rot = axis_angle_to_rotmat(torch.randn(b, 23, 3, generator=g, dtype=torch.float64))
    betas = torch.randn(b, 10, generator=g, dtype=torch.float64)
    return rot.to(device, dtype), betas.to(device, dtype)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("device", DEVICES)
def test_output_shape(dtype, device):
    disc = PoseShapeDiscriminator(pose_hidden=32).to(device, dtype)
    out = disc(*_inputs(4, dtype, device))
    assert out.shape == (4, 25) and out.dtype == dtype


def test_factorisation_per_joint_scores_are_local():
    torch.manual_seed(0)
    disc = PoseShapeDiscriminator(pose_hidden=32)
    rot, betas = _inputs(2)
    base = disc(rot, betas)
    rot2 = rot.clone()
    rot2[:, 7] = axis_angle_to_rotmat(torch.tensor([0.3, -0.2, 0.9])).expand(2, 3, 3)
    moved = disc(rot2, betas)
    changed = (moved - base).abs() > 0
    # only joint 7's own score and the full-pose score react to joint 7
    assert changed[:, 7].all() and changed[:, 23].all()
    others = [k for k in range(25) if k not in (7, 23)]
    assert not changed[:, others].any()
    # the shape score depends only on the betas
    moved_shape = disc(rot, betas + 0.5)
    diff = (moved_shape - base).abs() > 0
    assert diff[:, 24].all() and not diff[:, :24].any()


def test_shared_joint_layers_with_per_joint_outputs():
    torch.manual_seed(0)
    disc = PoseShapeDiscriminator(pose_hidden=16)
    r = axis_angle_to_rotmat(torch.tensor([0.4, 0.1, -0.3]))
    rot = r.expand(1, 23, 3, 3).contiguous()
    out = disc(rot, torch.zeros(1, 10))
    embed = disc.joint_embed(r.reshape(1, 9))[0]
    expected = disc.joint_weight @ embed + disc.joint_bias
    torch.testing.assert_close(out[0, :23], expected)


def test_gradcheck_float64():
    torch.manual_seed(0)
    disc = PoseShapeDiscriminator(num_joints=2, num_betas=3, joint_width=4, pose_hidden=5).double()
    rot = axis_angle_to_rotmat(torch.randn(2, 2, 3, dtype=torch.float64)).requires_grad_()
    betas = torch.randn(2, 3, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(disc, (rot, betas))


def test_bad_input():
    disc = PoseShapeDiscriminator(pose_hidden=8)
    rot, betas = _inputs(2)
    with pytest.raises(ShapeError, match="rotmats"):
        disc(torch.eye(3).repeat(2, 24, 1, 1), betas)
    with pytest.raises(ShapeError, match="betas"):
        disc(rot, betas[:1])
    with pytest.raises(ShapeError, match="betas"):
        disc(rot, betas[:, :5])
    with pytest.raises(TypeError, match="rotmats"):
        disc(rot.long(), betas)
    with pytest.raises(ValueError, match="num_joints"):
        PoseShapeDiscriminator(num_joints=0)
