"""``kornia-tpose train --resume`` and ``--out``: what a resumed or a concurrent run refuses.

An older checkpoint resumed into its run's folder, other data options or seed than the
checkpoint's, synthetic-only options with other data, a checkpoint of NaN weights, and a
folder another running ``train`` has claimed.
"""

import json
import os
import socket
import subprocess
import sys

import pytest
import torch

pytest.importorskip("pytorch_lightning")

from kornia_tpose.cli import main  # noqa: E402
from tests.cli_run import folder_snapshot, train_error_line  # noqa: E402

#: The smallest run (a few seconds on the CPU), as test_train_command's.
_SMALL = ["--body", "synthetic", "--subjects", "1", "--image-size", "8", "--groups-per-batch",
          "1", "--checkpoint-every", "1"]
_LOCK = ".kornia-tpose-train.lock"


@pytest.fixture(scope="module")
def run4(tmp_path_factory):
    """An output folder of a 4-update run, a checkpoint after each update."""
    out = tmp_path_factory.mktemp("run4") / "run"
    assert main(["train", *_SMALL, "--steps", "4", "--out", str(out)]) == 0
    return out


_snapshot = folder_snapshot
_error_line = train_error_line


class _Stop(Exception):
    pass


@pytest.fixture
def stop_at_body(monkeypatch):
    """Stop the command (``_Stop``) when it gets as far as building the body."""
    from kornia_tpose.training.commands import train as train_command

    seen = {}

    def stop(*args, **kwargs):
        out = seen.get("out")
        if out is not None:
            lock = out / _LOCK
            seen["lock"] = lock.read_text() if lock.exists() else None
        raise _Stop

    monkeypatch.setattr(train_command, "load_body", stop)
    return seen


def test_a_run_leaves_no_lock_and_records_its_data_options(run4):
    assert not (run4 / _LOCK).exists()
    saved = torch.load(run4 / "checkpoints" / "last.ckpt", weights_only=True)
    assert saved["kornia_tpose_train_options"] == {
        "data": "synthetic", "image_size": 8, "groups_per_batch": 1, "frames_per_group": 5,
        "npz_groups": "auto", "seed": 0, "subjects": 1, "views": 1, "grouping": "clip"}


def test_an_older_checkpoint_into_its_own_folder_is_refused(run4, capsys, stop_at_body):
    before = _snapshot(run4)
    older = run4 / "checkpoints" / "epoch=0-updates=2.ckpt"
    assert older.is_file()
    assert main(["train", *_SMALL, "--steps", "6", "--out", str(run4),
                 "--resume", str(older)]) == 2
    line = _error_line(capsys)
    folder = run4 / "checkpoints"
    newer = sorted(p.name for p in folder.iterdir()
                   if p.name != older.name and p.name not in ("epoch=0-updates=1.ckpt",))
    assert line.startswith(f"kornia-tpose train: error: --resume: expected the newest "
                           f"checkpoint of the run in --out {run4}, got {older} (2 updates), "
                           f"and {folder} holds newer ones: "), line
    for name in newer:  # updates=3, updates=4 and last.ckpt (4)
        assert name in line, (name, line)
    assert "epoch=0-updates=1.ckpt" not in line
    assert f"(--resume {folder / 'last.ckpt'})" in line and "another --out" in line
    assert _snapshot(run4) == before


