"""The user's own network in TexturePoseModule: a plain nn.Module trained in Lightning, the
SPIN and 4D-Humans outputs giving the native output's losses, and the config's layout."""

from __future__ import annotations

import re
from dataclasses import asdict

import pytest
import torch
from torch import nn

pl = pytest.importorskip("pytorch_lightning")

from kornia_tpose.losses import LossWeights  # noqa: E402
from kornia_tpose.models import MeanParameters, NamedOutputs, OutputLayout  # noqa: E402
from kornia_tpose.models.outputs import RegressorOutputError  # noqa: E402
from kornia_tpose.texture import TextureMapper  # noqa: E402
from kornia_tpose.training.data.dataset import SampleListDataset, collate_samples  # noqa: E402
from kornia_tpose.training.data.sampler import GroupBatchSampler  # noqa: E402
from kornia_tpose.training.lightning.module import TexturePoseConfig, TexturePoseModule  # noqa: E402


class MyNet(nn.Module):
    """A user's network: no library class, its own output names, 6D "columns" poses."""

    def __init__(self):
        super().__init__()
        self.features = nn.Sequential(nn.Conv2d(3, 4, 3, stride=2), nn.ReLU(),
                                      nn.AdaptiveAvgPool2d(1), nn.Flatten())
        self.head = nn.Linear(4, 24 * 6 + 10 + 3)
        nn.init.normal_(self.head.weight, std=1e-3)
        with torch.no_grad():  # start from the mean parameters, in this net's layout
            self.head.bias.copy_(MeanParameters.default().vector("rot6d", "columns"))

    def forward(self, images):
        params = self.head(self.features(images))
        return {"pose6d": params[:, :144], "shape": params[:, 144:154], "cam": params[:, 154:]}


MY_LAYOUT = OutputLayout(pose="pose6d", rot6d_layout="columns", betas="shape", camera="cam")


def _weights():
    return LossWeights(keypoints=1.0, texture=1.0, shape=0.1, joints3d=1.0, camera_scale=1.0)


def test_a_plain_module_trains_in_lightning(tiny_benchmark, synthetic_body_and_layout,
                                            synthetic_paths, tmp_path):
    body, _ = synthetic_body_and_layout
    data = tiny_benchmark
    train = SampleListDataset(data.samples(data.indices("train"), labels="keypoints"))
    val = SampleListDataset(data.samples(data.indices("test"), labels="3d"))
    loader = torch.utils.data.DataLoader(
        train, batch_sampler=GroupBatchSampler(train.groups, train.frames, frames_per_group=3),
        collate_fn=collate_samples)
    val_loader = torch.utils.data.DataLoader(val, batch_size=6, collate_fn=collate_samples)
    torch.manual_seed(0)
    net = MyNet()
    module = TexturePoseModule(net, body, mapper=TextureMapper.from_obj(synthetic_paths.obj, 16),
                               config=TexturePoseConfig(weights=_weights(), lr=1e-2,
                                                        output=MY_LAYOUT))
    before = {k: v.clone() for k, v in net.state_dict().items()}
    logged = set()

    class Record(pl.Callback):
        def on_train_batch_end(self, trainer, *args):
            logged.update(trainer.callback_metrics)

        def on_validation_end(self, trainer, *args):
            logged.update(trainer.callback_metrics)

    trainer = pl.Trainer(max_steps=3, default_root_dir=tmp_path, accelerator="cpu",
                         logger=False, enable_progress_bar=False, enable_model_summary=False,
                         num_sanity_val_steps=1, limit_val_batches=1,  # sanity check too
                         val_check_interval=1, check_val_every_n_epoch=None,
                         callbacks=[Record()])
    trainer.fit(module, loader, val_loader)
    assert trainer.global_step == 3
    assert {"train/keypoints", "train/texture", "train/shape", "train/camera_scale",
            "train/total", "val/mpjpe", "val/pa_mpjpe"} <= logged
    assert any(not torch.equal(before[k], v) for k, v in net.state_dict().items())


# ----------------------------------------- adapters through the module's loss
class Fixed(nn.Module):
    """A network returning one fixed output (whatever its input), with a parameter."""

    def __init__(self, output):
        super().__init__()
        self.output = output
        self.gain = nn.Parameter(torch.ones(()))

    def forward(self, images):
        return self.output(self.gain)


def _rotations(batch, seed):
    from scipy.spatial.transform import Rotation

    g = torch.Generator().manual_seed(seed)
    rotvec = torch.randn(batch * 24, 3, generator=g, dtype=torch.float64) * 0.4
    rotvec[::24] = torch.tensor([3.0, 0.1, 0.0], dtype=torch.float64)
    rotmats = Rotation.from_rotvec(rotvec.numpy()).as_matrix().reshape(batch, 24, 3, 3)
    betas = torch.randn(batch, 10, generator=g, dtype=torch.float64)
    camera = torch.tensor([[0.9, 0.05, -0.02]], dtype=torch.float64).repeat(batch, 1)
    return torch.as_tensor(rotmats).float(), betas.float(), camera.float()


