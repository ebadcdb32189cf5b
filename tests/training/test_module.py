from dataclasses import replace

import pytest
import torch

from tests.training.oracle import Oracle

pl = pytest.importorskip("pytorch_lightning")

from kornia_tpose.models import PoseRegressor, PoseShapeDiscriminator, SmallConvBackbone  # noqa: E402
from kornia_tpose.texture import TextureMapper  # noqa: E402
from kornia_tpose.training.data.dataset import SampleListDataset, collate_samples  # noqa: E402
from kornia_tpose.training.data.sampler import GroupBatchSampler  # noqa: E402
from kornia_tpose.training.lightning.module import TexturePoseConfig, TexturePoseModule  # noqa: E402
from kornia_tpose.training.prior.real_poses import RealPoseSampler  # noqa: E402
from kornia_tpose.training.synthetic.motion import random_poses  # noqa: E402


def _config(lr=1e-4, **weights):
    """The module's default config with some weights changed."""
    return TexturePoseConfig(lr=lr, weights=replace(TexturePoseConfig().weights, **weights))


def _module(body, obj, seed=0, **config):
    torch.manual_seed(seed)
    regressor = PoseRegressor(SmallConvBackbone(width=4, depth=2, feature_dim=16), hidden=32)
    disc = PoseShapeDiscriminator(pose_hidden=16)
    real = RealPoseSampler(random_poses(32, torch.Generator().manual_seed(0)))
    return TexturePoseModule(
        regressor, body, mapper=TextureMapper.from_obj(obj, 16), discriminator=disc,
        real_poses=real, config=_config(lr=1e-3, **config),
    )


def _loaders(data, labels="keypoints"):
    train = SampleListDataset(data.samples(data.indices("train"), labels=labels))
    val = SampleListDataset(data.samples(data.indices("test"), labels="3d"))
    sampler = GroupBatchSampler(train.groups, train.frames, frames_per_group=3, shuffle=True)
    return (
        torch.utils.data.DataLoader(train, batch_sampler=sampler, collate_fn=collate_samples),
        torch.utils.data.DataLoader(val, batch_size=6, collate_fn=collate_samples),
    )


def _trainer(root, steps):
    return pl.Trainer(
        max_steps=steps, default_root_dir=root, accelerator="cpu", logger=False,
        enable_progress_bar=False, enable_model_summary=False, limit_val_batches=1,
        num_sanity_val_steps=0, val_check_interval=1, check_val_every_n_epoch=None,
    )


class _Recorder(pl.Callback):
    def __init__(self):
        self.logged = set()
        self.batches = 0

    def on_train_batch_end(self, trainer, module, outputs, batch, batch_idx):
        self.logged |= set(trainer.callback_metrics)
        self.batches += 1

    def on_validation_end(self, trainer, module):
        self.logged |= set(trainer.callback_metrics)


def test_training_steps_log_every_term_and_resume(
    tiny_benchmark, synthetic_body_and_layout, synthetic_paths, tmp_path
):
    body, _ = synthetic_body_and_layout
    train, val = _loaders(tiny_benchmark)
    module = _module(body, synthetic_paths.obj)
    before = {k: v.clone() for k, v in module.regressor.state_dict().items()}
    # manual optimisation: global_step counts the steps of both optimisers
    trainer = _trainer(tmp_path, 4)
    recorder = _Recorder()
    trainer.callbacks.append(recorder)
    trainer.fit(module, train, val)
    assert recorder.batches == 2 and trainer.global_step == 4
    for name in ("train/keypoints", "train/texture", "train/shape", "train/adversarial",
                 "train/discriminator", "train/total", "val/mpjpe", "val/pa_mpjpe"):
        assert name in recorder.logged, name
    after = module.regressor.state_dict()
    assert any(not torch.equal(before[k], after[k]) for k in before)
    ckpt = tmp_path / "model.ckpt"
    trainer.save_checkpoint(ckpt)
    # resume: a fresh module picks up the weights and optimiser state, and continues
    fresh = _module(body, synthetic_paths.obj, seed=1)
    resumed = _trainer(tmp_path, 6)
    counter = _Recorder()
    resumed.callbacks.append(counter)
    resumed.fit(fresh, train, val, ckpt_path=ckpt)
    assert counter.batches == 1 and resumed.global_step == 6
    loaded = _module(body, synthetic_paths.obj, seed=2)
    state = torch.load(ckpt, weights_only=True)["state_dict"]
    keys = loaded.load_state_dict(state, strict=False)  # the body is not in checkpoints
    assert sorted(keys.missing_keys) == sorted(f"body.{k}" for k in body.state_dict())
    assert keys.unexpected_keys == []
    for k, v in loaded.regressor.state_dict().items():
        assert torch.equal(v, after[k]), k


