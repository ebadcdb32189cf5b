"""``--overwrite`` replaces the outputs inside the folder: ``--out .`` keeps the shell there.

The commands' outputs used to be swapped in as a whole new folder, renaming the old
one away: with ``--out .`` the user's shell was left in a deleted directory. The
folder now stays the same (its inode, a link to it), its previous outputs are
replaced inside it, all of them or none, and an interruption waits for the renames.
"""

import json
import os
import signal
import subprocess
import sys

import pytest

from kornia_tpose.training.commands import output
from kornia_tpose.training.commands.output import FIT_OUTPUTS, write_outputs
from kornia_tpose.training.data.folder import write_folder

PREVIOUS = {"parameters.npz": b"previous parameters", "fit.json": b'{"previous": true}\n',
            "loss_curves.png": b"previous curves"}
NEW = {"results.json": b"{}", "loss_curves.png": b"new curves"}


def _contents(folder):
    return {p.name: p.read_bytes() for p in folder.iterdir()}


@pytest.fixture
def previous(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    for name, content in PREVIOUS.items():
        (out / name).write_bytes(content)
    return out


#: The child: ``kornia-tpose ARGV`` run in its working directory, which it reports.
_IN_CWD = r"""
import json, os, sys
from kornia_tpose import cli
report, argv = sys.argv[1], sys.argv[2:]
before = os.stat(".").st_ino
status = cli.main(argv)
try:
    cwd, error = os.getcwd(), None
except OSError as failure:
    cwd, error = None, str(failure)
with open(report, "w") as handle:
    json.dump({"status": status, "cwd": cwd, "error": error, "before": before,
               "after": os.stat(".").st_ino, "listing": sorted(os.listdir("."))}, handle)
"""


def test_fit_out_dot_overwrite_keeps_the_working_directory(tiny_benchmark, previous,
                                                          tmp_path):
    d = tiny_benchmark
    idx = d.indices("test")[:3]
    data = write_folder(tmp_path / "data", d.images[idx], d.keypoints[idx], d.confidence[idx],
                        d.groups()[idx], d.frame[idx], d.joints3d[idx])
    inode = previous.stat().st_ino
    report = tmp_path / "report.json"
    env = {**os.environ, "KORNIA_TPOSE_CACHE": str(tmp_path / "cache"), "OMP_NUM_THREADS": "1"}
    done = subprocess.run(
        [sys.executable, "-c", _IN_CWD, str(report), "fit", str(data), "--out", ".",
         "--overwrite", "--body", "synthetic", "--steps", "2", "--size", "16"],
        cwd=previous, env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    seen = json.loads(report.read_text())
    assert seen["status"] == 0, done.stderr
    assert seen["error"] is None and seen["cwd"] == str(previous)  # os.getcwd() works
    assert seen["before"] == seen["after"] == inode == previous.stat().st_ino
    assert seen["listing"] == sorted(FIT_OUTPUTS)
    assert json.loads((previous / "fit.json").read_text())["images"] == 3  # the new fit's
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(".")) == []


def test_the_folder_stays_and_only_the_new_outputs_are_in_it(previous, tmp_path):
    link = tmp_path / "link"
    link.symlink_to(previous, target_is_directory=True)
    inode, mode = previous.stat().st_ino, previous.stat().st_mode
    assert write_outputs(link, NEW) is None
    assert link.is_symlink() and link.resolve() == previous  # the link is still a link
    assert previous.stat().st_ino == inode and previous.stat().st_mode == mode
    # the previous outputs the new run did not write are gone too, as with a new folder
    assert _contents(previous) == NEW
    assert sorted(p.name for p in tmp_path.iterdir()) == ["link", "out"]


def test_a_failed_rename_puts_everything_back(previous, tmp_path, monkeypatch):
    rename, calls = os.rename, []

    def failing(source, target):
        calls.append((source, target))
        if len(calls) == len(PREVIOUS) + 2:  # the second new output into the folder
            raise OSError(28, "No space left on device")
        rename(source, target)

    monkeypatch.setattr(output.os, "rename", failing)
    inode = previous.stat().st_ino
    with pytest.raises(OSError, match="No space left"):
        write_outputs(previous, NEW)
    monkeypatch.undo()
    assert _contents(previous) == PREVIOUS  # no hidden folder left either
    assert previous.stat().st_ino == inode
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_ctrl_c_during_the_renames_waits_for_them(previous, tmp_path, monkeypatch):
    rename, calls = os.rename, []

    def interrupted(source, target):
        calls.append(source)
        if len(calls) == 1:
            signal.raise_signal(signal.SIGINT)  # while the first output is moved aside
        rename(source, target)

    handler = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        monkeypatch.setattr(output.os, "rename", interrupted)
        with pytest.raises(KeyboardInterrupt) as caught:
            write_outputs(previous, NEW)
    finally:
        signal.signal(signal.SIGINT, handler)
    monkeypatch.undo()
    assert len(calls) == len(PREVIOUS) + len(NEW)  # every rename was done
    assert caught.value.args == (f"the outputs are written to {previous}",)
    assert _contents(previous) == NEW
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


# Two runs writing the same --out without --overwrite (``fit ... --out X & fit ... --out
# X``): both checked it new or empty at the start; the one that places its outputs
# second must fail and keep the first one's. Interleaved deterministically: the other
# run's write_outputs is called from inside this one's (at its first fsync, after it
# decided where to stage its files, before the placement).

OTHER = {"parameters.npz": b"other parameters", "fit.json": b'{"other": true}\n',
         "loss_curves.png": b"other curves"}
MINE = {"parameters.npz": b"my parameters", "fit.json": b'{"mine": true}\n',
        "loss_curves.png": b"my curves"}


def _interleaved(monkeypatch, out, overwrite):
    """Run write_outputs(out, MINE) with the other run's complete write in its middle."""
    fsync, done = os.fsync, []

    def other_run_first(fd):
        if not done:
            done.append(True)
            monkeypatch.setattr(output.os, "fsync", fsync)
            assert write_outputs(out, OTHER, overwrite=False) is None
        fsync(fd)

    monkeypatch.setattr(output.os, "fsync", other_run_first)
    return write_outputs(out, MINE, overwrite=overwrite)


@pytest.mark.parametrize("start", ["missing", "empty"])
def test_the_second_run_without_overwrite_keeps_the_first_ones_outputs(tmp_path, monkeypatch,
                                                                       start):
    out = tmp_path / "out"
    if start == "empty":
        out.mkdir()
    with pytest.raises(FileExistsError) as caught:
        _interleaved(monkeypatch, out, overwrite=False)
    message = str(caught.value)
    assert message.startswith(f"--out: expected a new or empty folder, got {out}")
    assert "another run wrote there meanwhile" in message and "--overwrite" in message
    assert _contents(out) == OTHER  # whole, and no temporary folder left
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_with_overwrite_the_second_run_replaces_them(tmp_path, monkeypatch):
    out = tmp_path / "out"
    assert _interleaved(monkeypatch, out, overwrite=True) is None
    assert _contents(out) == MINE
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_a_clash_on_a_later_file_takes_back_the_ones_placed(previous, tmp_path):
    # results.json is free, loss_curves.png is the earlier run's: neither stays
    with pytest.raises(FileExistsError, match="holds loss_curves.png"):
        write_outputs(previous, NEW, overwrite=False)
    assert _contents(previous) == PREVIOUS


def test_without_overwrite_an_empty_folder_gets_the_outputs(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    inode = out.stat().st_ino
    assert write_outputs(out, NEW, overwrite=False) is None
    assert _contents(out) == NEW and out.stat().st_ino == inode
