"""``kornia-tpose train``: synthetic data, SPIN npz, checkpoints and resume."""

import json

import pytest
import torch

pytest.importorskip("pytorch_lightning")

from kornia_tpose.cli import main  # noqa: E402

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
    middle = next(p for p in (out / "checkpoints").iterdir() if p.name.endswith("step=4.ckpt"))
    assert main(["train", *_TINY, "--steps", "4", "--checkpoint-every", "2",
                 "--out", str(out), "--resume", str(middle)]) == 0
    resumed = _results(out)
    assert resumed["updates"] == 4
    assert resumed["validation"] == first["validation"]
    again = torch.load(out / "checkpoints" / "last.ckpt", weights_only=True)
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


def test_texture_blur_and_start_reach_the_module(tmp_path, monkeypatch, capsys):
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
              "--out", str(tmp_path / "a")])
    assert seen["config"].texture_blur == 1.5 and seen["config"].texture_start == 3
    with pytest.raises(Stop):
        main(["train", *_TINY, "--steps", "1", "--out", str(tmp_path / "b")])
    assert seen["config"].texture_blur == 0.0 and seen["config"].texture_start == 0
    for bad in (["--texture-blur", "-1"], ["--texture-start", "-2"]):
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
