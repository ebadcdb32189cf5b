"""TexturePoseModule.load_from_checkpoint rebuilds the config saved as a dict (issue 14)."""

from dataclasses import asdict

import pytest
import torch

pl = pytest.importorskip("pytorch_lightning")

from kornia_tpose.losses.composite import LossWeights  # noqa: E402
from kornia_tpose.models import PoseRegressor, PoseShapeDiscriminator, SmallConvBackbone  # noqa: E402
from kornia_tpose.texture import TextureMapper  # noqa: E402
from kornia_tpose.training.data.dataset import SampleListDataset, collate_samples  # noqa: E402
from kornia_tpose.training.data.sampler import GroupBatchSampler  # noqa: E402
from kornia_tpose.training.lightning.module import TexturePoseConfig, TexturePoseModule  # noqa: E402
from kornia_tpose.training.prior.real_poses import RealPoseSampler  # noqa: E402
from kornia_tpose.training.synthetic.motion import random_poses  # noqa: E402

CONFIG = TexturePoseConfig(
    weights=LossWeights(keypoints=1.0, texture=0.5, shape=0.1, adversarial=0.01, smpl=1.0,
                        joints3d=1.0),
    lr=1e-3, texture_penalty="charbonnier", pairs="consecutive", joints_root=[0],
)


def _parts(obj, seed=0):
    torch.manual_seed(seed)
    regressor = PoseRegressor(SmallConvBackbone(width=4, depth=2, feature_dim=16), hidden=32)
    return dict(regressor=regressor, mapper=TextureMapper.from_obj(obj, 16),
                discriminator=PoseShapeDiscriminator(pose_hidden=16),
                real_poses=RealPoseSampler(random_poses(32, torch.Generator().manual_seed(0))))


def test_config_from_its_dict_is_the_same_config():
    again = TexturePoseConfig(**asdict(CONFIG))
    assert again.weights == CONFIG.weights and isinstance(again.weights, LossWeights)
    assert asdict(again) == asdict(CONFIG)
    with pytest.raises(ValueError, match=r"TexturePoseConfig.weights: unknown loss terms "
                       r"\['bogus'\]"):
        TexturePoseConfig(weights={"bogus": 1.0})
    with pytest.raises(ValueError, match=r"TexturePoseConfig.weights\['texture'\]: expected "
                       r"a finite weight"):
        TexturePoseConfig(weights={"texture": -1.0})


def test_module_accepts_a_config_dict(synthetic_body_and_layout, synthetic_paths):
    body, _ = synthetic_body_and_layout
    module = TexturePoseModule(body=body, config=asdict(CONFIG), **_parts(synthetic_paths.obj))
    assert isinstance(module.config, TexturePoseConfig)
    assert asdict(module.config) == asdict(CONFIG)
    with pytest.raises(ValueError, match=r"^config: unknown TexturePoseConfig fields \['nope'\]"):
        TexturePoseModule(body=body, config={"nope": 1}, **_parts(synthetic_paths.obj))
    with pytest.raises(TypeError, match=r"^config: expected a TexturePoseConfig"):
        TexturePoseModule(body=body, config=3, **_parts(synthetic_paths.obj))


def test_train_save_load_from_checkpoint(synthetic_body_and_layout, synthetic_paths,
                                         tiny_benchmark, tmp_path):
    body, _ = synthetic_body_and_layout
    data = tiny_benchmark
    train = SampleListDataset(data.samples(data.indices("train"), labels="keypoints"))
    sampler = GroupBatchSampler(train.groups, train.frames, frames_per_group=3, shuffle=True)
    loader = torch.utils.data.DataLoader(train, batch_sampler=sampler,
                                         collate_fn=collate_samples)
    module = TexturePoseModule(body=body, config=CONFIG, **_parts(synthetic_paths.obj))
    trainer = pl.Trainer(max_steps=2, default_root_dir=tmp_path, accelerator="cpu",
                         logger=False, enable_progress_bar=False, enable_model_summary=False,
                         enable_checkpointing=False, num_sanity_val_steps=0)
    trainer.fit(module, loader)
    path = tmp_path / "two_steps.ckpt"
    trainer.save_checkpoint(path)

    fresh = _parts(synthetic_paths.obj, seed=1)  # other initial weights: the checkpoint's win
    loaded = TexturePoseModule.load_from_checkpoint(path, body=body, map_location="cpu",
                                                    **fresh)
    assert isinstance(loaded.config, TexturePoseConfig)
    assert isinstance(loaded.config.weights, LossWeights)
    assert asdict(loaded.config) == asdict(CONFIG)
    images = torch.rand(3, 3, data.images.shape[-2], data.images.shape[-1],
                        generator=torch.Generator().manual_seed(5))
    module.eval()
    loaded.eval()
    with torch.no_grad():
        want, got = module.regressor(images), loaded.regressor(images)
    for name in ("rot6d", "betas", "camera"):
        torch.testing.assert_close(getattr(got, name), getattr(want, name), rtol=0, atol=0)
    for a, b in zip(module.discriminator.state_dict().values(),
                    loaded.discriminator.state_dict().values()):
        torch.testing.assert_close(a, b, rtol=0, atol=0)
