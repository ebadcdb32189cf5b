"""Run the code blocks of docs/tutorial.rst in order, and compare the printed output."""

import contextlib
import io
import re
from pathlib import Path

PAGE = Path(__file__).resolve().parents[2] / "docs" / "tutorial.rst"


def _blocks(text):
    pattern = re.compile(r"^\.\. code-block:: (\w+)\n\n((?:    .*\n|\n)+)", re.M)
    for kind, body in pattern.findall(text):
        lines = [line[4:] if line.startswith("    ") else line for line in body.splitlines()]
        yield kind, "\n".join(lines).strip() + "\n"


def _matches(expected, got):
    regex = re.escape(expected.strip()).replace(re.escape("..."), ".*")
    return re.fullmatch(regex, got.strip(), re.S) is not None


def test_tutorial_code_runs_and_prints_what_the_page_says():
    blocks = list(_blocks(PAGE.read_text()))
    assert sum(kind == "python" for kind, _ in blocks) == 4
    namespace = {}
    printed = None
    for kind, code in blocks:
        if kind == "python":
            buffer = io.StringIO()
            with contextlib.redirect_stdout(buffer):
                exec(compile(code, str(PAGE), "exec"), namespace)
            printed = buffer.getvalue()
        else:
            assert printed is not None and _matches(code, printed), (code, printed)
            printed = None
