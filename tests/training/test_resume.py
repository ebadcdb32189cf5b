"""Checkpoints: the body stays out, and a resumed run equals an uninterrupted one (#14, #15)."""

import random

import numpy as np
import pytest
import torch

pl = pytest.importorskip("pytorch_lightning")

from kornia_tpose.losses.composite import LossWeights  # noqa: E402
from kornia_tpose.models import PoseRegressor, PoseShapeDiscriminator, SmallConvBackbone  # noqa: E402
from kornia_tpose.texture import TextureMapper  # noqa: E402
from kornia_tpose.training.data.dataset import SampleListDataset, collate_samples  # noqa: E402
from kornia_tpose.training.data.loader import ResumableDataLoader  # noqa: E402
from kornia_tpose.training.data.sampler import GroupBatchSampler  # noqa: E402
from kornia_tpose.training.lightning.module import TexturePoseConfig, TexturePoseModule  # noqa: E402
from kornia_tpose.training.lightning.random_state import random_state, set_random_state  # noqa: E402
from kornia_tpose.training.prior.real_poses import RealPoseSampler  # noqa: E402
from kornia_tpose.training.synthetic.motion import random_poses  # noqa: E402

CONFIG = TexturePoseConfig(
    weights=LossWeights(keypoints=1.0, texture=0.5, shape=0.1, adversarial=0.01),
    lr=1e-3)


def _parts(obj, seed=0):
    torch.manual_seed(seed)
    # HMR's head: dropout 0.5, so the global generator matters to every step
    regressor = PoseRegressor(SmallConvBackbone(width=4, depth=2, feature_dim=16), hidden=32)
    return dict(regressor=regressor, mapper=TextureMapper.from_obj(obj, 16),
                discriminator=PoseShapeDiscriminator(pose_hidden=16),
                real_poses=RealPoseSampler(random_poses(32, torch.Generator().manual_seed(0))))


def _loaders(data):
    train = SampleListDataset(data.samples(data.indices("train"), labels="keypoints"))
    sampler = GroupBatchSampler(train.groups, train.frames, frames_per_group=2, seed=4)
    val = SampleListDataset(data.samples(data.indices("test"), labels="3d"))
    return (ResumableDataLoader(train, sampler, collate_fn=collate_samples),
            torch.utils.data.DataLoader(val, batch_size=6, shuffle=True,
                                        collate_fn=collate_samples))


def _trainer(root, steps, **kw):
    return pl.Trainer(max_steps=steps, default_root_dir=root, accelerator="cpu", logger=False,
                      enable_progress_bar=False, enable_model_summary=False,
                      num_sanity_val_steps=0, val_check_interval=1,
                      check_val_every_n_epoch=None, limit_val_batches=1, **kw)


def _weights(module):
    return {**{f"regressor.{k}": v for k, v in module.regressor.state_dict().items()},
            **{f"discriminator.{k}": v for k, v in module.discriminator.state_dict().items()}}


def test_random_state_round_trip_through_a_weights_only_file(tmp_path):
    generator = torch.Generator().manual_seed(3)
    torch.manual_seed(1)
    np.random.seed(1)
    random.seed(1)
    np.random.normal()  # numpy caches a second gaussian: part of its state
    torch.save(random_state({"own": generator}), tmp_path / "state.pt")

    def draws():
        return (torch.rand(4).tolist(), np.random.normal(size=3).tolist(),
                [random.random() for _ in range(3)], torch.rand(2, generator=generator).tolist())

    want = draws()
    draws()  # move every stream on
    state = torch.load(tmp_path / "state.pt", weights_only=True)
    set_random_state(state, {"own": generator})
    assert draws() == want
    with pytest.raises(ValueError, match=r"^state: has no saved state for the generators "
                                         r"\['other'\]"):
        set_random_state(state, {"other": torch.Generator()})
    with pytest.raises(ValueError, match=r"^state: expected a random_state\(\) with keys"):
        set_random_state({"torch": state["torch"]})