def _spin_cam(camera):
    return torch.cat([camera[:, :1], camera[:, 1:] / camera[:, :1]], 1)


@pytest.mark.parametrize("name", ["spin", "4d-humans", "mine"])
def test_adapters_give_the_native_losses(name, tiny_benchmark, synthetic_body_and_layout,
                                         synthetic_paths):
    body, _ = synthetic_body_and_layout
    data = tiny_benchmark
    batch = collate_samples(data.samples(data.indices("train"), labels="3d")[:4])
    rotmats, betas, camera = _rotations(len(batch), 5)
    six = torch.stack([rotmats[..., :, 0], rotmats[..., :, 1]], -1).flatten(-2)
    columns = torch.cat([rotmats[..., :, 0], rotmats[..., :, 1]], -1)
    native = Fixed(lambda g: {"rot6d": six * g, "betas": betas * g, "camera": camera * g})
    others = {
        # SPIN's hmr returns a tuple: named with NamedOutputs
        "spin": (NamedOutputs(Fixed(lambda g: (rotmats * g, betas * g, _spin_cam(camera) * g)),
                              ("pred_rotmat", "pred_betas", "pred_camera")), "spin"),
        "4d-humans": (Fixed(lambda g: {
            "pred_smpl_params": {"global_orient": rotmats[:, :1] * g,
                                 "body_pose": rotmats[:, 1:] * g, "betas": betas * g},
            "pred_cam": _spin_cam(camera) * g}), "4d-humans"),
        "mine": (Fixed(lambda g: {"pose6d": columns.flatten(1) * g, "shape": betas * g,
                                  "cam": camera * g}), MY_LAYOUT),
    }
    mapper = TextureMapper.from_obj(synthetic_paths.obj, 16)
    weights = LossWeights(keypoints=1.0, texture=1.0, shape=0.1, smpl=1.0, joints3d=1.0,
                          camera_scale=1.0)

    def losses(net, output):
        module = TexturePoseModule(net, body, mapper=mapper,
                                   config=TexturePoseConfig(weights=weights, output=output))
        result, _ = module.loss(batch)
        return result

    ref = losses(native, "native")
    net, output = others[name]
    got = losses(net, output)
    assert set(got.terms) == set(ref.terms) >= {"keypoints", "texture", "camera_scale",
                                                 "smpl", "joints3d"}
    for term, value in ref.terms.items():
        torch.testing.assert_close(got.terms[term], value, rtol=1e-5, atol=1e-6)


def test_config_output_layouts_and_checkpoint_dict():
    assert TexturePoseConfig().output == OutputLayout.native()
    assert TexturePoseConfig(output="spin").output == OutputLayout.spin()
    config = TexturePoseConfig(output=MY_LAYOUT)
    again = TexturePoseConfig(**asdict(config))  # what load_from_checkpoint passes
    assert again.output == MY_LAYOUT
    with pytest.raises(ValueError, match="layout"):
        TexturePoseConfig(output="hmr")
    with pytest.raises(ValueError, match="TexturePoseConfig.output: unknown OutputLayout "
                                         "fields \\['pose_key'\\]"):
        TexturePoseConfig(output={"pose_key": "x"})
    with pytest.raises(TypeError, match="TexturePoseConfig.output: expected an OutputLayout"):
        TexturePoseConfig(output=3)


def test_a_wrong_output_fails_naming_the_field(tiny_benchmark, synthetic_body_and_layout):
    body, _ = synthetic_body_and_layout
    data = tiny_benchmark
    batch = collate_samples(data.samples(data.indices("train"), labels="keypoints")[:2])
    module = TexturePoseModule(MyNet(), body, config=TexturePoseConfig(
        weights=LossWeights(keypoints=1.0)))  # the native layout: MyNet's names differ
    with pytest.raises(RegressorOutputError, match="no field 'rot6d' for the pose.*"
                                                   "\\['cam', 'pose6d', 'shape'\\]"):
        module.loss(batch)
    # the error says where the module's layout is declared, and which one it read with
    with pytest.raises(RegressorOutputError, match="TexturePoseConfig.output = 'native': "
                                                   "declare the regressor's layout there"):
        module.body_parameters(module.predict(batch))
    other = OutputLayout(pose="pose6d", betas="betas", camera="cam")
    module.config.output = other
    with pytest.raises(RegressorOutputError, match="no field 'betas'.*TexturePoseConfig."
                                                   f"output = {re.escape(repr(other))}"):
        module.loss(batch)
