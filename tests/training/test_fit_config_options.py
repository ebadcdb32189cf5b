"""FitConfig checks the fields it shares with TexturePoseConfig (training.loss_options)."""

import math

import pytest
import torch

from kornia_tpose.losses.composite import LossWeights, TexturePoseLoss
from kornia_tpose.training.fitting.fit import FitConfig, fit_frames
from kornia_tpose.training.loss_options import SHARED_FIELDS, check_loss_options, default_weights


def test_weights_given_as_a_mapping_mean_what_they_mean_to_the_loss():
    config = FitConfig(weights={"texture": 1.0})
    assert isinstance(config.weights, LossWeights)
    assert config.weights.as_dict() == TexturePoseLoss({"texture": 1.0}).weights
    assert config.weights.keypoints == 0.0 and config.weights.texture == 1.0


def test_a_mapping_of_weights_fits(synthetic_body_and_layout):
    body = synthetic_body_and_layout[0]
    g = torch.Generator().manual_seed(0)
    result = fit_frames(body, torch.rand(2, 3, 8, 8, generator=g),
                        torch.rand(2, 24, 2, generator=g) * 2 - 1, torch.ones(2, 24),
                        torch.tensor([0, 0]), list(range(24)),
                        config=FitConfig(steps=1, weights={"keypoints": 1.0, "shape": 0.5}))
    assert set(result.history) == {"keypoints", "shape", "total"}


@pytest.mark.parametrize(("weights", "error", "message"), [
    ([("texture", 1.0)], TypeError,
     "FitConfig.weights: expected a LossWeights or a mapping of term names to weights, got list"),
    ("texture", TypeError, "FitConfig.weights: expected a LossWeights or a mapping"),
    ({"textures": 1.0}, ValueError, r"FitConfig.weights: unknown loss terms \['textures'\]"),
    ({"texture": -1.0}, ValueError,
     r"FitConfig.weights\['texture'\]: expected a finite weight >= 0, got -1.0"),
    ({"texture": "1"}, TypeError, r"FitConfig.weights\['texture'\]: expected a number, got str"),
    ({"smpl": 1.0}, ValueError, "FitConfig.weights: the fitting has no SMPL-parameter"),
    (LossWeights(vertices=1.0), ValueError, "FitConfig.weights: the fitting has no SMPL"),
])
def test_bad_weights_are_refused_at_construction(weights, error, message):
    with pytest.raises(error, match=message):
        FitConfig(weights=weights)


@pytest.mark.parametrize(("field", "value", "error", "message"), [
    ("texture_blur", -1.0, ValueError,
     r"FitConfig.texture_blur: expected a finite number >= 0 \(pixels\), got -1.0"),
    ("texture_blur", math.nan, ValueError, "FitConfig.texture_blur: expected a finite number"),
    ("texture_blur", "1", ValueError, "FitConfig.texture_blur: expected a finite number"),
    ("texture_penalty", "l3", ValueError,
     r"FitConfig.texture_penalty: expected one of \['l1', 'l2', 'charbonnier'\], got 'l3'"),
    ("texture_penalty", None, ValueError, "FitConfig.texture_penalty: expected one of"),
    ("lr", -0.1, ValueError,
     r"FitConfig.lr: expected a finite number >= 0 \(a learning rate\), got -0.1"),
    ("lr", math.inf, ValueError, "FitConfig.lr: expected a finite number >= 0"),
    ("lr", "0.03", ValueError, "FitConfig.lr: expected a finite number >= 0"),
    ("discriminator_lr", math.nan, ValueError, "FitConfig.discriminator_lr: expected a finite"),
    ("photometric", "yes", TypeError, "FitConfig.photometric: expected a bool, got 'yes'"),
    ("depth_search", 1, TypeError, "FitConfig.depth_search: expected a bool, got 1"),
])
def test_bad_shared_fields_are_refused_at_construction(field, value, error, message):
    with pytest.raises(error, match=message):
        FitConfig(**{field: value})


def test_edge_values_pass_the_checks_and_a_zero_learning_rate_is_one():
    config = FitConfig(lr=0.0, discriminator_lr=0, texture_blur=0, texture_penalty="charbonnier",
                       photometric=True, texture_start=3, silhouette_points=0,
                       weights={"keypoints": 2.0})
    assert config.lr == 0.0 and config.texture_penalty == "charbonnier"
    assert config.weights == LossWeights.from_mapping({"keypoints": 2.0})


def test_the_default_weights_are_the_fitting_defaults_and_fresh_each_time():
    first, second = FitConfig(), FitConfig()
    assert first.weights == default_weights("fitting") == LossWeights(keypoints=1.0,
                                                                      betas_norm=1e-3)
    first.weights.texture = 1.0
    assert second.weights.texture == 0.0
    assert default_weights("training") == LossWeights(
        keypoints=1.0, texture=1.0, shape=0.1, adversarial=0.01, smpl=1.0, joints3d=1.0)
    with pytest.raises(ValueError, match="consumer: expected one of"):
        default_weights("demo")


def test_the_checker_names_a_config_that_lacks_a_shared_field():
    class Partial:
        weights = LossWeights()

    with pytest.raises(TypeError, match=r"Partial: expected a config with the fields .* "
                                        r"got one without \['lr'"):
        check_loss_options(Partial(), "Partial")
    assert set(SHARED_FIELDS) <= {f for f in FitConfig.__dataclass_fields__}
