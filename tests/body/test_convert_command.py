"""``kornia-tpose convert-smpl``: no overwritten user file, no partial output, one-line errors.

Every model is the synthetic one (:func:`kornia_tpose.body.synthetic.write_synthetic_model`).
"""

from __future__ import annotations

import os
import pickle
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from kornia_tpose import cli
from kornia_tpose.body.io import convert_pkl_to_npz, load_smpl_arrays
from kornia_tpose.body.synthetic import write_synthetic_model
from tests.cli_run import run_cli

_run = run_cli


def _one_line(err):
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err
    return lines[0]


def _listing(folder):
    return sorted(p.name for p in Path(folder).iterdir())


@pytest.fixture
def src(tmp_path, model_files):
    path = tmp_path / "SMPL_MALE.pkl"
    path.write_bytes(model_files.pkl.read_bytes())
    return path


def test_an_existing_destination_is_kept_without_overwrite(tmp_path, src, capsys):
    dst = tmp_path / "model.npz"
    dst.write_bytes(b"the user's earlier conversion")
    status, out, err = _run(["convert-smpl", str(src), str(dst)], capsys)
    assert status == 2 and out == ""
    line = _one_line(err)
    assert line.startswith("kornia-tpose convert-smpl: error: dst: expected a new file")
    assert str(dst) in line and "--overwrite" in line
    assert dst.read_bytes() == b"the user's earlier conversion"
    assert _listing(tmp_path) == ["SMPL_MALE.pkl", "model.npz"]


def test_overwrite_replaces_the_destination(tmp_path, src, capsys):
    dst = tmp_path / "model.npz"
    dst.write_bytes(b"the user's earlier conversion")
    status, out, err = _run(["convert-smpl", str(src), str(dst), "--overwrite"], capsys)
    assert status == 0, err
    assert out.strip() == f"wrote {dst}"
    assert load_smpl_arrays(dst)["v_template"].shape[1] == 3
    assert _listing(tmp_path) == ["SMPL_MALE.pkl", "model.npz"]


def test_the_overwrite_option_is_documented():
    parser = cli.build_parser()
    (sub,) = [a for a in parser._actions if a.dest == "command"]
    help_text = " ".join(sub.choices["convert-smpl"].format_help().split())
    assert "--overwrite" in help_text and "replace an existing DST" in help_text
    docs = Path(__file__).parents[2] / "docs" / "api" / "body.rst"
    if docs.is_file():
        assert "convert-smpl SRC DST [--overwrite]" in docs.read_text()


def test_a_destination_that_is_not_npz_is_refused(tmp_path, src, capsys):
    # the reproducer: the male model converted "into" the neutral .pkl, which it replaced
    other = tmp_path / "SMPL_NEUTRAL.pkl"
    other.write_bytes(src.read_bytes()[::-1])
    before = other.read_bytes()
    for argv in ([str(src), str(other)], [str(src), str(other), "--overwrite"]):
        status, _, err = _run(["convert-smpl", *argv], capsys)
        assert status == 2
        line = _one_line(err)
        assert "dst: expected a path ending in .npz" in line and str(other) in line
    assert other.read_bytes() == before
    assert _listing(tmp_path) == ["SMPL_MALE.pkl", "SMPL_NEUTRAL.pkl"]


@pytest.mark.parametrize("case, expected", [
    ("dst folder", "dst: expected the path of the .npz file to write, got {dst}, which is "
                   "a folder"),
    ("dst empty", "dst: expected the path of the .npz file to write, got ''"),
    ("src folder", "src: expected an SMPL model file (.pkl), got {src}, which is a folder"),
    ("src missing", "src: SMPL model file {src} does not exist"),
    ("dst in a file", "dst: expected a path in a folder, got {dst}, but {parent} is a file"),
])
def test_wrong_paths_are_named(tmp_path, src, capsys, case, expected):
    folder = tmp_path / "adir"
    folder.mkdir()
    (folder / "mine.txt").write_bytes(b"kept")
    afile = tmp_path / "afile"
    afile.write_bytes(b"kept too")
    source, dst = {
        "dst folder": (src, folder),
        "dst empty": (src, ""),
        "src folder": (folder, tmp_path / "out.npz"),
        "src missing": (tmp_path / "nope.pkl", tmp_path / "out.npz"),
        "dst in a file": (src, afile / "out.npz"),
    }[case]
    before = _listing(tmp_path)
    status, _, err = _run(["convert-smpl", str(source), str(dst)], capsys)
    assert status == 2
    line = _one_line(err)
    assert line == "kornia-tpose convert-smpl: error: " + expected.format(
        dst=dst, src=source, parent=afile)
    assert "Errno" not in line and ".tmp" not in line
    assert _listing(tmp_path) == before and _listing(folder) == ["mine.txt"]
    assert afile.read_bytes() == b"kept too"


