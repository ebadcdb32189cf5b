"""KeypointRegressor names its bad inputs instead of failing deep inside torch."""

from __future__ import annotations

import math
import re

import pytest
import torch
from torch import nn

from kornia_tpose.core.check import ShapeError, ValueCheckError, value_checks
from kornia_tpose.models import KeypointRegressor, SmallConvBackbone


class _WrongWidth(nn.Module):
    """A backbone that says 16 features and returns 5."""

    feature_dim = 16

    def __init__(self) -> None:
        super().__init__()
        self.linear = nn.Linear(3, 5)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        return self.linear(images.mean((2, 3)))


def _net(backbone: nn.Module | None = None) -> KeypointRegressor:
    torch.manual_seed(0)
    return KeypointRegressor(4, embed_dim=8, hidden=16, image_backbone=backbone)


def test_images_of_another_batch_are_named():
    # was: RuntimeError "Sizes of tensors must match" from torch.cat
    net = _net(SmallConvBackbone(width=4, depth=2, feature_dim=8))
    with pytest.raises(ShapeError, match=re.escape(
            "images: expected shape (B=2, C, H, W), got (3, 3, 32, 32)")):
        net(torch.zeros(2, 4, 2), torch.ones(2, 4), torch.rand(3, 3, 32, 32))
    with pytest.raises(TypeError, match="images: expected a floating-point tensor"):
        net(torch.zeros(2, 4, 2), torch.ones(2, 4), torch.zeros(2, 3, 32, 32, dtype=torch.uint8))
    with pytest.raises(TypeError, match=r"^images: expected dtype torch.float32"):
        net(torch.zeros(2, 4, 2), torch.ones(2, 4), torch.rand(2, 3, 32, 32).double())
    assert net(torch.zeros(2, 4, 2), torch.ones(2, 4), torch.rand(2, 3, 32, 32)).betas.shape \
        == (2, 10)


def test_a_backbone_of_the_wrong_width_is_named():
    # was: "features: expected shape (B, 24), got (2, 13)": the head's width, not the
    # backbone's
    net = _net(_WrongWidth())
    with pytest.raises(ShapeError, match=re.escape(
            "image_backbone: expected features of shape (B=2, 16) (its feature_dim) for "
            "images of shape (2, 3, 32, 32), got (2, 5)")):
        net(torch.zeros(2, 4, 2), torch.ones(2, 4), torch.rand(2, 3, 32, 32))

    class _Dict(_WrongWidth):
        def forward(self, images):
            return {"features": super().forward(images)}

    with pytest.raises(ShapeError, match=r"^image_backbone: expected features .* got dict"):
        _net(_Dict())(torch.zeros(2, 4, 2), torch.ones(2, 4), torch.rand(2, 3, 32, 32))


def test_confidence_on_another_device_is_named():
    # was: RuntimeError "Tensor on device meta is not on the expected device cpu!"
    with pytest.raises(TypeError, match=r"^confidence: expected a tensor on cpu .* got one "
                       r"on meta"):
        _net()(torch.zeros(2, 4, 2), torch.ones(2, 4, device="meta"))


@pytest.mark.parametrize("bad", [-1.0, -1e-3, math.nan, math.inf])
def test_negative_or_non_finite_confidences_are_refused(bad):
    # a negative confidence counted as missing, yet reached the network as an input
    net = _net().eval()
    confidence = torch.ones(2, 4)
    confidence[1, 3] = bad
    with pytest.raises(ValueCheckError, match=r"^confidence: expected (values in \[0.0, "
                       r"inf\]|finite values)"):
        net(torch.zeros(2, 4, 2), confidence)
    with value_checks(False):  # a value check: off with the others
        net(torch.zeros(2, 4, 2), confidence)


def test_valid_confidences_pass():
    net = _net().eval()
    confidence = torch.tensor([[0.0, 0.5, 1.0, 2.0], [1.0, 1.0, 0.0, 0.0]])
    assert net(torch.randn(2, 4, 2), confidence).rot6d.shape == (2, 24, 6)


def test_mean_parameters_name_a_bad_layout():
    from kornia_tpose.models import MeanParameters

    with pytest.raises(ValueError, match=r"^rot6d_layout: expected one of"):
        MeanParameters.default().pose("rot6d", "rows")
    with pytest.raises(ValueError, match=r"^rot6d_layout: expected one of"):
        MeanParameters.default().vector("rot6d", "rows")