def test_loader_counts_the_batches_it_delivered_not_those_its_workers_drew():
    groups = [g for g in range(6) for _ in range(2)]

    def loader(workers):
        sampler = GroupBatchSampler(groups, frames_per_group=None, seed=2)
        return ResumableDataLoader(list(range(12)), sampler, num_workers=workers)

    want = [b.tolist() for b in loader(0)]
    first = loader(1)
    it = iter(first)
    got = [next(it).tolist() for _ in range(2)]
    # the worker has drawn batches ahead: the sampler is further than the training
    assert first.batch_sampler.state_dict()["batches"] > 2
    state = first.state_dict()
    assert state == {"epoch": 0, "batches": 2, "num_replicas": 1}
    del it
    again = loader(1)
    again.load_state_dict(state)
    assert got + [b.tolist() for b in again] == want
    with pytest.raises(ValueError, match=r"^batch_size: not an argument of ResumableDataLoader"):
        ResumableDataLoader(list(range(12)), GroupBatchSampler(groups, frames_per_group=None),
                            batch_size=2)
    with pytest.raises(TypeError, match=r"^batch_sampler: expected a GroupBatchSampler"):
        ResumableDataLoader(list(range(12)), [[0, 1]])


def test_checkpoints_leave_the_body_out(tiny_benchmark, synthetic_body_and_layout,
                                        synthetic_paths, tmp_path):
    body, _ = synthetic_body_and_layout
    train, _ = _loaders(tiny_benchmark)
    module = TexturePoseModule(body=body, config=CONFIG, **_parts(synthetic_paths.obj))
    trainer = _trainer(tmp_path, 2, enable_checkpointing=False)
    trainer.fit(module, train)
    path = tmp_path / "model.ckpt"
    trainer.save_checkpoint(path)

    saved = torch.load(path, weights_only=True)
    assert not [k for k in saved["state_dict"] if k.startswith("body.")]
    assert {k.split(".")[0] for k in saved["state_dict"]} == {"regressor", "discriminator"}
    # none of the body's tensors hides under another name either
    body_sizes = {v.numel() for v in body.state_dict().values() if v.numel() > 100}
    assert not [k for k, v in saved["state_dict"].items() if v.numel() in body_sizes]

    loaded = TexturePoseModule.load_from_checkpoint(path, body=body, **_parts(
        synthetic_paths.obj, seed=1))
    assert loaded.body is body
    batch = collate_samples(tiny_benchmark.samples(tiny_benchmark.indices("test"),
                                                   labels="keypoints"))
    module.eval()
    loaded.eval()
    with torch.no_grad():
        want, got = module.predict(batch), loaded.predict(batch)
        want_body = body(pose=want.rot6d, betas=want.betas, pose_type="rot6d")
        got_body = loaded.body(pose=got.rot6d, betas=got.betas, pose_type="rot6d")
    for name in ("rot6d", "betas", "camera"):
        torch.testing.assert_close(getattr(got, name), getattr(want, name), rtol=0, atol=0)
    torch.testing.assert_close(got_body.vertices, want_body.vertices, rtol=0, atol=0)

    with pytest.raises(TypeError, match=r"load_from_checkpoint: body required; checkpoints "
                                        r"do not store the body model"):
        TexturePoseModule.load_from_checkpoint(path, **_parts(synthetic_paths.obj))
    parts = _parts(synthetic_paths.obj)
    del parts["regressor"]
    with pytest.raises(TypeError, match=r"load_from_checkpoint: regressor and body required"):
        TexturePoseModule.load_from_checkpoint(path, **parts)