@pytest.mark.parametrize("umask", [0o022, 0o002, 0o027])
@pytest.mark.parametrize("existing", [None, 0o600, 0o644])
def test_the_written_file_has_the_umask_permissions(tmp_path, src, capsys, umask, existing):
    dst = tmp_path / "model.npz"
    if existing is not None:
        dst.write_bytes(b"earlier")
        dst.chmod(existing)
    previous = os.umask(umask)
    try:
        status, _, err = _run(["convert-smpl", str(src), str(dst)]
                              + (["--overwrite"] if existing is not None else []), capsys)
    finally:
        os.umask(previous)
    assert status == 0, err
    assert stat.S_IMODE(dst.stat().st_mode) == 0o666 & ~umask


def test_a_failed_write_leaves_no_folder_it_made(tmp_path, src, monkeypatch):
    def full(fd):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "fsync", full)
    with pytest.raises(OSError, match=r"^dst: cannot write .*out\.npz \(No space left"):
        convert_pkl_to_npz(src, tmp_path / "new" / "sub" / "out.npz", overwrite=False)
    assert _listing(tmp_path) == ["SMPL_MALE.pkl"]


# --------------------------------------------------------------------------- signals
#: The child: ``kornia-tpose convert-smpl`` whose writing stops half-way (the temporary
#: file written in part) until a signal comes. SIGINT is made Python's own even when
#: the test runs where Ctrl-C is ignored (a background job).
_SLOW_CONVERT = r"""
import signal, sys, time
signal.signal(signal.SIGINT, signal.default_int_handler)
from kornia_tpose.body import io
from kornia_tpose import cli

def half_written(handle, **arrays):
    handle.write(b"half an npz")
    handle.flush()
    time.sleep(120)

io.np.savez = half_written
sys.exit(cli.main(sys.argv[1:]))
"""


