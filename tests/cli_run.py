"""Running ``kornia-tpose`` in-process in the tests."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import pytest

from kornia_tpose import cli


def run_cli(argv: Sequence[str], capsys: pytest.CaptureFixture[str]) -> tuple[object, str, str]:
    """``(exit status, stdout, stderr)`` of ``kornia-tpose argv`` (argparse's exits included)."""
    capsys.readouterr()
    try:
        status = cli.main(list(argv))
    except SystemExit as exit_:
        status = exit_.code
    out, err = capsys.readouterr()
    return status, out, err


def interrupt_when_marked(script: str, args: Sequence[str], marker: Path,
                          signum: str) -> tuple[int, str, str]:
    """Run ``python -c script *args``, send it ``signum`` once it has created ``marker``.

    ``script`` stops the command at the moment under test and creates the file
    ``marker`` there (then waits for the signal). Returns ``(exit status, stdout,
    stderr)``; fails when the marker does not come within 300 s.
    """
    process = subprocess.Popen([sys.executable, "-c", script, *args],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 300
        while not marker.exists() and process.poll() is None and time.monotonic() < deadline:
            time.sleep(0.02)
        assert marker.exists(), process.communicate(timeout=60)
        process.send_signal(getattr(signal, signum))
        stdout, stderr = process.communicate(timeout=120)
    finally:
        process.kill()
    return process.returncode, stdout, stderr


def folder_snapshot(folder: Path) -> dict[str, bytes]:
    """Every file under ``folder``: relative POSIX path -> bytes."""
    return {p.relative_to(folder).as_posix(): p.read_bytes()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def train_error_line(capsys: pytest.CaptureFixture[str]) -> str:
    """The one ``kornia-tpose train:`` error line of the captured stderr (no traceback)."""
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if "kornia-tpose train:" in ln]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0][lines[0].index("kornia-tpose train:"):]
