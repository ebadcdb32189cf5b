"""TexturePoseDataModule: the batches of the pieces built by hand, through a Trainer."""

import dataclasses
import subprocess
import sys

import numpy as np
import pytest
import torch

pl = pytest.importorskip("pytorch_lightning")

from kornia_tpose.losses.composite import LossWeights  # noqa: E402
from kornia_tpose.training.data.datamodule import TexturePoseDataModule  # noqa: E402
from kornia_tpose.training.data.dataset import (  # noqa: E402
    PoseSample,
    SampleListDataset,
    collate_samples,
)
from kornia_tpose.training.data.folder import load_folder, write_folder  # noqa: E402
from kornia_tpose.training.data.loader import ResumableDataLoader  # noqa: E402
from kornia_tpose.training.data.sampler import GroupBatchSampler  # noqa: E402
from kornia_tpose.training.lightning.module import TexturePoseConfig, TexturePoseModule  # noqa: E402
from kornia_tpose.training.lightning.protocol import make_regressor  # noqa: E402

# a 12-frame clip (group 0), a 7-view instant listed in reverse camera order
# (group 1), an 8-frame clip (group 2) and a single photo (group 3): with windows of 5
# frames, one batch a window, 2 + 1 + 1 + 1 = 5 batches an epoch
_GROUP = [0] * 12 + [1] * 7 + [2] * 8 + [3]
_FRAME = list(range(12)) + [3] * 7 + list(range(8)) + [0]
_VIEW = [-1] * 12 + [6, 5, 4, 3, 2, 1, 0] + [-1] * 9


def _write(path, seed=0, joints3d=True):
    g = torch.Generator().manual_seed(seed)
    count = len(_GROUP)
    return write_folder(path, torch.rand(count, 3, 16, 16, generator=g),
                        torch.rand(count, 24, 2, generator=g) * 1.2 - 0.6,
                        torch.ones(count, 24), torch.tensor(_GROUP), torch.tensor(_FRAME),
                        torch.randn(count, 24, 3, generator=g) * 0.3 if joints3d else None,
                        view=torch.tensor(_VIEW))


def _write_instant(path):
    """The 7 calibrated views of group 1 alone (entry i: x translation i / 10)."""
    g = torch.Generator().manual_seed(4)
    extrinsics = torch.eye(4).repeat(7, 1, 1)
    extrinsics[:, 0, 3] = torch.arange(7, dtype=torch.float32) / 10
    extrinsics[:, 2, 3] = 3.0
    return write_folder(path, torch.rand(7, 3, 16, 16, generator=g),
                        torch.rand(7, 24, 2, generator=g) * 1.2 - 0.6, torch.ones(7, 24),
                        torch.tensor(_GROUP[12:19]), torch.tensor(_FRAME[12:19]),
                        view=torch.tensor(_VIEW[12:19]), extrinsics=extrinsics)


def _by_hand(path):
    """The samples of the folder, built here from load_folder's arrays."""
    data = load_folder(path, 16, num_joints=24)
    samples = []
    for i in range(len(_GROUP)):
        frame = _VIEW[i] if _VIEW[i] >= 0 else _FRAME[i]  # an instant's views by camera
        samples.append(PoseSample(data.images[i], group=_GROUP[i], frame=frame,
                                  keypoints=data.keypoints[i],
                                  keypoint_confidence=data.confidence[i],
                                  joints3d=data.joints3d[i]))
    return samples


def _hand_loader(path, seed):
    train = SampleListDataset(_by_hand(path))
    sampler = GroupBatchSampler(train.groups, train.frames, frames_per_group=5,
                                groups_per_batch=1, seed=seed, keep_short_groups=True,
                                whole_groups=[1])
    return ResumableDataLoader(train, sampler, collate_fn=collate_samples)


def _assert_same_batch(got, want):
    for field in dataclasses.fields(want):
        a, b = getattr(got, field.name), getattr(want, field.name)
        if isinstance(b, torch.Tensor):
            torch.testing.assert_close(a, b, rtol=0, atol=0, msg=field.name)
        else:
            assert a == b, field.name


def _epochs(loader, epochs=2):
    batches = []
    for epoch in range(epochs):
        loader.batch_sampler.set_epoch(epoch)
        batches += list(loader)
    return batches


def test_from_folder_batches_are_those_of_the_pieces_built_by_hand(tmp_path):
    folder = _write(tmp_path / "data")
    data = TexturePoseDataModule.from_folder(folder, 16, num_joints=24, frames_per_group=5,
                                             groups_per_batch=1, seed=3)
    got = _epochs(data.train_dataloader())
    want = _epochs(_hand_loader(folder, seed=3))
    assert len(got) == len(want) == 10
    for a, b in zip(got, want, strict=True):
        _assert_same_batch(a, b)