def test_full_supervision_terms_and_no_term_error(
    tiny_benchmark, synthetic_body_and_layout, synthetic_paths
):
    body, _ = synthetic_body_and_layout
    module = _module(body, synthetic_paths.obj, texture=0.0)
    batch = collate_samples(tiny_benchmark.samples(torch.arange(3), labels="3d"))
    result, _ = module.loss(batch)
    assert {"keypoints", "smpl", "joints3d", "shape", "adversarial"} <= set(result.terms)
    assert "texture" not in result.terms
    bare = _module(body, synthetic_paths.obj, texture=0.0, shape=0.0, adversarial=0.0)
    empty = collate_samples(tiny_benchmark.samples(torch.arange(3), labels="none"))
    out, _ = bare.loss(empty)
    assert out.terms == {}


def test_bad_construction(synthetic_body_and_layout):
    body, layout = synthetic_body_and_layout
    reg = PoseRegressor(SmallConvBackbone(width=4, depth=2, feature_dim=8), hidden=8)
    with pytest.raises(ValueError, match="mapper"):
        TexturePoseModule(reg, body)
    # a mapper or a discriminator of another kind is refused at once, not at the first
    # step deep inside ('UVLayout' object is not callable)
    with pytest.raises(TypeError, match=r"^mapper: expected a TextureMapper .* got UVLayout; "
                                        r"a UVLayout \(the second value load_body returns\)"
                                        r".*make_mapper\(body, layout\)"):
        TexturePoseModule(reg, body, mapper=layout)
    with pytest.raises(TypeError, match=r"^mapper: expected a TextureMapper .* got str "
                                        r"'mapper.obj'; .*TextureMapper.from_obj"):
        TexturePoseModule(reg, body, mapper="mapper.obj")
    with pytest.raises(TypeError, match=r"^mapper: expected a TextureMapper .* got int 64$"):
        TexturePoseModule(reg, body, mapper=64)
    real = RealPoseSampler(torch.zeros(4, 24, 3))
    for bad, shown in ((PoseShapeDiscriminator, "type"), ("disc", "str 'disc'")):
        with pytest.raises(TypeError, match=rf"^discriminator: expected a discriminator "
                                            rf"module .* got {shown}"):
            TexturePoseModule(reg, body, discriminator=bad, real_poses=real,
                              config=_config(texture=0.0))
    with pytest.raises(ValueError, match="real_poses"):
        TexturePoseModule(reg, body, discriminator=PoseShapeDiscriminator(pose_hidden=8),
                          config=_config(texture=0.0))
    # a raw pool of poses, or no module as the regressor: refused by name at once (they
    # failed with an AttributeError inside the constructor, or at the first step)
    with pytest.raises(TypeError, match=r"^real_poses: expected a RealPoseSampler or None, "
                                        r"got Tensor; .*RealPoseSampler\(poses, betas\)"):
        TexturePoseModule(reg, body, discriminator=PoseShapeDiscriminator(pose_hidden=8),
                          real_poses=torch.zeros(4, 24, 3), config=_config(texture=0.0))
    with pytest.raises(TypeError, match=r"^regressor: expected an nn.Module .* got str"):
        TexturePoseModule("resnet50", body, config=_config(texture=0.0))


