"""SPIN's camera-scale term against its definition, and as a composite term."""

import math

import pytest
import torch

from kornia_tpose.core.check import ValueCheckError
from kornia_tpose.losses import CameraScaleLoss, LossInputs, TexturePoseLoss, camera_scale_loss


def test_camera_scale_loss_is_spins_term(dtype):
    scale = torch.tensor([-0.3, 0.0, 0.05, 0.9, 2.0], dtype=dtype, requires_grad=True)
    loss = camera_scale_loss(scale)
    # SPIN (train/trainer.py): ((torch.exp(-pred_camera[:, 0] * 10)) ** 2).mean()
    expected = sum(math.exp(-10 * s) ** 2 for s in scale.tolist()) / 5
    assert loss.item() == pytest.approx(expected, rel=1e-6)
    loss.backward()
    # d/ds exp(-20 s) / B = -20 exp(-20 s) / B: pushes s up, harder the lower it is
    grads = [-20 * math.exp(-20 * s) / 5 for s in scale.tolist()]
    torch.testing.assert_close(scale.grad, torch.tensor(grads, dtype=dtype))
    assert float(camera_scale_loss(torch.tensor([0.9]))) < 1e-7  # the mean camera: ~0


def test_camera_scale_loss_sharpness_and_errors():
    s = torch.tensor([0.1, 0.2])
    assert float(camera_scale_loss(s, sharpness=5.0)) == pytest.approx(
        (math.exp(-1.0) + math.exp(-2.0)) / 2, rel=1e-6)
    assert float(camera_scale_loss(torch.zeros(0))) == 0.0
    for sharpness in (0, -1.0, math.inf, math.nan):
        with pytest.raises(ValueError, match="sharpness: expected a finite positive number"):
            CameraScaleLoss(sharpness=sharpness)
    for value in (math.nan, math.inf, -math.inf):  # a NaN loss would hide which input
        with pytest.raises(ValueCheckError, match=r"^scale: expected finite values"):
            camera_scale_loss(torch.tensor([0.9, value]))
    with pytest.raises(ValueError, match="scale"):
        camera_scale_loss(torch.zeros(2, 3))
    with pytest.raises(TypeError, match="scale"):
        camera_scale_loss(torch.zeros(2, dtype=torch.long))


def test_camera_scale_is_a_composite_term():
    s = torch.tensor([0.0, 0.5])
    out = TexturePoseLoss({"camera_scale": 2.0})(LossInputs(camera_scale=s))
    torch.testing.assert_close(out.terms["camera_scale"], camera_scale_loss(s))
    torch.testing.assert_close(out.total, 2 * camera_scale_loss(s))
    assert TexturePoseLoss({"camera_scale": 2.0})(LossInputs()).terms == {}