@pytest.mark.parametrize("options, expected", [
    (["--image-size", "16"], "--image-size: expected the values of the run that wrote "
     "--resume {last} (--image-size 8), got --image-size 16"),
    (["--groups-per-batch", "2", "--seed", "3"], "--groups-per-batch, --seed: expected the "
     "values of the run that wrote --resume {last} (--groups-per-batch 1 --seed 0), got "
     "--groups-per-batch 2 --seed 3"),
    (["--frames-per-group", "3"], "--frames-per-group: expected the values of the run that "
     "wrote --resume {last} (--frames-per-group 5), got --frames-per-group 3"),
    # instants are whole windows: the window changes with the grouping
    (["--subjects", "2", "--views", "2", "--grouping", "instant"], "--frames-per-group, "
     "--subjects, --views, --grouping: expected the values of the run that wrote --resume "
     "{last} (--frames-per-group 5 --subjects 1 --views 1 --grouping clip), got "
     "--frames-per-group all (its default) --subjects 2 --views 2 --grouping instant"),
    (["--data", "{tmp}"], "--data, --npz: expected the data source of the run that wrote "
     "--resume {last} (the synthetic benchmark), got --data {tmp}"),
])
def test_resume_refuses_other_data_options_and_seed(run4, tmp_path, capsys, stop_at_body,
                                                    options, expected):
    last = run4 / "checkpoints" / "last.ckpt"
    options = [o.format(tmp=tmp_path) for o in options]
    base = _SMALL if "--data" not in options else [
        "--body", "synthetic", "--image-size", "8", "--groups-per-batch", "1"]
    assert main(["train", *base, "--steps", "6", "--resume", str(last),
                 "--out", str(tmp_path / "new"), *options]) == 2
    line = _error_line(capsys)
    assert line.startswith("kornia-tpose train: error: "
                           + expected.format(last=last, tmp=tmp_path)), line
    assert not (tmp_path / "new").exists()


def test_a_checkpoint_without_recorded_options_warns(run4, tmp_path, capsys, stop_at_body):
    saved = torch.load(run4 / "checkpoints" / "last.ckpt", weights_only=True)
    del saved["kornia_tpose_train_options"]
    old = tmp_path / "old.ckpt"
    torch.save(saved, old)
    with pytest.raises(_Stop):  # the check goes on to the body: not refused
        main(["train", *_SMALL, "--steps", "6", "--seed", "3", "--resume", str(old),
              "--out", str(tmp_path / "new")])
    err = capsys.readouterr().err
    assert (f"kornia-tpose train: warning: --resume {old} records no data options or seed"
            in err), err
    assert ("--image-size, --groups-per-batch, --frames-per-group, --npz-groups, --seed"
            in err)
    assert "it goes on with whole groups (--frames-per-group all), as they did" in err


def test_a_checkpoint_recording_fewer_options_warns(run4, tmp_path, capsys, stop_at_body):
    # written before --frames-per-group and --npz-groups were recorded: resumed with
    # other windows and not a word (the record was compared key by key)
    saved = torch.load(run4 / "checkpoints" / "last.ckpt", weights_only=True)
    del saved["kornia_tpose_train_options"]["frames_per_group"]
    del saved["kornia_tpose_train_options"]["npz_groups"]
    old = tmp_path / "old.ckpt"
    torch.save(saved, old)
    with pytest.raises(_Stop):  # not refused: the check goes on to the body
        main(["train", *_SMALL, "--steps", "6", "--resume", str(old),
              "--out", str(tmp_path / "new")])
    err = capsys.readouterr().err
    assert (f"kornia-tpose train: warning: --resume {old} records no --frames-per-group, "
            "--npz-groups (written by an earlier version" in err), err
    assert "it goes on with whole groups (--frames-per-group all), as they did" in err


@pytest.mark.parametrize("option", [["--views", "2"], ["--subjects", "3"],
                                    ["--grouping", "instant", "--views", "2"]])
def test_synthetic_options_are_refused_with_a_data_folder(tmp_path, capsys, stop_at_body,
                                                          option):
    folder = tmp_path / "folder"
    argv = ["train", "--body", "synthetic", "--data", str(folder), "--steps", "1",
            "--out", str(tmp_path / "out"), *option]
    assert main(argv) == 2
    line = _error_line(capsys)
    names = [o for o in option if o.startswith("--")]
    given = " ".join(option[::-1][1::2][::-1][i] + " " + option[1::2][i]
                     for i in range(len(names)))
    shown = sorted(names, key=["--subjects", "--views", "--grouping"].index)
    assert line.startswith(f"kornia-tpose train: error: {', '.join(shown)}: options of the "
                           f"synthetic benchmark, expected none with --data {folder}"), line
    for name in names:
        assert f"{name} {option[option.index(name) + 1]}" in line, (given, line)
    assert not (tmp_path / "out").exists()


