"""``kornia-tpose train``: synthetic data, SPIN npz, checkpoints and resume."""

import json
from pathlib import Path

import pytest
import torch

pytest.importorskip("pytorch_lightning")

from kornia_tpose.cli import main  # noqa: E402
from kornia_tpose.training.data.dataset import collate_samples  # noqa: E402
from tests.cli_run import folder_snapshot, interrupt_when_marked, train_error_line  # noqa: E402

_TINY = ["--body", "synthetic", "--subjects", "2", "--image-size", "32",
         "--groups-per-batch", "2"]


def _results(out):
    return json.loads((out / "results.json").read_text())


def test_train_checkpoints_and_resume_to_the_same_budget(tmp_path):
    out = tmp_path / "run"
    assert main(["train", *_TINY, "--steps", "4", "--checkpoint-every", "2",
                 "--out", str(out)]) == 0
    first = _results(out)
    assert first["updates"] == 4
    assert set(first["validation"]) == {"val/mpjpe", "val/pa_mpjpe"}
    assert "train/keypoints" in first["train_last"] and "train/texture" in first["train_last"]
    saved = sorted(p.name for p in (out / "checkpoints").iterdir())
    assert "last.ckpt" in saved and len(saved) == 3  # after 2 and 4 updates, and last
    uninterrupted = torch.load(out / "checkpoints" / "last.ckpt", weights_only=True)
    # resuming from the checkpoint after 2 updates goes on to 4, not 2 more than that,
    # and ends where the uninterrupted run ended (issue 14): same weights, same scores
    # (into a new folder: the run's own holds newer checkpoints, see
    # test_train_resume_checks.py)
    middle = out / "checkpoints" / "epoch=0-updates=2.ckpt"
    branch = tmp_path / "branch"
    assert main(["train", *_TINY, "--steps", "4", "--checkpoint-every", "2",
                 "--out", str(branch), "--resume", str(middle)]) == 0
    resumed = _results(branch)
    assert resumed["updates"] == 4
    assert resumed["validation"] == first["validation"]
    again = torch.load(branch / "checkpoints" / "last.ckpt", weights_only=True)
    assert set(again["state_dict"]) == set(uninterrupted["state_dict"])
    assert not [k for k in again["state_dict"] if k.startswith("body.")]
    for name, value in uninterrupted["state_dict"].items():
        torch.testing.assert_close(again["state_dict"][name], value, rtol=0, atol=0, msg=name)


def test_refuses_a_used_output_folder_and_bad_options(tmp_path, capsys):
    out = tmp_path / "used"
    out.mkdir()
    (out / "keep.txt").write_text("previous")
    assert main(["train", *_TINY, "--steps", "1", "--out", str(out)]) == 2
    assert "--out" in capsys.readouterr().err
    assert (out / "keep.txt").read_text() == "previous"
    assert main(["train", *_TINY, "--resume", str(tmp_path / "none.ckpt"),
                 "--out", str(tmp_path / "x")]) == 2
    assert "--resume" in capsys.readouterr().err
    with pytest.raises(SystemExit) as error:
        main(["train", "--steps", "0"])
    assert error.value.code == 2


def test_train_on_a_spin_npz(tmp_path):
    from tests.training.test_spin_data import _write

    root = tmp_path / "spin"
    root.mkdir()
    npz, _ = _write(root)
    out = tmp_path / "run"
    assert main(["train", "--body", "synthetic", "--npz", str(npz), "--image-root", str(root),
                 "--val-npz", str(npz), "--image-size", "32", "--steps", "2",
                 "--groups-per-batch", "1", "--joints3d-weight", "1", "--out", str(out)]) == 0
    report = _results(out)
    assert report["updates"] == 2 and report["source"].startswith("SPIN npz")
    assert report["validation"]["val/pa_mpjpe"] > 0


@pytest.mark.parametrize(("option", "sizes"), [([], [1, 1, 5, 5]),
                                               (["--frames-per-group", "all"], [1, 1, 12]),
                                               (["--npz-groups", "folder"], [2, 5, 5])])