def test_module_wiring_at_the_ground_truth(tiny_benchmark, synthetic_body_and_layout,
                                           synthetic_paths):
    """Camera convention and mask polarity, end to end through TexturePoseModule.loss."""
    from kornia_tpose.geometry.camera import WeakPerspectiveCamera
    from kornia_tpose.geometry.rotations import axis_angle_to_rotmat, rotmat_to_rot6d
    from kornia_tpose.losses import keypoint_loss, texture_consistency_loss

    body, _ = synthetic_body_and_layout
    data = tiny_benchmark
    index = data.indices("test")
    batch = collate_samples(data.samples(index, labels="keypoints"))
    rot6d = rotmat_to_rot6d(axis_angle_to_rotmat(data.pose[index]))
    oracle = Oracle(rot6d, data.betas[index], data.camera[index])
    mapper = TextureMapper.from_obj(synthetic_paths.obj, 16)
    module = TexturePoseModule(oracle, body, mapper=mapper,
                               config=_config(texture=1.0, keypoints=1.0))
    terms = module.loss(batch)[0].terms
    # the keypoints were made by our camera from these parameters (no noise): ~0
    assert float(terms["keypoints"]) < 1e-8
    # the same parameters decoded as SPIN's camera would not fit at all
    out = body(pose=rot6d, betas=data.betas[index], pose_type="rot6d")
    s, t = data.camera[index, :1], data.camera[index, 1:]
    spin_as_ours = WeakPerspectiveCamera.from_vector(torch.cat([s, t / (s * 2.0)], -1))
    assert float(keypoint_loss(out.joints, batch.keypoints, batch.keypoint_confidence,
                               camera=spin_as_ours)) > 1e-4
    # the texture term samples the person: the mask keeps texels inside it
    camera = WeakPerspectiveCamera.from_vector(data.camera[index])
    maps = mapper(batch.images, out.vertices, camera, person_mask=batch.mask[:, None])
    expected = texture_consistency_loss(maps.texture, maps.visibility, batch.group)
    torch.testing.assert_close(terms["texture"], expected)
    inverted = mapper(batch.images, out.vertices, camera, person_mask=1 - batch.mask[:, None])
    assert not torch.equal(inverted.visibility, maps.visibility)
    wrong = texture_consistency_loss(inverted.texture, inverted.visibility, batch.group)
    assert abs(float(wrong) - float(expected)) > 1e-4


def test_multiview_mesh_term_compares_posed_meshes_with_the_extrinsics(
        tiny_benchmark, synthetic_body_and_layout):
    """Calibrated views: at the truth the posed meshes agree in the first view's frame;
    turning one view's root breaks that, which canonical meshes could not see."""
    from dataclasses import replace as dc_replace

    from kornia_tpose.geometry.rotations import axis_angle_to_rotmat, rotmat_to_rot6d

    body, _ = synthetic_body_and_layout
    data = tiny_benchmark
    index = data.indices("test")
    batch = collate_samples(data.samples(index, labels="keypoints", grouping="instant"))
    assert batch.extrinsics is not None and bool(batch.has_extrinsics.all())
    rotmats = axis_angle_to_rotmat(data.pose[index])
    config = _config(texture=0.0, mesh=1.0, adversarial=0.0)

    def mesh_term(rotmats, batch):
        oracle = Oracle(rotmat_to_rot6d(rotmats), data.betas[index], data.camera[index])
        return float(TexturePoseModule(oracle, body, config=config).loss(batch)[0].terms["mesh"])

    turned = rotmats.clone()
    turned[0, 0] = axis_angle_to_rotmat(torch.tensor([0.0, 0.3, 0.0])) @ turned[0, 0]
    assert mesh_term(rotmats, batch) < 1e-6
    assert mesh_term(turned, batch) > 1e-3
    # without extrinsics the canonical meshes ignore the root: the turn goes unseen
    bare = dc_replace(batch, extrinsics=None, has_extrinsics=None)
    assert mesh_term(turned, bare) < 1e-6