def test_from_folder_keeps_the_instants_whole_in_camera_order(tmp_path):
    folder = _write(tmp_path / "data")
    data = TexturePoseDataModule.from_folder(folder, 16, frames_per_group=5, seed=1)
    windows = {}
    for batch in _epochs(data.train_dataloader(), 3):
        group = set(batch.group.tolist())
        assert len(group) == 1  # one window a batch
        windows.setdefault(group.pop(), []).append(batch)
    assert {len(b) for b in windows[0] + windows[2]} == {5}  # the clips cut into windows
    assert [len(b) for b in windows[3]] == [1] * 3  # the photo a window of its own
    assert [len(b) for b in windows[1]] == [7] * 3  # the instant whole
    for batch in windows[1]:  # its views in camera order
        assert batch.frame.tolist() == list(range(7))
    calibrated = TexturePoseDataModule.from_folder(_write_instant(tmp_path / "views"), 16)
    (batch,) = list(calibrated.train_dataloader())
    assert batch.frame.tolist() == list(range(7)) and batch.has_extrinsics.all()
    # the x translation written for entry i is i / 10; camera c is entry 6 - c
    want = (6 - torch.arange(7, dtype=torch.float32)) / 10
    torch.testing.assert_close(batch.extrinsics[:, 0, 3], want, rtol=0, atol=1e-6)


def test_the_validation_loader_holds_the_validation_folder_in_order(tmp_path):
    train, val = _write(tmp_path / "train", seed=1), _write(tmp_path / "val", seed=2)
    data = TexturePoseDataModule.from_folder(train, 16, val_path=val, val_batch_size=10)
    assert data.has_validation
    batches = list(data.val_dataloader())
    assert [len(b) for b in batches] == [10, 10, 8]
    samples = _by_hand(val)
    for k, batch in enumerate(batches):
        _assert_same_batch(batch, collate_samples(samples[10 * k:10 * k + 10]))
    alone = TexturePoseDataModule.from_folder(train, 16)
    assert not alone.has_validation and alone.val_dataloader() == []
    listed = TexturePoseDataModule(samples, samples[:3])
    (batch,) = list(listed.val_dataloader())
    _assert_same_batch(batch, collate_samples(samples[:3]))
    no3d = _write(tmp_path / "no3d", seed=3, joints3d=False)
    with pytest.raises(ValueError, match=r"^val_path: .* has no joints3d"):
        TexturePoseDataModule.from_folder(train, 16, val_path=no3d)


class _Seen(pl.Callback):
    def __init__(self):
        self.batches = []

    def on_train_batch_start(self, trainer, module, batch, batch_idx):
        self.batches.append((trainer.current_epoch, batch.group.tolist(), batch.frame.tolist(),
                             batch.images.sum().item()))


def _module(body, seed=0):
    torch.manual_seed(seed)
    net, inputs = make_regressor("keypoints", body)
    weights = LossWeights(keypoints=1.0, texture=0.0, shape=0.0, mesh=0.0, adversarial=0.0,
                          joints3d=0.0, smpl=0.0, silhouette=0.0)
    return TexturePoseModule(net, body, config=TexturePoseConfig(weights=weights, lr=1e-3,
                                                                 regressor_inputs=inputs))


def _trainer(root, steps, callbacks):
    return pl.Trainer(max_steps=steps, default_root_dir=root, accelerator="cpu", logger=False,
                      enable_progress_bar=False, enable_model_summary=False,
                      num_sanity_val_steps=0, use_distributed_sampler=False,
                      callbacks=callbacks)


def test_a_trainer_fits_through_the_datamodule_on_its_batches(tmp_path,
                                                              synthetic_body_and_layout):
    body, _ = synthetic_body_and_layout
    folder = _write(tmp_path / "data")
    data = TexturePoseDataModule.from_folder(folder, 16, frames_per_group=5, seed=5)
    module, seen = _module(body), _Seen()
    before = [p.detach().clone() for p in module.regressor.parameters()]
    _trainer(tmp_path, 7, [seen]).fit(module, datamodule=data)
    assert module.regressor_updates == 7
    assert any(not torch.equal(a, b) for a, b in zip(module.regressor.parameters(), before,
                                                     strict=True))
    # the batches of the hand-built loader, epoch 0 then epoch 1 (reshuffled)
    want = [(e, b.group.tolist(), b.frame.tolist(), b.images.sum().item())
            for e, b in [(0, b) for b in _epochs(_hand_loader(folder, 5), 1)]
            + [(1, b) for b in _epochs(_hand_loader(folder, 5), 2)[5:]]]
    assert seen.batches == want[:7]


