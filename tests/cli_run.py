"""Running ``kornia-tpose`` in-process in the tests."""

from __future__ import annotations

from collections.abc import Sequence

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