def test_synthetic_defaults_with_a_data_folder_are_not_refused(tmp_path, stop_at_body):
    """Only options given count: with none of them the run goes on (to the body)."""
    folder = tmp_path / "folder"
    folder.mkdir()
    with pytest.raises(_Stop):
        main(["train", "--body", "synthetic", "--data", str(folder), "--steps", "1",
              "--out", str(tmp_path / "out")])


def test_a_checkpoint_of_nan_weights_is_named(run4, tmp_path, capsys, stop_at_body):
    saved = torch.load(run4 / "checkpoints" / "last.ckpt", weights_only=True)
    names = [k for k, v in saved["state_dict"].items()
             if k.startswith("regressor.") and v.is_floating_point() and v.numel() > 1]
    bad = names[len(names) // 2]
    saved["state_dict"][bad] = saved["state_dict"][bad].clone()
    saved["state_dict"][bad].view(-1)[0] = float("nan")
    saved["state_dict"][bad].view(-1)[1] = float("inf")
    nan = tmp_path / "nan.ckpt"
    torch.save(saved, nan)
    assert main(["train", *_SMALL, "--steps", "6", "--resume", str(nan),
                 "--out", str(tmp_path / "new")]) == 2
    line = _error_line(capsys)
    assert line.startswith(f"kornia-tpose train: error: --resume: expected a checkpoint "
                           f"with finite weights, got {nan}, whose {bad} holds non-finite "
                           f"values (1 NaN and 1 infinite of its "
                           f"{saved['state_dict'][bad].numel()} values)"), line
    assert "--lr" not in line


def _write_lock(out, pid):
    out.mkdir(parents=True, exist_ok=True)
    (out / _LOCK).write_text(json.dumps({"pid": pid, "host": socket.gethostname(),
                                         "started": "then"}))


def test_a_folder_another_run_uses_is_refused(tmp_path, capsys, stop_at_body):
    out = tmp_path / "busy"
    other = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        _write_lock(out, other.pid)
        before = _snapshot(out)
        assert main(["train", *_SMALL, "--steps", "1", "--out", str(out)]) == 2
        line = _error_line(capsys)
        assert line.startswith(f"kornia-tpose train: error: --out: expected a folder that no "
                               f"other run is writing to, got {out}, which another "
                               f"kornia-tpose train is using (pid {other.pid} on "), line
        assert str(out / _LOCK) in line
        assert _snapshot(out) == before
    finally:
        other.kill()
        other.wait()


def test_the_lock_of_a_killed_run_is_replaced(tmp_path, stop_at_body):
    gone = subprocess.Popen([sys.executable, "-c", "pass"])
    gone.wait()
    out = tmp_path / "stale"
    _write_lock(out, gone.pid)
    stop_at_body["out"] = out
    with pytest.raises(_Stop):
        main(["train", *_SMALL, "--steps", "1", "--out", str(out)])
    assert json.loads(stop_at_body["lock"])["pid"] == os.getpid()  # claimed by this run
    assert not (out / _LOCK).exists()  # and removed when it failed


def test_a_claimed_folder_cannot_be_claimed_again(tmp_path):
    """The exclusive create: a second claim while the first holds the folder fails."""
    from kornia_tpose.training.commands.run_lock import claim_output, release_output

    out = tmp_path / "out"
    lock = claim_output(out)
    with pytest.raises(ValueError, match=r"^--out: expected a folder that no other run is "
                                         rf"writing to, got {out}, .*\(pid {os.getpid()} on"):
        claim_output(out)
    release_output(lock)
    assert not lock.exists()
    release_output(claim_output(out))


def test_resume_refuses_another_data_folder_and_takes_a_moved_one(tmp_path, capsys,
                                                                 monkeypatch):
    """The data source and the options were compared, not the data: ``--data`` naming
    another folder resumed, and the epoch's position and random state went on over
    other samples. The annotations' fingerprint is recorded and compared; a moved
    folder (paths inside are relative) is the same data."""
    import shutil

    from tests.training.test_train_command import _write_folder

    data = _write_folder(tmp_path / "data", seed=1)
    run = tmp_path / "run"
    options = ["--body", "synthetic", "--image-size", "8", "--groups-per-batch", "1"]
    assert main(["train", *options, "--data", str(data), "--steps", "1",
                 "--out", str(run)]) == 0
    last = run / "checkpoints" / "last.ckpt"
    recorded = torch.load(last, weights_only=True)["kornia_tpose_train_options"]
    assert len(recorded["data_fingerprint"]) == 32
    moved = tmp_path / "moved"
    shutil.move(data, moved)
    assert main(["train", *options, "--data", str(moved), "--steps", "2",
                 "--resume", str(last), "--out", str(tmp_path / "resumed")]) == 0
    other = _write_folder(tmp_path / "other", seed=2)  # the same layout, other samples
    assert main(["train", *options, "--data", str(other), "--steps", "3",
                 "--resume", str(last), "--out", str(tmp_path / "refused")]) == 2
    line = _error_line(capsys)
    assert line.startswith(f"kornia-tpose train: error: --data: expected the data of the run "
                           f"that wrote --resume {last}, got {other / 'annotations.json'}, "
                           "whose contents differ from that run's"), line
    assert "start a new run (no --resume) to train on other data" in line
    assert not (tmp_path / "refused").exists()
    # a folder that is not there is named as such, not as other data
    assert main(["train", *options, "--data", str(tmp_path / "typo"), "--steps", "3",
                 "--resume", str(last), "--out", str(tmp_path / "refused")]) == 2
    line = _error_line(capsys)
    assert "does not exist" in line and "contents differ" not in line, line
    # a checkpoint of an earlier version records no fingerprint: a warning, and it goes on
    saved = torch.load(last, weights_only=True)
    del saved["kornia_tpose_train_options"]["data_fingerprint"]
    older = tmp_path / "older.ckpt"
    torch.save(saved, older)
    from kornia_tpose.training.commands import train as train_command

    monkeypatch.setattr(train_command, "load_body", lambda *a, **k: (_ for _ in ()).throw(
        _Stop()))
    with pytest.raises(_Stop):
        main(["train", *options, "--data", str(other), "--steps", "3", "--resume", str(older),
              "--out", str(tmp_path / "from_older")])
    assert (f"--resume {older} records no fingerprint of its data (written by an earlier "
            "version of kornia-tpose), so --data cannot be checked against it"
            in capsys.readouterr().err)


def test_resuming_with_another_checkpoint_interval_shows_no_lightning_warning(tmp_path):
    """Lightning warned "callbacks used to create the checkpoint need to be provided" on
    every resume with another --checkpoint-every (the checkpoint callback's settings
    are its state key), which the user cannot act on: the run's own callback needs no
    saved state. Any other warning still comes through."""
    import warnings

    run = tmp_path / "run"
    assert main(["train", *_SMALL, "--steps", "2", "--out", str(run)]) == 0
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert main(["train", *_SMALL[:-1], "2", "--steps", "3", "--out", str(run),
                     "--resume", str(run / "checkpoints" / "last.ckpt")]) == 0
    shown = [str(w.message) for w in caught]
    assert not [m for m in shown if "callbacks used to create the checkpoint" in m], shown
    from kornia_tpose.training.commands.train import _without_lightning_noise

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        with _without_lightning_noise():  # a callback of another kind is still named
            warnings.warn("Be aware that when using `ckpt_path`, callbacks used to create "
                          "the checkpoint need to be provided during `Trainer` "
                          "instantiation. Please add the following callbacks: "
                          "[\"ModelCheckpoint{'every_n_train_steps': 2}\", \"Other{}\"].",
                          UserWarning, stacklevel=1)
    assert len(caught) == 1


def test_an_option_left_out_on_resume_is_named_as_its_default(run4, tmp_path, capsys,
                                                             stop_at_body):
    """A user who types only ``--resume`` met "got --image-size 64" for an option they
    never typed; the message now says it is the default and that left-out options take
    their defaults, not the checkpoint's."""
    last = run4 / "checkpoints" / "last.ckpt"
    small = [o for o in _SMALL if o not in ("--image-size", "8")]
    assert main(["train", *small, "--steps", "6", "--resume", str(last),
                 "--out", str(tmp_path / "new")]) == 2
    line = _error_line(capsys)
    assert ("expected the values of the run that wrote --resume "
            f"{last} (--image-size 8), got --image-size 64 (its default): " in line), line
    assert "an option left out takes its default, not the checkpoint's" in line
