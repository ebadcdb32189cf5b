"""The networks name the input whose dtype or device differs from their parameters'
(instead of failing inside a convolution or a matrix product), and accept what
``torch.autocast`` does."""

import re

import pytest
import torch

from kornia_tpose.core.check import check_module_input
from kornia_tpose.models import (
    IEFHead,
    KeypointRegressor,
    PoseRegressor,
    PoseShapeDiscriminator,
    SmallConvBackbone,
)


def _expected(name, module, got):
    return re.escape(f"{name}: expected dtype torch.float32 (the {module}'s parameters; "
                     f"convert the input or the model with .to()), got {got}")


def test_every_network_names_the_input_of_another_dtype():
    torch.manual_seed(0)
    backbone = SmallConvBackbone(width=4, depth=2, feature_dim=8)
    images = torch.rand(2, 3, 16, 16, dtype=torch.float64)
    with pytest.raises(TypeError, match=_expected("images", "SmallConvBackbone",
                                                  "torch.float64")):
        PoseRegressor(backbone, hidden=16)(images)
    with pytest.raises(TypeError, match=_expected("features", "IEFHead", "torch.float64")):
        IEFHead(8, hidden=16)(torch.rand(2, 8, dtype=torch.float64))
    discriminator = PoseShapeDiscriminator()
    rotmats = torch.eye(3).expand(2, 23, 3, 3)
    with pytest.raises(TypeError, match=_expected("rotmats", "PoseShapeDiscriminator",
                                                  "torch.float64")):
        discriminator(rotmats.double(), torch.zeros(2, 10))
    with pytest.raises(TypeError, match=_expected("betas", "PoseShapeDiscriminator",
                                                  "torch.float64")):
        discriminator(rotmats, torch.zeros(2, 10, dtype=torch.float64))
    with pytest.raises(TypeError, match=_expected("keypoints", "Sequential", "torch.float64")):
        KeypointRegressor(24, embed_dim=8, hidden=16)(
            torch.rand(2, 24, 2, dtype=torch.float64), torch.ones(2, 24, dtype=torch.float64))
    # the same networks converted run, and give the float32 result in float64
    net = PoseRegressor(backbone, hidden=16).eval()
    expected = net(images.float()).rotmats
    torch.testing.assert_close(net.double()(images).rotmats, expected.double(),
                               rtol=1e-4, atol=1e-5)


def test_autocast_inputs_are_what_mixed_precision_does():
    torch.manual_seed(0)
    net = PoseRegressor(SmallConvBackbone(width=4, depth=2, feature_dim=8), hidden=16).eval()
    images = torch.rand(2, 3, 16, 16)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        out = net(images.bfloat16())
    assert out.rotmats.shape == (2, 24, 3, 3)
    with pytest.raises(TypeError, match="images: expected dtype torch.float32"):
        net(images.bfloat16())  # the same outside autocast


def test_check_module_input_devices_and_modules_without_parameters():
    net = torch.nn.Linear(2, 1).to("meta")
    with pytest.raises(TypeError, match=re.escape(
            "features: expected a tensor on meta (the Linear's parameters; move the input "
            "or the model with .to()), got one on cpu")):
        check_module_input(torch.zeros(1, 2), net, "features")
    check_module_input(torch.zeros(1, 2, dtype=torch.float64), torch.nn.ReLU(), "x")
    with pytest.raises(TypeError, match="^x: expected a torch.Tensor, got list$"):
        check_module_input([0.0], torch.nn.Linear(2, 1), "x")


def test_the_discriminator_says_the_root_is_left_out():
    # passing every joint's rotation (24) where the 23 non-root ones go is the usual slip
    with pytest.raises(ValueError, match=re.escape(
            "rotmats: expected shape (B, 23, 3, 3), the rotations of every joint but the "
            "root (BodyOutput.rotmats[:, 1:]), got (2, 24, 3, 3): the root's too")):
        PoseShapeDiscriminator()(torch.eye(3).expand(2, 24, 3, 3), torch.zeros(2, 10))
