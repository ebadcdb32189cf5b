import math

import pytest
import torch
from torch import nn

from kornia_tpose.core.check import ShapeError
from kornia_tpose.geometry.rotations import axis_angle_to_rotmat, rotmat_to_rot6d
from kornia_tpose.models import IEFHead, MeanParameters, PoseRegressor, SmallConvBackbone
from tests.conftest import DEVICES


class FlatBackbone(nn.Module):
    """Any module returning (B, D) features: here a flatten + linear."""

    def __init__(self, d=16):
        super().__init__()
        self.lin = nn.Linear(3 * 8 * 8, d)

    def forward(self, x):
        return self.lin(x.flatten(1))


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("device", DEVICES)
def test_shapes(dtype, device):
    model = PoseRegressor(FlatBackbone(), feature_dim=16, hidden=32).to(device, dtype)
    out = model(torch.rand(5, 3, 8, 8, device=device, dtype=dtype))
    assert out.rot6d.shape == (5, 24, 6)
    assert out.rotmats.shape == (5, 24, 3, 3)
    assert out.betas.shape == (5, 10)
    assert out.camera.shape == (5, 3)
    assert len(out.iterations) == 3
    assert all(p.shape == (5, 24 * 6 + 10 + 3) for p in out.iterations)
    assert out.rot6d.dtype == dtype and out.rot6d.device.type == device


def test_mean_parameter_init_exact_with_zero_gain():
    head = IEFHead(16, hidden=32, init_gain=0.0).eval()
    out = head(torch.randn(4, 16))
    mean = MeanParameters.default()
    assert torch.equal(out.betas, torch.zeros(4, 10))
    assert torch.equal(out.camera, torch.tensor([[0.9, 0.0, 0.0]]).expand(4, 3))
    torch.testing.assert_close(out.rotmats, mean.rotmats.expand(4, -1, -1, -1))


def test_default_init_stays_near_mean():
    torch.manual_seed(0)
    head = IEFHead(16, hidden=32).eval()
    out = head(torch.randn(4, 16))
    # Xavier gain 0.01 on the output layers: three small steps from the mean.
    assert (out.camera - torch.tensor([0.9, 0.0, 0.0])).abs().max() < 0.05
    assert out.betas.abs().max() < 0.05


def test_convention_mean_root_is_pi_about_x():
    mean = MeanParameters.default()
    expected = axis_angle_to_rotmat(torch.tensor([math.pi, 0.0, 0.0]))
    torch.testing.assert_close(mean.rotmats[0], expected, atol=1e-6, rtol=0)
    torch.testing.assert_close(mean.rotmats[1:], torch.eye(3).expand(23, 3, 3))


def test_convention_rot6d_interleaved_layout():
    head = IEFHead(8, hidden=16, init_gain=0.0).eval()
    out = head(torch.zeros(1, 8))
    # interleaved: (R00, R01, R10, R11, R20, R21) = R[:, :2] flattened row-major
    root = out.rot6d[0, 0]
    assert torch.equal(root, torch.tensor([1.0, 0.0, 0.0, -1.0, 0.0, 0.0]))
    torch.testing.assert_close(out.rotmats[..., :, :2].flatten(-2), out.rot6d)


def test_ief_matches_manual_loop_with_shared_weights():
    torch.manual_seed(1)
    head = IEFHead(12, hidden=24, iterations=3).eval()
    feats = torch.randn(3, 12)
    out = head(feats)
    params = head.init_params.expand(3, -1)
    manual = []
    for _ in range(3):
        h = head.fc(torch.cat([feats, params], 1))
        params = params + torch.cat([head.dec_pose(h), head.dec_betas(h), head.dec_camera(h)], 1)
        manual.append(params)
    for a, b in zip(out.iterations, manual):
        torch.testing.assert_close(a, b)
    # the iterations change the estimate (feedback is applied, not a single pass)
    assert not torch.allclose(out.iterations[0], out.iterations[2])
    # shared weights: the parameter count does not depend on the number of iterations
    n3 = sum(p.numel() for p in head.parameters())
    n5 = sum(p.numel() for p in IEFHead(12, hidden=24, iterations=5).parameters())
    assert n3 == n5


def test_custom_mean_parameters():
    rot = axis_angle_to_rotmat(torch.randn(24, 3) * 0.3)
    mean = MeanParameters(rot, torch.arange(10.0) / 10, torch.tensor([0.5, 0.1, -0.2]))
    head = IEFHead(4, hidden=8, init_gain=0.0, mean=mean).eval()
    out = head(torch.randn(2, 4))
    torch.testing.assert_close(out.rotmats[0], rot, atol=1e-5, rtol=0)
    torch.testing.assert_close(out.rot6d[1], rotmat_to_rot6d(rot), atol=1e-6, rtol=0)
    torch.testing.assert_close(out.betas[0], mean.betas)
    torch.testing.assert_close(out.camera[1], mean.camera)


def test_gradient_flow_to_every_parameter():
    torch.manual_seed(0)
    model = PoseRegressor(SmallConvBackbone(width=4, depth=2, feature_dim=8), hidden=16)
    out = model(torch.rand(2, 3, 16, 16))
    (out.rotmats.square().sum() + out.betas.square().sum() + out.camera.sum()).backward()
    for name, p in model.named_parameters():
        assert p.grad is not None and torch.isfinite(p.grad).all(), name
        assert p.grad.abs().sum() > 0, name


def test_gradcheck_head_float64():
    torch.manual_seed(0)
    head = IEFHead(3, num_joints=2, num_betas=1, hidden=4, dropout=0.0).double()
    feats = torch.randn(2, 3, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda f: head(f).rotmats, (feats,))


def test_bad_input():
    model = PoseRegressor(FlatBackbone(), feature_dim=16, hidden=8)
    with pytest.raises(ShapeError, match="images"):
        model(torch.rand(3, 8, 8))
    with pytest.raises(TypeError, match="images"):
        model(torch.zeros(1, 3, 8, 8, dtype=torch.int64))
    with pytest.raises(ValueError, match=r"backbone: expected features of shape \(B=1, 17\) "
                       r"\(its feature_dim\) for images of shape \(1, 3, 8, 8\), got \(1, 16\)"):
        PoseRegressor(FlatBackbone(16), feature_dim=17, hidden=8)(torch.rand(1, 3, 8, 8))

    class Pooled(nn.Module):  # a backbone that pools the batch away
        def forward(self, images):
            return images.flatten(1)[:, :16].mean(0, keepdim=True)

    # a backbone giving another batch was given to the head, which named "features"
    with pytest.raises(ValueError, match=r"backbone: expected features of shape \(B=3, 16\)"
                       r".*got \(1, 16\)"):
        PoseRegressor(Pooled(), feature_dim=16, hidden=8)(torch.rand(3, 3, 8, 8))
    with pytest.raises(ValueError, match="feature_dim"):
        PoseRegressor(FlatBackbone())
    with pytest.raises(ShapeError, match="features"):
        IEFHead(16, hidden=8)(torch.rand(2, 15))
    with pytest.raises(ShapeError, match="mean.rotmats"):
        IEFHead(16, num_joints=10, mean=MeanParameters.default())
    with pytest.raises(ValueError, match="iterations"):
        IEFHead(16, iterations=0)


def test_backbone_returning_a_map_is_rejected():
    model = PoseRegressor(nn.Identity(), feature_dim=3, hidden=8)
    with pytest.raises(ValueError, match="backbone: expected features of shape"):
        model(torch.rand(1, 3, 4, 4))
