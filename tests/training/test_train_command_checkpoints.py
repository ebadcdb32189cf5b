"""``kornia-tpose train``: checkpoint names count regressor updates; no Lightning warning.

Lightning's ``global_step`` counts every optimiser's steps (the regressor's and, with
the adversarial prior, the discriminator's); the names count the updates of ``--steps``.
"""

import shutil

import pytest
import torch

pytest.importorskip("pytorch_lightning")

from kornia_tpose.cli import main  # noqa: E402

#: The smallest run (a few seconds on the CPU), as test_train_command's.
_SMALL = ["--body", "synthetic", "--subjects", "1", "--image-size", "8", "--groups-per-batch",
          "1"]

#: Lightning's warning about ``every_n_train_steps`` under manual optimisation.
_WARNING = "Using ModelCheckpoint with manual optimization"


def _names(out):
    return sorted(p.name for p in (out / "checkpoints").iterdir())


def _lightning_warnings(recwarn, capsys):
    err = capsys.readouterr().err
    return [str(w.message) for w in recwarn if _WARNING in str(w.message)] + (
        [err] if _WARNING in err else [])


@pytest.mark.parametrize("adversarial, optimisers", [("0.01", 2), ("0", 1)])
def test_checkpoint_names_count_regressor_updates(tmp_path, recwarn, capsys, adversarial,
                                                  optimisers):
    out = tmp_path / "run"
    assert main(["train", *_SMALL, "--steps", "4", "--checkpoint-every", "2",
                 "--adversarial-weight", adversarial, "--out", str(out)]) == 0
    assert _names(out) == ["epoch=0-updates=2.ckpt", "epoch=0-updates=4.ckpt", "last.ckpt"]
    for updates in (2, 4):
        saved = torch.load(out / "checkpoints" / f"epoch=0-updates={updates}.ckpt",
                           weights_only=False)
        # the file holds the state after that many regressor updates: one optimiser
        # step each for the regressor, and as many for the discriminator with the prior
        assert saved["global_step"] == optimisers * updates
        assert any(k.startswith("discriminator.") for k in saved["state_dict"]) == (
            optimisers == 2)
    assert _lightning_warnings(recwarn, capsys) == []


def test_a_checkpoint_of_the_earlier_name_resumes(tmp_path, recwarn, capsys):
    """``epoch=E-step=S.ckpt`` (the names before): resumed, its callback state restored."""
    first = tmp_path / "first"
    assert main(["train", *_SMALL, "--steps", "2", "--checkpoint-every", "1",
                 "--out", str(first)]) == 0
    old = tmp_path / "earlier" / "checkpoints" / "epoch=0-step=2.ckpt"  # after 1 update
    old.parent.mkdir(parents=True)
    shutil.copyfile(first / "checkpoints" / "epoch=0-updates=1.ckpt", old)
    assert list(torch.load(old, weights_only=False)["callbacks"]) == [
        "ModelCheckpoint{'monitor': None, 'mode': 'min', 'every_n_train_steps': 2, "
        "'every_n_epochs': 0, 'train_time_interval': None}"]  # Lightning's own key
    capsys.readouterr()
    second = tmp_path / "second"
    assert main(["train", *_SMALL, "--steps", "2", "--checkpoint-every", "1",
                 "--resume", str(old), "--out", str(second)]) == 0
    assert _names(second) == ["epoch=0-updates=2.ckpt", "last.ckpt"]
    messages = [str(w.message) for w in recwarn] + [capsys.readouterr().err]
    assert not [m for m in messages if "Please add the following callbacks" in m]
    assert _lightning_warnings(recwarn, capsys) == []
    want = torch.load(first / "checkpoints" / "last.ckpt", weights_only=True)["state_dict"]
    got = torch.load(second / "checkpoints" / "last.ckpt", weights_only=True)["state_dict"]
    for name, value in want.items():
        torch.testing.assert_close(got[name], value, rtol=0, atol=0, msg=name)


def _kept(out):
    """The update counts of the periodic checkpoints in ``out`` (``last.ckpt`` there)."""
    names = _names(out)
    assert "last.ckpt" in names
    return sorted(int(n.split("updates=")[1].removesuffix(".ckpt")) for n in names
                  if n != "last.ckpt")


def test_keep_checkpoints_keeps_the_newest(tmp_path, recwarn, capsys):
    """``--keep-checkpoints N``: the N newest periodic checkpoints of the folder and
    ``last.ckpt``, also those of the run resumed from (another N, none, a copied
    folder), and the options resume across values without Lightning's warnings."""
    def run(out, steps, *options, resume=None):
        extra = ["--resume", str(resume / "checkpoints" / "last.ckpt")] if resume else []
        assert main(["train", *_SMALL, "--steps", str(steps), "--checkpoint-every", "1",
                     *options, *extra, "--out", str(out)]) == 0

    out = tmp_path / "run"
    run(out, 4, "--keep-checkpoints", "2")
    assert _kept(out) == [3, 4]
    run(out, 6, "--keep-checkpoints", "2", resume=out)
    assert _kept(out) == [5, 6]
    run(out, 7, "--keep-checkpoints", "1", resume=out)  # a lower N prunes the older ones
    assert _kept(out) == [7]
    branch = tmp_path / "branch"  # all kept from here on; nothing removed in `out`
    run(branch, 9, resume=out)
    assert _kept(branch) == [8, 9] and _kept(out) == [7]
    plain = tmp_path / "plain"  # the option given on resume: the run's older ones count
    run(plain, 3)
    assert _kept(plain) == [1, 2, 3]
    run(plain, 4, "--keep-checkpoints", "2", resume=plain)
    assert _kept(plain) == [3, 4]
    copied = tmp_path / "copied"  # a moved run folder
    shutil.copytree(plain, copied)
    run(copied, 5, "--keep-checkpoints", "1", resume=copied)
    assert _kept(copied) == [5] and "last-v1.ckpt" not in _names(copied)
    messages = [str(w.message) for w in recwarn] + [capsys.readouterr().err]
    assert not [m for m in messages if "Please add the following callbacks" in m]


def test_keep_checkpoints_never_removes_the_checkpoint_resumed_from(tmp_path):
    out = tmp_path / "run"
    assert main(["train", *_SMALL, "--steps", "3", "--checkpoint-every", "1",
                 "--out", str(out)]) == 0
    (newest,) = [p for p in (out / "checkpoints").iterdir() if "updates=3" in p.name]
    assert main(["train", *_SMALL, "--steps", "5", "--checkpoint-every", "1",
                 "--keep-checkpoints", "1", "--resume", str(newest), "--out", str(out)]) == 0
    assert _kept(out) == [3, 5]  # the newest, and the one resumed from