def test_train_batches_windows_of_clips_never_a_whole_folder(tmp_path, monkeypatch, option,
                                                             sizes):
    """A Human3.6M clip of 12 frames and two COCO photos: windows of 5 frames of the
    clip and each photo alone (by folder, the clip and the two photos of different
    people were each one group, and every batch a whole group)."""
    from kornia_tpose.training.commands import train as train_command
    from kornia_tpose.training.data.sampler import GroupBatchSampler
    from tests.training.test_spin_groups import _write_npz

    seen = []

    class Recording(GroupBatchSampler):
        def __iter__(self):
            for batch in super().__iter__():
                seen.append(len(batch))
                yield batch

    monkeypatch.setattr(train_command, "GroupBatchSampler", Recording)
    names = [f"images/S1_Walking.54138969_{f:06d}.jpg" for f in range(1, 61, 5)]
    names += ["train2014/COCO_train2014_000000000036.jpg",
              "train2014/COCO_train2014_000000000049.jpg"]
    root = tmp_path / "spin"
    npz = _write_npz(root, names)
    out = tmp_path / "run"
    steps = len(sizes)
    assert main(["train", "--body", "synthetic", "--npz", str(npz), "--image-root", str(root),
                 "--image-size", "16", "--steps", str(steps), "--groups-per-batch", "1",
                 *option, "--out", str(out)]) == 0
    assert sorted(seen[:steps]) == sizes
    report = _results(out)
    folders = "--npz-groups" in option  # the two photos' folder is one group then
    assert ("one clip per folder" if folders else "Human3.6M clips") in report["source"]
    assert folders or "every other image alone" in report["source"]
    # as the checkpoints say
    assert report["frames_per_group"] == ("all" if "--frames-per-group" in option else 5)
    assert report["body_option"] == "synthetic"  # what --body to rebuild it with


def test_train_keeps_a_data_folders_instants_whole_with_their_extrinsics(tmp_path,
                                                                         monkeypatch, capsys):
    """A 12-frame clip and a 7-view calibrated instant: windows of 5 frames of the clip
    and the instant whole (before, the folder format could not say that a group is an
    instant, and the instant was cut into one window of 5 views); the views' extrinsics
    reach the batches, in view order."""
    from scipy.spatial.transform import Rotation

    from kornia_tpose.training.commands import train as train_command
    from kornia_tpose.training.data.folder import write_folder
    from kornia_tpose.training.data.sampler import GroupBatchSampler

    g = torch.Generator().manual_seed(0)
    count = 12 + 7
    group = torch.tensor([0] * 12 + [1] * 7)
    frame = torch.tensor(list(range(12)) + [3] * 7)
    view = torch.tensor([-1] * 12 + [6, 5, 4, 3, 2, 1, 0])  # listed in reverse
    transforms = torch.eye(4).repeat(count, 1, 1)
    turns = Rotation.from_euler("y", [[0.3 * int(v)] for v in view]).as_matrix()
    transforms[:, :3, :3] = torch.from_numpy(turns).float()
    transforms[:, 2, 3] = 3.0
    folder = write_folder(tmp_path / "data", torch.rand(count, 3, 16, 16, generator=g),
                          torch.rand(count, 24, 2, generator=g) * 1.2 - 0.6,
                          torch.ones(count, 24), group, frame,
                          torch.randn(count, 24, 3, generator=g) * 0.3, view=view)
    sizes, batches = [], []

    class Recording(GroupBatchSampler):
        def __iter__(self):
            for batch in super().__iter__():
                sizes.append(len(batch))
                yield batch

    collate = train_command.collate_samples

    def recording_collate(samples):
        batches.append(collate(samples))
        return batches[-1]

    monkeypatch.setattr(train_command, "GroupBatchSampler", Recording)
    run = tmp_path / "run"
    assert main(["train", "--body", "synthetic", "--data", str(folder), "--image-size", "16",
                 "--steps", "3", "--groups-per-batch", "1", "--out", str(run)]) == 0
    assert sorted(sizes[:3]) == [5, 5, 7]
    # the same with calibrated views: their extrinsics reach the batches of the instant
    calibrated = tmp_path / "calibrated"
    data = [torch.rand(7, 3, 16, 16, generator=g), torch.rand(7, 24, 2, generator=g) - 0.5,
            torch.ones(7, 24), group[12:], frame[12:], None]
    write_folder(calibrated, *data, view=view[12:], extrinsics=transforms[12:])
    monkeypatch.setattr(train_command, "collate_samples", recording_collate)
    capsys.readouterr()
    assert main(["train", "--body", "synthetic", "--data", str(calibrated), "--image-size",
                 "16", "--steps", "1", "--groups-per-batch", "1", "--mesh-weight", "1",
                 "--out", str(tmp_path / "run2")]) == 0
    assert "--mesh-weight" not in capsys.readouterr().err  # instants: no warning
    batch = batches[0]
    assert batch.has_extrinsics.all() and len(batch.group) == 7
    order = torch.tensor([6, 5, 4, 3, 2, 1, 0])  # the views sorted: camera 0 first
    torch.testing.assert_close(batch.extrinsics, transforms[12:][order], rtol=0, atol=1e-6)


