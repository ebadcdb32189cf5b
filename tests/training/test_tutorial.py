"""Run the code blocks of docs/tutorial.rst in order, and compare the printed output."""

import contextlib
import io
import re
from pathlib import Path

import torch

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
    assert sum(kind == "python" for kind, _ in blocks) == 5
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


def test_the_training_pages_one_device_block_trains_the_tutorials_regressor(
        tmp_path, monkeypatch):
    # the tutorial's regressor (its own output names and 6D layout) continuing on the
    # training page: its "One device" block, on the CPU for one update
    training = PAGE.with_name("training.rst").read_text()
    section = training.split("One device\n----------\n", 1)[1].split("\n----", 1)[0]
    (block,) = [code for kind, code in _blocks(section) if kind == "python"]
    for page, here in (('accelerator="auto"', 'accelerator="cpu"'), ("10_000", "1"),
                       ("num_workers=4", "num_workers=0")):
        assert page in block
        block = block.replace(page, here)
    namespace = {}
    with contextlib.redirect_stdout(io.StringIO()):
        for kind, code in _blocks(PAGE.read_text()):
            if kind == "python":
                exec(compile(code, str(PAGE), "exec"), namespace)
    namespace["regressor"] = namespace["model"]  # the tutorial's MyRegressor
    before = [p.detach().clone() for p in namespace["model"].parameters()]
    monkeypatch.chdir(tmp_path)  # Lightning's logs and checkpoints
    exec(compile(block, "training.rst", "exec"), namespace)
    assert namespace["trainer"].global_step == 1
    after = list(namespace["model"].parameters())
    assert any(not torch.equal(a, b) for a, b in zip(after, before, strict=True))