def test_resuming_mid_epoch_gives_the_uninterrupted_runs_next_batches(
        tmp_path, synthetic_body_and_layout):
    body, _ = synthetic_body_and_layout
    folder = _write(tmp_path / "data")

    def data(**kw):
        return TexturePoseDataModule.from_folder(folder, 16, frames_per_group=5,
                                                 **{"seed": 2, **kw})

    saves = pl.callbacks.ModelCheckpoint(dirpath=tmp_path / "ckpt", every_n_train_steps=1,
                                         save_top_k=-1, filename="{step}")
    module, seen = _module(body), _Seen()
    _trainer(tmp_path / "a", 8, [saves, seen]).fit(module, datamodule=data())
    want = {k: v.clone() for k, v in module.regressor.state_dict().items()}
    path = tmp_path / "ckpt" / "step=3.ckpt"  # 3 of the 5 batches of epoch 0
    saved = torch.load(path, weights_only=True)
    assert saved["TexturePoseDataModule"]["seed"] == 2
    assert saved["loops"]["fit_loop"]["state_dict"]["combined_loader"] == [
        {"epoch": 0, "batches": 3, "num_replicas": 1}]

    fresh, again = _module(body, seed=9), _Seen()
    _trainer(tmp_path / "b", 8, [again]).fit(fresh, datamodule=data(), ckpt_path=path)
    assert again.batches == seen.batches[3:]
    for key, value in fresh.regressor.state_dict().items():
        torch.testing.assert_close(value, want[key], rtol=0, atol=0, msg=key)
    # another seed: the saved position would point into other batches
    with pytest.raises(ValueError, match=r"^seed: expected the batching of the checkpoint "
                                         r"\(seed=2\), got seed=4"):
        _trainer(tmp_path / "c", 8, []).fit(_module(body), datamodule=data(seed=4),
                                             ckpt_path=path)


def test_from_spin_npz_batches_are_those_of_the_dataset_by_hand(tmp_path):
    from kornia_tpose.training.data.spin_data import SpinNpzDataset
    from tests.training.test_spin_groups import _write_npz

    names = [f"images/S1_Walking.54138969_{f:06d}.jpg" for f in range(1, 61, 5)]
    names += ["train2014/COCO_train2014_000000000036.jpg"]
    npz = _write_npz(tmp_path, names)
    data = TexturePoseDataModule.from_spin_npz(npz, tmp_path, 16, frames_per_group=4, seed=6)
    train = SpinNpzDataset(npz, tmp_path, 16)
    sampler = GroupBatchSampler(train.groups, train.frames, frames_per_group=4, seed=6,
                                keep_short_groups=True)
    want = _epochs(ResumableDataLoader(train, sampler, collate_fn=collate_samples))
    got = _epochs(data.train_dataloader())
    assert len(got) == len(want) == 8  # 3 windows of the clip and the photo, 2 epochs
    for a, b in zip(got, want, strict=True):
        _assert_same_batch(a, b)
    assert not data.has_validation
    with pytest.raises(FileNotFoundError, match=r"^npz: "):
        TexturePoseDataModule.from_spin_npz(tmp_path / "none.npz", tmp_path, 16)
    with pytest.raises(FileNotFoundError, match=r"^val_npz: "):
        TexturePoseDataModule.from_spin_npz(npz, tmp_path, 16, val_npz=tmp_path / "none.npz")
    with pytest.raises(ValueError, match=r"^val_npz: .*'S'"):  # validation needs 3D joints
        TexturePoseDataModule.from_spin_npz(npz, tmp_path, 16, val_npz=npz)


def _samples():
    return [PoseSample(torch.zeros(3, 8, 8), group=g, frame=f, keypoints=torch.zeros(24, 2),
                       keypoint_confidence=torch.ones(24))
            for g in range(2) for f in range(3)]


