"""The CLI's standard output failing, ``$KORNIA_TPOSE_CACHE`` on a file, ``--threads``.

* ``convert-smpl a.pkl b.npz > /dev/full`` used to say ``error: [Errno 28] No space
  left on device`` as if the conversion had failed; it is complete: the line says that
  writing to standard output failed and what was written, and the status stays
  nonzero (a report that did not come is a failure);
* a ``$KORNIA_TPOSE_CACHE`` that is a file failed deep in the run (``[Errno 20] Not a
  directory: '.../synthetic_model'``), not naming the variable;
* ``--threads`` above the CPUs of the machine was accepted.
"""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

from kornia_tpose import cli
from kornia_tpose.body.io import load_smpl_arrays
from kornia_tpose.body.synthetic import write_synthetic_model
from tests.cli_run import run_cli


@pytest.fixture(scope="module")
def model_files(tmp_path_factory):
    return write_synthetic_model(tmp_path_factory.mktemp("synthetic_smpl"))


@pytest.fixture
def src(tmp_path, model_files):
    path = tmp_path / "SMPL_MALE.pkl"
    path.write_bytes(model_files.pkl.read_bytes())
    return path


class _Full:
    """A standard output where every write fails, as ``> /dev/full``."""

    def write(self, text):
        raise OSError(28, "No space left on device")

    def flush(self):
        pass


def _expect_complete(src, dst):
    expected = load_smpl_arrays(src)  # the source's arrays, read independently
    with np.load(dst, allow_pickle=False) as got:
        for key in ("v_template", "shapedirs", "weights", "f"):
            np.testing.assert_array_equal(got[key], np.asarray(expected[key]))


def test_a_full_standard_output_is_named_and_the_file_is_complete(tmp_path, src, capsys,
                                                                  monkeypatch):
    dst = tmp_path / "b.npz"
    capsys.readouterr()
    monkeypatch.setattr(sys, "stdout", _Full())
    status = cli.main(["convert-smpl", str(src), str(dst)])
    monkeypatch.undo()
    err = capsys.readouterr().err
    assert status == 2
    assert err.strip().splitlines() == [
        f"kornia-tpose convert-smpl: error: writing to standard output failed (No space left "
        f"on device), so what the command printed is incomplete; otherwise it succeeded: "
        f"{dst} is written"]
    _expect_complete(src, dst)


@pytest.mark.skipif(not os.path.exists("/dev/full"), reason="needs /dev/full")
def test_dev_full_in_a_real_process(tmp_path, src):
    dst = tmp_path / "b.npz"
    with open("/dev/full", "w") as full:
        done = subprocess.run([sys.executable, "-m", "kornia_tpose.cli", "convert-smpl",
                               str(src), str(dst)], stdout=full, stderr=subprocess.PIPE,
                              text=True, timeout=300)
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1, done.stderr  # no "Exception ignored" at the interpreter's exit
    assert "writing to standard output failed (No space left on device)" in lines[0]
    assert f"{dst} is written" in lines[0]
    _expect_complete(src, dst)


@pytest.mark.parametrize("where", ["file", "under a file"])
def test_a_cache_variable_on_a_file_is_named(tmp_path, capsys, monkeypatch, where):
    blocker = tmp_path / "cache"
    blocker.write_text("not a folder")
    value = blocker if where == "file" else blocker / "sub"
    monkeypatch.setenv("KORNIA_TPOSE_CACHE", str(value))
    status, out, err = run_cli(["fit", str(tmp_path / "data"), "--out",
                                str(tmp_path / "out"), "--body", "synthetic"], capsys)
    assert status == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err
    assert lines[0].startswith(f"kornia-tpose fit: error: KORNIA_TPOSE_CACHE: expected a "
                               f"folder (or a path where one can be made) for the cache, got "
                               f"{value}, ")
    assert ("which is a file" if where == "file" else f"but {blocker} is a file") in lines[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cache"]


@pytest.mark.parametrize("command", ["fit", "demo", "train"])
def test_more_threads_than_cpus_are_refused(capsys, monkeypatch, command):
    monkeypatch.setattr(cli.os, "cpu_count", lambda: 2)
    argv = [command, "data"] if command == "fit" else [command]
    status, out, err = run_cli([*argv, "--threads", "3"], capsys)
    assert status == 2
    assert ("argument --threads: expected an integer from 1 to 2 (the CPUs of this "
            "machine), got '3'") in err
    assert cli.build_parser().parse_args(["fit", "data", "--threads", "2"]).threads == 2
