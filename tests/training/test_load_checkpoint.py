"""Loading a TexturePoseModule checkpoint: to go on training, or the regressor alone.

``load_from_checkpoint`` rebuilds the training module, so it needs what the training
had (mapper with a texture weight, discriminator with the adversarial prior) and says
so by name; ``load_for_inference`` needs only the regressor's architecture and the body;
a partial ``config`` override is merged into the saved configuration.
"""

from dataclasses import asdict

import pytest
import torch

pl = pytest.importorskip("pytorch_lightning")

from kornia_tpose.losses.composite import LossWeights  # noqa: E402
from kornia_tpose.models import (  # noqa: E402
    KeypointRegressor,
    PoseRegressor,
    PoseShapeDiscriminator,
    SmallConvBackbone,
)
from kornia_tpose.texture import TextureMapper  # noqa: E402
from kornia_tpose.training.data.dataset import SampleListDataset, collate_samples  # noqa: E402
from kornia_tpose.training.data.loader import ResumableDataLoader  # noqa: E402
from kornia_tpose.training.data.sampler import GroupBatchSampler  # noqa: E402
from kornia_tpose.training.lightning.module import (  # noqa: E402
    TexturePoseConfig,
    TexturePoseModule,
)
from kornia_tpose.training.prior.real_poses import RealPoseSampler  # noqa: E402
from kornia_tpose.training.synthetic.motion import random_poses  # noqa: E402

# not the defaults, so that a config that lost them can be told apart
CONFIG = TexturePoseConfig(
    weights=LossWeights(keypoints=1.0, texture=0.5, shape=0.2, adversarial=0.01),
    lr=1e-3, discriminator_lr=3e-4, texture_penalty="l2", pairs="consecutive")


def _regressor(seed):
    torch.manual_seed(seed)
    return PoseRegressor(SmallConvBackbone(width=4, depth=2, feature_dim=16), hidden=32)


def _extras(obj):
    return dict(mapper=TextureMapper.from_obj(obj, 16),
                discriminator=PoseShapeDiscriminator(pose_hidden=16),
                real_poses=RealPoseSampler(random_poses(32, torch.Generator().manual_seed(0))))


@pytest.fixture(scope="module")
def trained(tiny_benchmark, synthetic_body_and_layout, synthetic_paths, tmp_path_factory):
    """A module trained for 2 batches with the adversarial prior, and its checkpoint."""
    body, _ = synthetic_body_and_layout
    train = SampleListDataset(tiny_benchmark.samples(tiny_benchmark.indices("train"),
                                                     labels="keypoints"))
    loader = ResumableDataLoader(train, GroupBatchSampler(train.groups, train.frames,
                                                          frames_per_group=2, seed=4),
                                 collate_fn=collate_samples)
    module = TexturePoseModule(_regressor(0), body, config=CONFIG, **_extras(synthetic_paths.obj))
    root = tmp_path_factory.mktemp("trained")
    trainer = pl.Trainer(max_steps=module.trainer_steps(2), default_root_dir=root,
                         accelerator="cpu", logger=False, enable_progress_bar=False,
                         enable_model_summary=False, enable_checkpointing=False)
    trainer.fit(module, loader)
    path = root / "model.ckpt"
    trainer.save_checkpoint(path)
    batch = collate_samples(tiny_benchmark.samples(tiny_benchmark.indices("test"),
                                                   labels="3d"))
    return module.eval(), path, batch


def test_a_checkpoint_with_a_discriminator_needs_one_and_says_so(
        trained, synthetic_body_and_layout, synthetic_paths):
    body, _ = synthetic_body_and_layout
    module, path, _ = trained
    extras = _extras(synthetic_paths.obj)
    with pytest.raises(TypeError, match=r"^discriminator: the checkpoint holds a "
                                        r"discriminator's weights .*real_poses=.*"
                                        r"load_for_inference"):
        TexturePoseModule.load_from_checkpoint(path, regressor=_regressor(1), body=body,
                                               mapper=extras["mapper"])
    loaded = TexturePoseModule.load_from_checkpoint(path, regressor=_regressor(1), body=body,
                                                    **extras)
    for name, value in module.discriminator.state_dict().items():
        torch.testing.assert_close(loaded.discriminator.state_dict()[name], value,
                                   rtol=0, atol=0)
    # strict=False: the user's choice to leave the discriminator out
    lean = TexturePoseModule.load_from_checkpoint(path, regressor=_regressor(1), body=body,
                                                  mapper=extras["mapper"], strict=False)
    assert lean.discriminator is None


def test_a_checkpoint_without_a_discriminator_refuses_one(
        trained, synthetic_body_and_layout, synthetic_paths, tmp_path):
    body, _ = synthetic_body_and_layout
    _, path, _ = trained
    saved = torch.load(path, weights_only=True)
    saved["state_dict"] = {k: v for k, v in saved["state_dict"].items()
                           if not k.startswith("discriminator.")}
    torch.save(saved, tmp_path / "plain.ckpt")
    with pytest.raises(ValueError, match=r"^discriminator: one was given .* holds no "
                                         r"discriminator weights"):
        TexturePoseModule.load_from_checkpoint(tmp_path / "plain.ckpt", regressor=_regressor(1),
                                               body=body, **_extras(synthetic_paths.obj))