def test_mesh_weight_on_clips_warns(tmp_path, capsys):
    """Mesh consistency compares a group's meshes as one moment; on a clip's frames
    (different poses) it pulls them together, without a word before."""
    folder = _write_folder(tmp_path / "clips", seed=1)  # 2 clips of 3 frames
    assert main(["train", "--body", "synthetic", "--data", str(folder), "--image-size", "8",
                 "--steps", "1", "--groups-per-batch", "1", "--mesh-weight", "1",
                 "--out", str(tmp_path / "run")]) == 0
    err = capsys.readouterr().err
    assert ("kornia-tpose train: warning: --mesh-weight 1: mesh consistency compares a "
            "group's meshes as one moment (the views of an instant), but 2 groups of the "
            "training data are clips" in err), err


def test_smpl_weight_needs_a_body_of_smpls_parameters(tmp_path, capsys, monkeypatch):
    """SPIN's SMPL fits (24 rotations, 10 betas) with a body of 6 shape parameters (Anny,
    `--body auto`'s usual choice): the run started and failed at its first step with
    "gt_betas: expected shape (B=10, K=6)", naming neither option."""
    from kornia_tpose.body.synthetic import synthetic_smpl
    from kornia_tpose.training.commands import train as train_command
    from tests.training.test_spin_data import _write

    real_load_body = train_command.load_body

    def six_betas(kind, *args, **kwargs):
        body, layout, _ = real_load_body("synthetic")
        return synthetic_smpl(num_betas=6), layout, "six-betas"

    root = tmp_path / "spin"
    root.mkdir()
    npz, _ = _write(root)  # with pose (72) and shape (10)
    monkeypatch.setattr(train_command, "load_body", six_betas)
    argv = ["train", "--npz", str(npz), "--image-root", str(root), "--image-size", "16",
            "--steps", "1", "--groups-per-batch", "1", "--smpl-weight", "1"]
    assert main([*argv, "--out", str(tmp_path / "run")]) == 2
    line = capsys.readouterr().err.strip().splitlines()[-1]
    assert (f"--smpl-weight: SPIN's SMPL fits (--npz {npz}: 24 joint rotations and 10 betas) "
            "need a body of SMPL's parameters, got --body auto (six-betas), with 24 joints "
            "and 6 shape parameters; use --body smpl (--smpl-path), or --smpl-weight 0"
            in line), line
    assert not (tmp_path / "run").exists()
    # without the SMPL term the same data and body train
    assert main([*argv[:-2], "--out", str(tmp_path / "keypoints")]) == 0


def test_npz_groups_needs_an_npz(tmp_path, capsys):
    assert main(["train", *_TINY, "--steps", "1", "--npz-groups", "folder",
                 "--out", str(tmp_path / "run")]) == 2
    assert "--npz-groups: groups the images of --npz" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["train", "--frames-per-group", "0"])
    assert "expected an integer >= 1 or 'all'" in capsys.readouterr().err