def _wait_for(pattern, folder, process, timeout=120.0):
    """Wait (polling) until ``folder`` holds a file matching ``pattern``; ``None`` when the
    process ended first."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        found = sorted(Path(folder).glob(pattern))
        if found:
            return found
        if process.poll() is not None:
            return None
        time.sleep(0.01)
    process.kill()
    raise AssertionError(f"no {pattern} in {folder} within {timeout} s")


@pytest.mark.parametrize("signum, status, word", [
    (signal.SIGTERM, 143, "terminated"), (signal.SIGINT, 130, "interrupted"),
])
@pytest.mark.parametrize("existing", [False, True])
def test_a_signal_while_writing_leaves_nothing_behind(tmp_path, src, signum, status, word,
                                                      existing):
    dst = tmp_path / "big.npz"
    if existing:
        dst.write_bytes(b"the previous conversion")
    argv = ["convert-smpl", str(src), str(dst)] + (["--overwrite"] if existing else [])
    process = subprocess.Popen([sys.executable, "-c", _SLOW_CONVERT, *argv], cwd=tmp_path,
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert _wait_for(".big.npz.*.tmp", tmp_path, process) is not None, process.stderr.read()
        process.send_signal(signum)
        out, err = process.communicate(timeout=60)
    finally:
        process.kill()
    assert process.returncode == status, err
    assert _one_line(err) == f"kornia-tpose convert-smpl: {word}; nothing written"
    assert out == ""
    assert _listing(tmp_path) == (["SMPL_MALE.pkl", "big.npz"] if existing
                                  else ["SMPL_MALE.pkl"])
    if existing:
        assert dst.read_bytes() == b"the previous conversion"


def test_sigterm_while_converting_a_large_model(tmp_path):
    # the real conversion (no hook) of a model large enough to be caught writing
    paths = write_synthetic_model(tmp_path / "models", num_betas=300)
    work = tmp_path / "work"
    work.mkdir()
    process = subprocess.Popen(
        [sys.executable, "-m", "kornia_tpose.cli", "convert-smpl", str(paths.pkl), "big.npz"],
        cwd=work, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        caught = _wait_for(".big.npz.*.tmp", work, process)
        if caught is not None:
            process.send_signal(signal.SIGTERM)
        out, err = process.communicate(timeout=60)
    finally:
        process.kill()
    if caught is None or process.returncode == 0:  # done before the signal came
        pytest.skip("the conversion finished before it could be signalled")
    assert process.returncode == 143, err
    assert _one_line(err) == "kornia-tpose convert-smpl: terminated; nothing written"
    assert _listing(work) == []


def test_the_previous_sigterm_handler_is_back(tmp_path, src, capsys):
    def mine(signum, frame):
        pass

    previous = signal.signal(signal.SIGTERM, mine)
    try:
        status, _, err = _run(["convert-smpl", str(src), str(tmp_path / "m.npz")], capsys)
        assert status == 0, err
        assert signal.getsignal(signal.SIGTERM) is mine
        status, _, _ = _run(["convert-smpl", str(src), str(tmp_path / "m.npz")], capsys)
        assert status == 2 and signal.getsignal(signal.SIGTERM) is mine
    finally:
        signal.signal(signal.SIGTERM, previous)


def test_the_converted_file_loads(tmp_path, src, capsys):
    dst = tmp_path / "m.npz"
    status, _, err = _run(["convert-smpl", str(src), str(dst)], capsys)
    assert status == 0, err
    with np.load(dst, allow_pickle=False) as data:
        assert "J_regressor" in data.files


# ------------------------------------------------------------------ the argument errors name
def _unpickling_error(content):
    """``(Type: message)`` of Python's own unpickler on ``content`` (the reference)."""
    try:
        pickle.loads(content)
    except Exception as error:
        return f"({type(error).__name__}: {error})"
    raise AssertionError("expected content that does not unpickle")


@pytest.mark.parametrize("name, content, expected", [
    ("afile", b"hi\n", "src: unknown SMPL model format '' for {src} (expected .pkl or .npz)"),
    ("bad.pkl", b"hi\n", "src: {src} is not a readable pickle {reason}"),
    ("bad.npz", b"not a zip", "src: {src} is not a readable .npz file"),
    ("dict.pkl", b"\x80\x04}\x94.", "src: {src} is not an SMPL model: missing "),
    ("unsafe.pkl", pickle.dumps(os.getcwd), "src: {src}: refusing to load "),
])
def test_errors_about_the_model_file_name_src(tmp_path, capsys, name, content, expected):
    source = tmp_path / name
    source.write_bytes(content)
    dst = tmp_path / "out.npz"
    status, out, err = _run(["convert-smpl", str(source), str(dst)], capsys)
    assert status == 2 and out == ""
    line = _one_line(err)
    want = "kornia-tpose convert-smpl: error: " + expected.format(
        src=source, reason=_unpickling_error(content) if name == "bad.pkl" else "")
    if name in ("afile", "bad.pkl"):
        assert line == want
    else:  # the rest of the line is the file's own detail
        assert line.startswith(want), line
    assert "path:" not in line
    assert _listing(tmp_path) == [name]


@pytest.mark.parametrize("missing", ["nope/out.npz", "nope/sub/out.npz"])
def test_a_destination_in_a_missing_folder_is_refused(tmp_path, src, capsys, missing,
                                                      monkeypatch):
    monkeypatch.chdir(tmp_path)
    for dst, overwrite in ((tmp_path / missing, []), (Path(missing), ["--overwrite"])):
        status, out, err = _run(["convert-smpl", str(src), str(dst), *overwrite], capsys)
        assert status == 2 and out == ""
        parent = (tmp_path / missing).parent
        assert _one_line(err) == (
            f"kornia-tpose convert-smpl: error: dst: expected a file in an existing folder, "
            f"got {dst}, but {parent} does not exist")
        assert _listing(tmp_path) == ["SMPL_MALE.pkl"]  # no folder made
