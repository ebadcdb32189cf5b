import importlib.util

import pytest
import torch

from kornia_tpose.core.check import ShapeError
from kornia_tpose.models import SmallConvBackbone, resnet50_backbone
from tests.conftest import DEVICES


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("device", DEVICES)
def test_small_backbone_shapes(dtype, device):
    net = SmallConvBackbone(width=4, depth=3, feature_dim=10).to(device, dtype)
    for size in [(32, 32), (48, 40)]:
        out = net(torch.rand(2, 3, *size, device=device, dtype=dtype))
        assert out.shape == (2, 10) and out.dtype == dtype
    assert net.feature_dim == 10


def test_small_backbone_batch_independence():
    torch.manual_seed(0)
    net = SmallConvBackbone(width=4, depth=2, feature_dim=6).eval()
    x = torch.rand(3, 3, 16, 16)
    torch.testing.assert_close(net(x)[1:2], net(x[1:2]))


def test_small_backbone_gradients():
    net = SmallConvBackbone(width=4, depth=2, feature_dim=6)
    net(torch.rand(2, 3, 16, 16)).square().sum().backward()
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in net.parameters())


def test_small_backbone_bad_input():
    net = SmallConvBackbone(in_channels=3, width=4, depth=2)
    with pytest.raises(ShapeError, match="images"):
        net(torch.rand(2, 1, 16, 16))
    with pytest.raises(ValueError, match="width"):
        SmallConvBackbone(width=0)


@pytest.mark.skipif(importlib.util.find_spec("torchvision") is not None, reason="torchvision")
def test_resnet50_without_torchvision_raises_clearly():
    with pytest.raises(ImportError, match="torchvision"):
        resnet50_backbone()


@pytest.mark.skipif(importlib.util.find_spec("torchvision") is None, reason="no torchvision")
def test_resnet50_features():
    net = resnet50_backbone().eval()
    assert net(torch.rand(1, 3, 64, 64)).shape == (1, 2048)