def test_a_val_npz_without_3d_joints_is_refused(tmp_path, capsys):
    """Validation scores 3D joints: a ``--val-npz`` without ``S`` is refused by name, as
    ``--val-data`` without joints3d is (it trained, with ``"validation": {}``)."""
    from tests.training.test_spin_data import _write

    root = tmp_path / "spin"
    root.mkdir()
    npz, _ = _write(root)
    val_root = tmp_path / "val"
    val_root.mkdir()
    val, _ = _write(val_root, with_3d=False)
    out = tmp_path / "run"
    assert main(["train", "--body", "synthetic", "--npz", str(npz), "--image-root", str(root),
                 "--val-npz", str(val), "--image-size", "32", "--steps", "1",
                 "--groups-per-batch", "1", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "--val-npz" in err and "'S'" in err, err
    assert not out.exists()


def test_devices_ask_lightning_for_ddp(tmp_path, monkeypatch):
    """``--devices N`` runs Lightning's DDP strategy with N processes (the 2-process run
    itself is tests/training/test_ddp.py's); one device stays a plain Trainer."""
    import pytorch_lightning as pl

    from kornia_tpose.training.commands import train as train_command

    seen = {}

    class Stop(Exception):
        pass

    class Recorder(pl.Trainer):
        def __init__(self, **kwargs):
            seen.update(kwargs)
            raise Stop

    monkeypatch.setattr(train_command.pl, "Trainer", Recorder)
    with pytest.raises(Stop):
        main(["train", *_TINY, "--steps", "1", "--devices", "2", "--device", "cpu",
              "--out", str(tmp_path / "ddp")])
    assert seen["strategy"] == "ddp" and seen["devices"] == 2
    assert seen["accelerator"] == "cpu" and seen["use_distributed_sampler"] is False
    seen.clear()
    with pytest.raises(Stop):
        main(["train", *_TINY, "--steps", "1", "--device", "cpu",
              "--out", str(tmp_path / "one")])
    assert "strategy" not in seen and seen["devices"] == 1


def test_devices_refuse_an_indexed_device(tmp_path, capsys):
    assert main(["train", *_TINY, "--devices", "2", "--device", "cpu:0",
                 "--out", str(tmp_path / "x")]) == 2
    assert "--devices 2" in capsys.readouterr().err


def test_texture_and_prior_options_reach_the_module(tmp_path, monkeypatch, capsys):
    from kornia_tpose.training.commands import train as train_command

    seen = {}

    class Stop(Exception):
        pass

    class Recorder(train_command.TexturePoseModule):
        def __init__(self, *args, **kwargs):
            seen["config"] = kwargs["config"]
            raise Stop

    monkeypatch.setattr(train_command, "TexturePoseModule", Recorder)
    with pytest.raises(Stop):
        main(["train", *_TINY, "--steps", "1", "--texture-blur", "1.5", "--texture-start", "3",
              "--adversarial-iterations", "all", "--out", str(tmp_path / "a")])
    assert seen["config"].texture_blur == 1.5 and seen["config"].texture_start == 3
    assert seen["config"].adversarial_iterations == "all"
    with pytest.raises(Stop):
        main(["train", *_TINY, "--steps", "1", "--out", str(tmp_path / "b")])
    assert seen["config"].texture_blur == 0.0 and seen["config"].texture_start == 0
    assert seen["config"].adversarial_iterations == "final"
    for bad in (["--texture-blur", "-1"], ["--texture-start", "-2"],
                ["--adversarial-iterations", "every"]):
        with pytest.raises(SystemExit) as error:
            main(["train", *_TINY, *bad, "--out", str(tmp_path / "c")])
        assert error.value.code == 2
        assert bad[0] in capsys.readouterr().err


def test_every_loss_weight_option_reaches_its_term():
    """Each ``--<term>-weight`` of ``kornia-tpose train`` sets that term's weight, only it."""
    from kornia_tpose.cli import build_parser
    from kornia_tpose.training.commands.train import _weights

    parser = build_parser()
    default = _weights(parser.parse_args(["train"])).as_dict()
    for term in ("keypoints", "texture", "shape", "mesh", "adversarial", "joints3d", "smpl",
                 "silhouette"):
        weights = _weights(parser.parse_args(["train", f"--{term}-weight", "0.25"])).as_dict()
        assert weights[term] == 0.25
        assert {k: v for k, v in weights.items() if k != term} == {
            k: v for k, v in default.items() if k != term}


def _recording_module(monkeypatch):
    """Make the train command's module record itself in the returned list."""
    from kornia_tpose.training.commands import train as train_command

    built = []

    class Recorder(train_command.TexturePoseModule):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            built.append(self)

    monkeypatch.setattr(train_command, "TexturePoseModule", Recorder)
    return built


def _own_weights(state_dict):
    return {k: v for k, v in state_dict.items() if not k.startswith("body.")}


def test_last_checkpoint_holds_the_final_weights_and_resumes_exactly(tmp_path, monkeypatch):
    """``--steps`` not a multiple of ``--checkpoint-every``: ``last.ckpt`` still holds the
    final weights (those whose validation results.json reports), and resuming from it
    (taken in the middle of an epoch, at the end of the run) goes on as an uninterrupted
    run of more steps."""
    from kornia_tpose.training.lightning.module import TexturePoseModule
    from kornia_tpose.training.lightning.protocol import make_regressor

    built = _recording_module(monkeypatch)
    out = tmp_path / "run"
    assert main(["train", *_TINY, "--steps", "3", "--checkpoint-every", "2", "--lr", "0.002",
                 "--seed", "5", "--out", str(out)]) == 0
    module = built[-1]
    report = _results(out)
    last = out / "checkpoints" / "last.ckpt"
    assert report["checkpoint"] == str(last)
    saved = torch.load(last, weights_only=True)
    assert saved["global_step"] == module.trainer_steps(3) == module.global_step
    final = _own_weights(module.state_dict())
    assert set(saved["state_dict"]) == set(final)
    for name, value in final.items():
        torch.testing.assert_close(saved["state_dict"][name], value, rtol=0, atol=0, msg=name)
    # the configuration is in results.json
    assert {k: report[k] for k in ("lr", "steps", "seed", "groups_per_batch", "image_size",
                                   "checkpoint_every")} == {
        "lr": 0.002, "steps": 3, "seed": 5, "groups_per_batch": 2, "image_size": 32,
        "checkpoint_every": 2}
    assert report["validation_source"].startswith("synthetic benchmark")
    # the documented way back to the regressor: make_regressor and load_for_inference
    body = module.body
    loaded = TexturePoseModule.load_for_inference(
        last, regressor=make_regressor(report["regressor"], body)[0], body=body)
    for name, value in module.regressor.state_dict().items():
        torch.testing.assert_close(loaded.regressor.state_dict()[name], value, rtol=0, atol=0)

    # resuming from last.ckpt (3 updates: inside the first epoch, of 4 batches) to 6
    # updates ends where an uninterrupted 6-update run ends
    assert main(["train", *_TINY, "--steps", "6", "--checkpoint-every", "2", "--lr", "0.002",
                 "--seed", "5", "--out", str(out), "--resume", str(last)]) == 0
    resumed = _own_weights(built[-1].state_dict())
    whole = tmp_path / "whole"
    assert main(["train", *_TINY, "--steps", "6", "--checkpoint-every", "2", "--lr", "0.002",
                 "--seed", "5", "--out", str(whole)]) == 0
    uninterrupted = _own_weights(built[-1].state_dict())
    assert _results(out)["validation"] == _results(whole)["validation"]
    for name, value in uninterrupted.items():
        torch.testing.assert_close(resumed[name], value, rtol=0, atol=0, msg=name)


def _write_folder(root, seed, groups=2, frames=3):
    """A data folder (annotations.json + images) with 24 keypoints and 3D joints."""
    import cv2
    import numpy as np

    rng = np.random.default_rng(seed)
    (root / "images").mkdir(parents=True)
    entries = []
    for g in range(groups):
        for f in range(frames):
            name = f"images/{g}_{f}.png"
            cv2.imwrite(str(root / name), (rng.random((24, 24, 3)) * 255).astype(np.uint8))
            keypoints = np.c_[rng.uniform(2, 22, (24, 2)), np.ones(24)]
            entries.append({"image": name, "group": g, "frame": f,
                            "keypoints": keypoints.tolist(),
                            "joints3d": (rng.normal(size=(24, 3)) * 0.3).tolist()})
    (root / "annotations.json").write_text(json.dumps(entries))
    return root


def _train_args(argv, val_data=None):
    """``kornia-tpose train`` arguments as the command line gives them."""
    from kornia_tpose.cli import build_parser

    extra = [] if val_data is None else ["--val-data", val_data]
    return build_parser().parse_args(["train", *argv, *extra])


def test_a_data_folder_validates_on_val_data_only(tmp_path, monkeypatch):
    """``--data`` never reports the training samples' error as validation: without
    ``--val-data`` there is no validation (results.json says so); with it, the scores are
    those of the --val-data folder."""
    from kornia_tpose.metrics.mpjpe import mpjpe, pa_mpjpe
    from kornia_tpose.training.commands.train import run_train
    from kornia_tpose.training.data.datamodule import folder_samples

    train = _write_folder(tmp_path / "train", seed=1)
    val = _write_folder(tmp_path / "val", seed=2)
    common = ["--body", "synthetic", "--data", str(train), "--image-size", "16", "--steps", "2",
              "--groups-per-batch", "1", "--texture-weight", "0", "--adversarial-weight", "0"]
    built = _recording_module(monkeypatch)
    assert run_train(_train_args([*common, "--out", str(tmp_path / "a")])) == 0
    report = _results(tmp_path / "a")
    assert report["validation"] == {}
    assert report["validation_source"].startswith("none")
    assert "--val-data" in report["validation_source"]

    assert run_train(_train_args([*common, "--out", str(tmp_path / "b")], str(val))) == 0
    report = _results(tmp_path / "b")
    assert report["validation_source"] == f"data folder {val}"
    module = built[-1].eval()
    samples, _, _ = folder_samples(val, 16)
    batch = collate_samples(samples)
    with torch.no_grad():
        joints = module.body(**module.body_parameters(module.predict(batch)).body_kwargs()).joints
    # the validation folder's error, not the training folder's
    want = {"val/mpjpe": float(mpjpe(joints, batch.joints3d, root=0)),
            "val/pa_mpjpe": float(pa_mpjpe(joints, batch.joints3d))}
    assert report["validation"] == pytest.approx(want, rel=1e-5)
    samples, _, _ = folder_samples(train, 16)
    batch = collate_samples(samples)
    with torch.no_grad():
        joints = module.body(**module.body_parameters(module.predict(batch)).body_kwargs()).joints
    assert report["validation"]["val/mpjpe"] != pytest.approx(
        float(mpjpe(joints, batch.joints3d, root=0)), rel=1e-3)


def test_val_data_refuses_what_it_cannot_validate(tmp_path, capsys):
    from kornia_tpose.training.commands.train import run_train

    train = _write_folder(tmp_path / "train", seed=1)
    no3d = tmp_path / "no3d"
    _write_folder(no3d, seed=3)
    entries = json.loads((no3d / "annotations.json").read_text())
    for entry in entries:
        del entry["joints3d"]
    (no3d / "annotations.json").write_text(json.dumps(entries))
    with pytest.raises(ValueError, match=r"^--val-data: .* has no joints3d"):
        run_train(_train_args(["--body", "synthetic", "--data", str(train), "--image-size",
                               "16", "--out", str(tmp_path / "a")], str(no3d)))
    with pytest.raises(ValueError, match=r"^--val-data: validates a --data FOLDER run"):
        run_train(_train_args([*_TINY, "--out", str(tmp_path / "b")], str(train)))


def test_the_documented_recipe_loads_a_train_checkpoint_to_go_on_training(tmp_path,
                                                                          monkeypatch):
    """The training page's load_from_checkpoint recipe for a ``kornia-tpose train`` run
    (texture weight and adversarial prior, the defaults): the module it rebuilds has the
    run's mapper, weights and discriminator, so its losses on a batch are the run's."""
    from kornia_tpose.models import PoseShapeDiscriminator
    from kornia_tpose.training.commands.demo import load_body
    from kornia_tpose.training.data.dataset import PoseSample
    from kornia_tpose.training.lightning.module import TexturePoseModule
    from kornia_tpose.training.lightning.protocol import (
        make_mapper,
        make_real_poses,
        make_regressor,
    )

    built = _recording_module(monkeypatch)
    out = tmp_path / "run"
    assert main(["train", *_TINY, "--steps", "1", "--out", str(out)]) == 0
    trained = built[-1]
    assert trained.mapper is not None and trained.discriminator is not None
    report = _results(out)
    body, layout, _ = load_body("synthetic", cache=tmp_path / "cache")
    module = TexturePoseModule.load_from_checkpoint(
        out / "checkpoints" / "last.ckpt",
        regressor=make_regressor(report["regressor"], body)[0],
        body=body,
        mapper=make_mapper(body, layout),
        discriminator=PoseShapeDiscriminator(body.num_joints - 1, body.num_betas),
        real_poses=make_real_poses(body, report["seed"]))
    # the run's mapper: the same texels of the same faces
    for name in ("faces", "texel_index", "texel_faces", "texel_bary"):
        torch.testing.assert_close(getattr(module.mapper, name),
                                   getattr(trained.mapper, name), rtol=0, atol=0, msg=name)
    for name, value in trained.discriminator.state_dict().items():
        torch.testing.assert_close(module.discriminator.state_dict()[name], value,
                                   rtol=0, atol=0, msg=name)
    rng = torch.Generator().manual_seed(0)
    batch = collate_samples([
        PoseSample(torch.rand(3, 32, 32, generator=rng), group=0, frame=f,
                   keypoints=torch.rand(24, 2, generator=rng) * 1.6 - 0.8,
                   keypoint_confidence=torch.ones(24)) for f in range(3)])
    trained.eval()
    module.eval()
    with torch.no_grad():
        want, _ = trained.loss(batch)
        got, _ = module.loss(batch)
    assert "texture" in want.terms and "adversarial" in want.terms
    assert set(got.terms) == set(want.terms)
    for name, value in want.terms.items():
        torch.testing.assert_close(got.terms[name], value, rtol=0, atol=0, msg=name)


# ------------------------------------------------------------ resuming, --out and failures
#: The smallest run (a few seconds on the CPU).
_SMALL = ["--body", "synthetic", "--subjects", "1", "--image-size", "8", "--groups-per-batch",
          "1", "--checkpoint-every", "1"]


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    """An output folder of a 2-update run (checkpoints after 1 and 2 updates)."""
    out = tmp_path_factory.mktemp("finished") / "run"
    assert main(["train", *_SMALL, "--steps", "2", "--out", str(out)]) == 0
    return out


_snapshot = folder_snapshot
_error_line = train_error_line


@pytest.fixture
def no_body(monkeypatch):
    """Fail the test when the command gets as far as building the body."""
    from kornia_tpose.training.commands import train as train_command

    def refuse(*args, **kwargs):
        raise AssertionError("the body must not be built")

    monkeypatch.setattr(train_command, "load_body", refuse)


def test_resume_goes_into_the_runs_own_folder_or_a_new_one(finished_run, tmp_path, capsys,
                                                          no_body):
    last = finished_run / "checkpoints" / "last.ckpt"
    other = tmp_path / "other"
    other.mkdir()
    (other / "my_notes.txt").write_text("mine")
    (other / "results.json").write_text("{}")
    before = _snapshot(other)
    assert main(["train", *_SMALL, "--steps", "3", "--resume", str(last),
                 "--out", str(other)]) == 2
    line = _error_line(capsys)
    assert line.startswith(f"kornia-tpose train: error: --out: expected the folder of the "
                           f"run --resume {last} belongs to ({finished_run}), or a new or "
                           f"empty one, got {other}, which holds my_notes.txt, results.json")
    assert _snapshot(other) == before
    # the checkpoints folder itself is not the run's folder either
    assert main(["train", *_SMALL, "--steps", "3", "--resume", str(last),
                 "--out", str(finished_run / "checkpoints")]) == 2
    assert "--out: expected the folder of the run" in _error_line(capsys)


def test_a_used_folder_names_a_checkpoint_that_exists(finished_run, capsys, no_body):
    assert main(["train", *_SMALL, "--steps", "2", "--out", str(finished_run)]) == 2
    line = _error_line(capsys)
    assert line.startswith(f"kornia-tpose train: error: --out: expected a new or empty "
                           f"folder, got {finished_run}, which holds checkpoints/, ")
    hint = line.removesuffix(" to go on with the run there").split(", or --resume ")[-1]
    assert hint == str(finished_run / "checkpoints" / "last.ckpt")  # the newest
    assert torch.load(hint, weights_only=True)["global_step"] > 0


@pytest.mark.parametrize("options, expected", [
    (["--lr", "0.5"], "--lr: expected the values of the run that wrote --resume {last} "
     "(--lr 0.001), got --lr 0.5"),
    (["--adversarial-weight", "0", "--texture-weight", "2"],
     "--texture-weight, --adversarial-weight: expected the values of the run that wrote "
     "--resume {last} (--texture-weight 1 --adversarial-weight 0.01), got --texture-weight 2 "
     "--adversarial-weight 0"),
    (["--regressor", "image"], "--regressor: expected the values of the run that wrote "
     "--resume {last} (--regressor keypoints), got --regressor image"),
    (["--steps", "1"], "--steps: expected at least the 2 regressor updates that --resume "
     "{last} has done"),
])
def test_resume_refuses_options_it_would_ignore(finished_run, tmp_path, capsys, no_body,
                                               options, expected):
    last = finished_run / "checkpoints" / "last.ckpt"
    argv = ["train", *_SMALL, "--steps", "3", "--resume", str(last),
            "--out", str(tmp_path / "new"), *options]
    assert main(argv) == 2
    line = _error_line(capsys)
    assert line.startswith("kornia-tpose train: error: " + expected.format(last=last)), line
    assert not (tmp_path / "new").exists()


@pytest.mark.parametrize("damage", ["text", "truncated", "folder", "not_a_run"])
def test_a_bad_resume_file_is_named(finished_run, tmp_path, capsys, no_body, damage):
    bad = tmp_path / "bad.ckpt"
    if damage == "text":
        bad.write_text("not a checkpoint\n" * 20)
    elif damage == "truncated":
        bad.write_bytes((finished_run / "checkpoints" / "last.ckpt").read_bytes()[:100000])
    elif damage == "folder":
        bad.mkdir()
    else:
        torch.save({"state_dict": {}}, bad)
    assert main(["train", *_SMALL, "--steps", "3", "--resume", str(bad),
                 "--out", str(tmp_path / "new")]) == 2
    line = _error_line(capsys)
    assert line.startswith(f"kornia-tpose train: error: --resume: expected a checkpoint "
                           f"{'file' if damage == 'folder' else 'written by kornia-tpose train'}"
                           f", got {bad}"), line


def test_an_output_path_that_is_a_file(tmp_path, capsys, no_body):
    out = tmp_path / "file"
    out.write_text("x")
    assert main(["train", *_SMALL, "--steps", "1", "--out", str(out)]) == 2
    assert _error_line(capsys) == (f"kornia-tpose train: error: --out: expected a folder, "
                                   f"got {out}, which is a file")
    assert out.read_text() == "x"


def test_data_errors_name_the_option(tmp_path, capsys):
    root = tmp_path / "root"
    root.write_text("a file")
    i = _SMALL.index("--subjects")
    small = _SMALL[:i] + _SMALL[i + 2:]  # --subjects is the synthetic benchmark's: refused
    assert main(["train", *small, "--steps", "1", "--npz", str(tmp_path / "none.npz"),
                 "--image-root", str(tmp_path), "--out", str(tmp_path / "a")]) == 2
    assert _error_line(capsys).startswith("kornia-tpose train: error: --npz: ")
    assert main(["train", *small, "--steps", "1", "--data", str(tmp_path / "none"),
                 "--out", str(tmp_path / "b")]) == 2
    assert _error_line(capsys).startswith("kornia-tpose train: error: --data: ")
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()


def test_divergence_names_the_learning_rate_and_leaves_no_log(tmp_path, capsys):
    out = tmp_path / "nested" / "run"
    assert main(["train", *_SMALL, "--checkpoint-every", "1000", "--steps", "3", "--lr", "1e30",
                 "--out", str(out)]) == 2
    line = _error_line(capsys)
    assert line.startswith("kornia-tpose train: error: training diverged with --lr 1e+30: "
                           "non-finite values after "), line
    assert line.endswith("lower --lr; no checkpoint written"), line
    # no lightning_logs/version_0/hparams.yaml that would make the rerun refuse the folder
    assert not (tmp_path / "nested").exists()


#: The child: ``kornia-tpose train`` stopped, inside Lightning's ``fit``, at its first
#: training step (``start``: no checkpoint yet) or at the end of its training (``end``:
#: after the periodic checkpoints, before ``last.ckpt`` is rewritten) until a signal
#: comes; it marks the moment with a file.
_STOPPED_TRAIN = r"""
import signal, sys, time
signal.signal(signal.SIGINT, signal.default_int_handler)
from kornia_tpose import cli
from kornia_tpose.training.commands import train

stage, marker = sys.argv[1], sys.argv[2]

def stop(*args, **kwargs):
    open(marker, "w").close()
    time.sleep(120)
    raise AssertionError("no signal came")

if stage == "start":
    train.TexturePoseModule.training_step = stop
else:
    train._FinalCheckpoint.on_train_end = stop
sys.exit(cli.main(sys.argv[3:]))
"""


@pytest.mark.parametrize("signum, stage", [("SIGINT", "end"), ("SIGTERM", "start")])
def test_an_interruption_names_the_last_checkpoint(tmp_path, signum, stage):

    out, marker = tmp_path / "run", tmp_path / "stopped"
    argv = ["train", *_SMALL, "--steps", "2", "--out", str(out)]
    returncode, stdout, err = interrupt_when_marked(_STOPPED_TRAIN, [stage, str(marker), *argv],
                                                    marker, signum)
    word, status = {"SIGTERM": ("terminated", 143), "SIGINT": ("interrupted", 130)}[signum]
    assert returncode == status, err
    lines = [ln[ln.index("kornia-tpose train:"):] for ln in err.splitlines()
             if "kornia-tpose train:" in ln]
    assert "Traceback" not in err and len(lines) == 1, err
    if stage == "end":
        prefix = f"kornia-tpose train: {word}; the last checkpoint is "
        assert lines[0].startswith(prefix), lines[0]
        last = lines[0].removeprefix(prefix).split(" ")[0]
        assert lines[0] == f"{prefix}{last} (go on with --resume {last})"
        assert Path(last).parent == out / "checkpoints"
        assert torch.load(last, weights_only=True)["global_step"] > 0
        assert not (out / ".kornia-tpose-train.lock").exists()  # the claim ends with it
    else:
        assert lines[0] == f"kornia-tpose train: {word}; no checkpoint written"
        assert not out.exists()