def test_keypoint_regressor_through_the_module(tiny_benchmark, synthetic_body_and_layout):
    from kornia_tpose.models import KeypointRegressor

    body, _ = synthetic_body_and_layout
    data = tiny_benchmark
    batch = collate_samples(data.samples(data.indices("train"), labels="keypoints"))
    torch.manual_seed(0)
    net = KeypointRegressor(24, embed_dim=32, hidden=64)
    config = TexturePoseConfig(lr=1e-3, weights=replace(_config().weights, texture=0.0,
                                                        adversarial=0.0),
                               regressor_inputs=("keypoints", "keypoint_confidence"))
    module = TexturePoseModule(net, body, config=config)
    net.eval()
    direct = net(batch.keypoints, batch.keypoint_confidence)
    torch.testing.assert_close(module.predict(batch).rot6d, direct.rot6d)
    net.train()
    optimiser = torch.optim.Adam(net.parameters(), lr=1e-3)
    before = float(module.loss(batch)[0].terms["keypoints"])
    for _ in range(30):
        optimiser.zero_grad()
        module.loss(batch)[0].total.backward()
        optimiser.step()
    assert float(module.loss(batch)[0].terms["keypoints"]) < 0.5 * before
    with pytest.raises(ValueError, match="regressor_inputs"):
        TexturePoseConfig(regressor_inputs=("pixels",))
    with pytest.raises(ValueError, match="needs \\['keypoints', 'keypoint_confidence'\\]"):
        module.predict(collate_samples(data.samples(data.indices("train"), labels="none")))


def test_a_predicted_camera_with_negative_scale_is_trained_not_refused(
        tiny_benchmark, synthetic_body_and_layout, synthetic_paths):
    """Early in training a regressor may predict s <= 0: the loss is computed (and its
    gradient raises s), while the batch's own bad values are still refused."""
    from kornia_tpose.geometry.rotations import axis_angle_to_rotmat, rotmat_to_rot6d

    body, _ = synthetic_body_and_layout
    data = tiny_benchmark
    index = data.indices("test")
    batch = collate_samples(data.samples(index, labels="keypoints"))
    camera = data.camera[index].clone()
    camera[:, 0] = -0.05
    camera.requires_grad_(True)
    oracle = Oracle(rotmat_to_rot6d(axis_angle_to_rotmat(data.pose[index])),
                     data.betas[index], camera)
    mapper = TextureMapper.from_obj(synthetic_paths.obj, 16)
    module = TexturePoseModule(oracle, body, mapper=mapper, config=_config(adversarial=0.0))
    result = module.loss(batch)[0]
    assert {"keypoints", "texture"} <= set(result.terms)
    result.terms["keypoints"].backward()
    assert bool((camera.grad[:, 0] < 0).all())  # descent raises the scale towards > 0
    bad = replace(batch, keypoints=batch.keypoints.clone())
    bad.keypoints[0, 3] = float("nan")
    with pytest.raises(ValueError, match="batch.keypoints"):
        module.loss(bad)


@pytest.mark.parametrize("precision", ["bf16-mixed", "16-mixed"])
def test_training_under_mixed_precision(tiny_benchmark, synthetic_body_and_layout,
                                        synthetic_paths, tmp_path, precision):
    # the regressor's half-precision camera met float32 joints in TexturePoseLoss, which
    # refused it ("camera: expected dtype torch.float32 ... got torch.bfloat16") on the
    # first step, while docs/conventions.rst promises mixed precision
    body, _ = synthetic_body_and_layout
    train, val = _loaders(tiny_benchmark)
    module = _module(body, synthetic_paths.obj)
    before = {k: v.clone() for k, v in module.regressor.state_dict().items()}
    trainer = pl.Trainer(
        max_steps=4, default_root_dir=tmp_path, accelerator="cpu", logger=False,
        enable_progress_bar=False, enable_model_summary=False, limit_val_batches=1,
        num_sanity_val_steps=0, precision=precision)
    recorder = _Recorder()
    trainer.callbacks.append(recorder)
    trainer.fit(module, train, val)
    assert recorder.batches == 2
    for name in ("train/keypoints", "train/texture", "train/shape", "train/adversarial"):
        value = recorder.logged and trainer.callback_metrics.get(name)
        assert value is not None and torch.isfinite(value), name
    after = module.regressor.state_dict()
    assert all(torch.isfinite(v).all() for v in after.values() if v.is_floating_point())
    assert any(not torch.equal(before[k], after[k]) for k in before)