@pytest.mark.parametrize(("kwargs", "error", "message"), [
    ({"frames_per_group": 0}, ValueError, r"^frames_per_group: expected an integer >= 1 or "
                                          r"None \(whole groups\), got 0$"),
    ({"frames_per_group": True}, ValueError, r"^frames_per_group: .* got True$"),
    ({"groups_per_batch": 0}, ValueError, r"^groups_per_batch: expected an integer >= 1, "
                                          r"got 0$"),
    ({"seed": 1.5}, ValueError, r"^seed: expected an integer, got 1.5$"),
    ({"num_workers": -1}, ValueError, r"^num_workers: expected an integer >= 0, got -1$"),
    ({"val_batch_size": 0}, ValueError, r"^val_batch_size: expected an integer >= 1, got 0$"),
    ({"keep_short_groups": "yes"}, TypeError, r"^keep_short_groups: expected True or False"),
    ({"whole_groups": [7]}, ValueError, r"^whole_groups: expected ids of the samples' groups"),
    ({"whole_groups": "0"}, TypeError, r"^whole_groups: expected a collection of group ids"),
    ({"val": [1]}, TypeError, r"^val: expected PoseSample items, got int at index 0$"),
    ({"val": 3}, TypeError, r"^val: expected None, a list of PoseSample or a map-style "
                            r"dataset of them, got int$"),
    ({"collate_fn": 3}, TypeError, r"^collate_fn: expected a callable, got int$"),
    ({"batch_sampler_class": dict}, TypeError, r"^batch_sampler_class: expected "
                                               r"GroupBatchSampler or a subclass"),
])
def test_bad_arguments_are_named(kwargs, error, message):
    with pytest.raises(error, match=message):
        TexturePoseDataModule(_samples(), **kwargs)


def test_bad_training_sets_and_states_are_named(tmp_path):
    with pytest.raises(TypeError, match=r"^train: expected PoseSample items, got int at index 1$"):
        TexturePoseDataModule([_samples()[0], 2])
    with pytest.raises(TypeError, match=r"^train: expected a dataset with groups and frames"):
        TexturePoseDataModule(torch.utils.data.TensorDataset(torch.zeros(3)))
    with pytest.raises(ValueError, match=r"^train: expected at least one sample, got none$"):
        TexturePoseDataModule([])
    short = SampleListDataset(_samples())
    short.frames = short.frames[:-1]
    with pytest.raises(ValueError, match=r"^train: expected one of train.frames per sample "
                                         r"\(6\), got 5$"):
        TexturePoseDataModule(short)
    with pytest.raises(FileNotFoundError, match=r"^path: "):
        TexturePoseDataModule.from_folder(tmp_path / "none", 16)
    folder = _write(tmp_path / "data")
    with pytest.raises(FileNotFoundError, match=r"^val_path: "):
        TexturePoseDataModule.from_folder(folder, 16, val_path=tmp_path / "none")
    data = TexturePoseDataModule(_samples(), frames_per_group=3)
    with pytest.raises(ValueError, match=r"^state_dict: expected a mapping"):
        data.load_state_dict([1])
    with pytest.raises(ValueError, match=r"^frames_per_group, samples: expected the batching "
                                         r"of the checkpoint \(frames_per_group=2, "
                                         r"samples=7\), got frames_per_group=3, samples=6"):
        data.load_state_dict({**data.state_dict(), "frames_per_group": 2, "samples": 7})
    data.load_state_dict(data.state_dict())  # its own: accepted


def test_kornia_tpose_training_imports_without_lightning():
    code = ("import sys; sys.modules['pytorch_lightning'] = None\n"
            "import kornia_tpose.training as t\n"
            "assert 'TexturePoseDataModule' in t.__all__\n"
            "try:\n    t.TexturePoseDataModule\nexcept ImportError:\n    print('lazy')\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          check=False)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "lazy"


def test_the_package_exports_the_datamodule():
    import kornia_tpose.training as training

    assert training.TexturePoseDataModule is TexturePoseDataModule
    assert np.isin("TexturePoseDataModule", training.__all__)


def test_a_checkpoint_of_other_whole_groups_is_refused(tmp_path):
    """The windows change with the groups kept whole (6 windows of 1 frame or 4 with
    group 1 whole): a state saved with other whole groups pointed into other batches."""
    cut = TexturePoseDataModule(_samples(), frames_per_group=1)
    whole = TexturePoseDataModule(_samples(), frames_per_group=1, whole_groups=[1])
    assert len(cut.batch_sampler()) == 6 and len(whole.batch_sampler()) == 4
    with pytest.raises(ValueError, match=r"^whole_groups: expected the batching of the "
                                         r"checkpoint \(whole_groups=\[\]\), got "
                                         r"whole_groups=\[1\]"):
        whole.load_state_dict(cut.state_dict())
    # a name given as a string, not its characters
    folder = _write(tmp_path / "data")
    with pytest.raises(TypeError, match=r"^whole_groups: expected a collection of group ids, "
                                        r"got 'clip_a'"):
        TexturePoseDataModule.from_folder(folder, 16, whole_groups="clip_a")