def test_resumed_runs_end_as_the_uninterrupted_run(tiny_benchmark, synthetic_body_and_layout,
                                                    synthetic_paths, tmp_path):
    """Checkpoints taken by ModelCheckpoint during an uninterrupted run (at the end of an
    epoch and in the middle of one, validation running after each step) resume to the
    uninterrupted run's final weights and optimiser states, bit for bit."""
    body, _ = synthetic_body_and_layout
    train, val = _loaders(tiny_benchmark)
    batches = len(train)  # per epoch
    assert batches == 2
    # two optimiser steps per batch (the discriminator's): 7 batches, over 4 epochs
    steps = 2 * 7
    saves = pl.callbacks.ModelCheckpoint(dirpath=tmp_path / "ckpt", every_n_train_steps=2,
                                         save_top_k=-1, filename="{step}")
    module = TexturePoseModule(body=body, config=CONFIG, **_parts(synthetic_paths.obj))
    _trainer(tmp_path, steps, callbacks=[saves]).fit(module, train, val)
    want = _weights(module)
    want_opt = [o.state_dict() for o in module.optimizers()]

    for step in (4, 6):  # after 2 batches (an epoch's end) and 3 (mid-epoch)
        train, val = _loaders(tiny_benchmark)
        fresh = TexturePoseModule(body=body, config=CONFIG, **_parts(synthetic_paths.obj,
                                                                      seed=step))
        resumed = _trainer(tmp_path / f"r{step}", steps, enable_checkpointing=False)
        resumed.fit(fresh, train, val, ckpt_path=tmp_path / "ckpt" / f"step={step}.ckpt")
        assert resumed.global_step == steps
        got = _weights(fresh)
        assert set(got) == set(want)
        for name in want:
            torch.testing.assert_close(got[name], want[name], rtol=0, atol=0, msg=name)
        for got_opt, want_o in zip([o.state_dict() for o in fresh.optimizers()], want_opt):
            for index, values in want_o["state"].items():
                for key, value in values.items():
                    torch.testing.assert_close(got_opt["state"][index][key], value,
                                               rtol=0, atol=0)


def test_a_checkpoint_saved_after_fit_stopped_within_an_epoch_resumes_that_epoch(
        tiny_benchmark, synthetic_body_and_layout, synthetic_paths, tmp_path):
    """``fit`` stopped by ``max_steps`` in the middle of an epoch, then
    ``trainer.save_checkpoint`` (after ``fit`` returned, and after a ``validate`` that
    draws from torch's generator): resuming trains the rest of that epoch, as the
    uninterrupted run does, and ends with its weights and optimiser states, bit for bit.
    (Lightning counts the stopped epoch as done; without the module's fix-up the resumed
    run would start the next epoch and never train the stopped one's last batch.)"""
    body, _ = synthetic_body_and_layout

    class Seen(pl.Callback):
        def __init__(self):
            self.batches = []

        def on_train_batch_start(self, trainer, module, batch, batch_idx):
            self.batches.append((trainer.current_epoch, batch.group.tolist(),
                                 batch.frame.tolist()))

    train, val = _loaders(tiny_benchmark)
    assert len(train) == 2  # batches per epoch: 3 batches stop in the middle of epoch 1
    steps = 2 * 5  # two optimiser steps per batch (the discriminator's)
    seen = Seen()
    module = TexturePoseModule(body=body, config=CONFIG, **_parts(synthetic_paths.obj))
    _trainer(tmp_path, steps, enable_checkpointing=False, callbacks=[seen]).fit(
        module, train, val)
    want = _weights(module)
    want_opt = [o.state_dict() for o in module.optimizers()]

    train, val = _loaders(tiny_benchmark)
    first = TexturePoseModule(body=body, config=CONFIG, **_parts(synthetic_paths.obj))
    stopped = _trainer(tmp_path / "a", 2 * 3, enable_checkpointing=False)
    stopped.fit(first, train, val)
    stopped.validate(first, val, verbose=False)  # shuffles: draws from torch's generator
    path = tmp_path / "after_fit.ckpt"
    stopped.save_checkpoint(path)
    saved = torch.load(path, weights_only=True)
    assert saved["global_step"] == 2 * 3
    # the loader's position and the epoch agree: epoch 1, one batch of it trained
    assert saved["loops"]["fit_loop"]["state_dict"]["combined_loader"] == [
        {"epoch": 1, "batches": 1, "num_replicas": 1}]
    assert saved["epoch"] == 1

    train, val = _loaders(tiny_benchmark)
    again = Seen()
    fresh = TexturePoseModule(body=body, config=CONFIG, **_parts(synthetic_paths.obj, seed=9))
    resumed = _trainer(tmp_path / "b", steps, enable_checkpointing=False, callbacks=[again])
    resumed.fit(fresh, train, val, ckpt_path=path)
    assert again.batches == seen.batches[3:]  # epoch 1's second batch first
    got = _weights(fresh)
    for name in want:
        torch.testing.assert_close(got[name], want[name], rtol=0, atol=0, msg=name)
    for got_opt, want_o in zip([o.state_dict() for o in fresh.optimizers()], want_opt,
                               strict=True):
        for index, values in want_o["state"].items():
            for key, value in values.items():
                torch.testing.assert_close(got_opt["state"][index][key], value,
                                           rtol=0, atol=0)