def test_the_texture_weight_needs_the_mapper_and_says_how_to_do_without(
        trained, synthetic_body_and_layout, synthetic_paths):
    body, _ = synthetic_body_and_layout
    _, path, _ = trained
    extras = _extras(synthetic_paths.obj)
    del extras["mapper"]
    with pytest.raises(TypeError, match=r"^mapper: required: the checkpoint's config has "
                                        r"weights.texture = 0.5 > 0.*load_for_inference"):
        TexturePoseModule.load_from_checkpoint(path, regressor=_regressor(1), body=body,
                                               **extras)
    # switching the term off is a partial override: the rest of the config stays
    loaded = TexturePoseModule.load_from_checkpoint(
        path, regressor=_regressor(1), body=body, config={"weights": {"texture": 0.0}},
        **extras)
    assert loaded.mapper is None and loaded.config.weights.texture == 0.0


def test_a_partial_config_is_merged_into_the_saved_one(
        trained, synthetic_body_and_layout, synthetic_paths):
    body, _ = synthetic_body_and_layout
    _, path, _ = trained
    loaded = TexturePoseModule.load_from_checkpoint(
        path, regressor=_regressor(1), body=body, config={"weights": {"shape": 0.7},
                                                          "lr": 5e-4},
        **_extras(synthetic_paths.obj))
    want = asdict(CONFIG)
    want["weights"]["shape"] = 0.7
    want["lr"] = 5e-4
    assert asdict(loaded.config) == want
    assert loaded.config.texture_penalty == "l2" and loaded.config.pairs == "consecutive"
    assert loaded.config.discriminator_lr == 3e-4
    # a TexturePoseConfig replaces the saved one whole
    whole = TexturePoseModule.load_from_checkpoint(
        path, regressor=_regressor(1), body=body, config=TexturePoseConfig(),
        **_extras(synthetic_paths.obj))
    assert whole.config == TexturePoseConfig()
    with pytest.raises(ValueError, match=r"^config: unknown TexturePoseConfig fields "
                                         r"\['learning_rate'\]"):
        TexturePoseModule.load_from_checkpoint(path, regressor=_regressor(1), body=body,
                                               config={"learning_rate": 1.0},
                                               **_extras(synthetic_paths.obj))


def test_load_for_inference_needs_only_the_regressor_and_the_body(
        trained, synthetic_body_and_layout, tmp_path):
    body, _ = synthetic_body_and_layout
    module, path, batch = trained
    loaded = TexturePoseModule.load_for_inference(path, regressor=_regressor(1), body=body)
    assert not loaded.training and loaded.mapper is None and loaded.discriminator is None
    assert loaded.config == module.config
    with torch.no_grad():
        want, got = module.predict(batch), loaded.predict(batch)
    for name in ("rot6d", "betas", "camera"):
        torch.testing.assert_close(getattr(got, name), getattr(want, name), rtol=0, atol=0)
    # it validates (no mapper needed) with the trained module's scores
    trainer = pl.Trainer(accelerator="cpu", logger=False, enable_progress_bar=False,
                         enable_model_summary=False)
    val = torch.utils.data.DataLoader([batch], batch_size=None)
    assert trainer.validate(loaded, val, verbose=False) == trainer.validate(
        module, val, verbose=False)
    # but does not train
    with pytest.raises(RuntimeError, match=r"load_for_inference.*cannot be trained"):
        pl.Trainer(accelerator="cpu", logger=False, max_steps=1, enable_progress_bar=False,
                   enable_model_summary=False, default_root_dir=tmp_path).fit(loaded, val)
    with pytest.raises(ValueError, match=r"^regressor: its parameters do not match the "
                                         r"checkpoint's regressor.*make_regressor"):
        TexturePoseModule.load_for_inference(path, regressor=KeypointRegressor(24), body=body)
    with pytest.raises(FileNotFoundError, match=r"^checkpoint_path: .* does not exist"):
        TexturePoseModule.load_for_inference(tmp_path / "none.ckpt", regressor=_regressor(1),
                                             body=body)


def test_resuming_a_module_without_the_discriminator_says_so(
        trained, synthetic_body_and_layout, synthetic_paths, tiny_benchmark, tmp_path):
    body, _ = synthetic_body_and_layout
    _, path, _ = trained
    train = SampleListDataset(tiny_benchmark.samples(tiny_benchmark.indices("train"),
                                                     labels="keypoints"))
    loader = ResumableDataLoader(train, GroupBatchSampler(train.groups, train.frames,
                                                          frames_per_group=2, seed=4),
                                 collate_fn=collate_samples)
    module = TexturePoseModule(_regressor(1), body, mapper=TextureMapper.from_obj(
        synthetic_paths.obj, 16), config=CONFIG)
    trainer = pl.Trainer(max_steps=8, default_root_dir=tmp_path, accelerator="cpu",
                         logger=False, enable_progress_bar=False, enable_model_summary=False,
                         enable_checkpointing=False)
    with pytest.raises(TypeError, match=r"^discriminator: the checkpoint holds a "
                                        r"discriminator's weights .* the module resumed "
                                        r"has none"):
        trainer.fit(module, loader, ckpt_path=path)
