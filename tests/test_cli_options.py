"""The ``kornia-tpose`` command line: --version, --help defaults, ``check`` (streaming, --list,
third-party noise kept out of the terminal). The subcommands' runs are in tests/training."""

import argparse
import importlib.metadata
import os
import platform
import re
import subprocess
import sys
import warnings
from pathlib import Path

import pytest

import kornia_tpose
from kornia_tpose import cli
from kornia_tpose.reference import registry

ROOT = Path(__file__).resolve().parents[1]


def _run(*args: str, timeout: float = 600) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.run([sys.executable, "-m", "kornia_tpose.cli", *args], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=timeout)


def test_version():
    done = _run("--version")
    assert done.returncode == 0, done.stderr
    torch_version = importlib.metadata.version("torch")
    kornia_version = importlib.metadata.version("kornia")
    assert done.stdout.strip() == (
        f"kornia-tpose {kornia_tpose.__version__} (torch {torch_version}, "
        f"kornia {kornia_version}, Python {platform.python_version()})")
    # one version: the package's, which pyproject.toml reads
    tomllib = pytest.importorskip("tomllib")  # Python >= 3.11
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert project["project"]["dynamic"] == ["version"]
    attr = project["tool"]["setuptools"]["dynamic"]["version"]["attr"]
    assert attr == "kornia_tpose.__version__"


def _parsers() -> dict[str, argparse.ArgumentParser]:
    parser = cli.build_parser()
    (sub,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    return {"kornia-tpose": parser, **sub.choices}


@pytest.mark.parametrize("name", ["kornia-tpose", "demo", "fit", "train", "check",
                                  "convert-smpl"])
def test_every_help_shows_the_defaults(name):
    parser = _parsers()[name]
    text = " ".join(parser.format_help().split())  # argparse wraps lines
    options = [a for a in parser._actions if a.option_strings and a.dest != "help"
               and not isinstance(a, argparse._VersionAction)]
    assert options or name in ("kornia-tpose", "convert-smpl")  # only --version / positionals
    for action in options:
        assert action.help, f"{name} {action.option_strings[0]}: no help text"
        if action.default is None or action.default is False:
            continue
        assert f"(default: {action.default})" in text, (name, action.option_strings[0])
    # no option says its default twice (by hand and by the formatter)
    assert not re.search(r"default[: ][^)]*\) \(default", text)


def test_help_through_the_command():
    done = _run("train", "--help")
    assert done.returncode == 0
    assert "--steps STEPS regressor updates (default: 1500)" in " ".join(done.stdout.split())


def _fake_check(name, events, *, noise=False, fail=False, error=False):
    def func(seed, cases):
        events.append(f"{name} runs")
        if noise:
            print("WARNING: You are using a SMPL model, with only 10 shape coefficients.")
            os.write(1, b"Warp 1.20.1 initialized:\n")  # native code, below sys.stdout
            os.write(2, b"Warp CUDA warning: no driver\n")
            warnings.warn("a third-party warning", UserWarning, stacklevel=1)
        if error:
            raise RuntimeError("the reference broke")
        return registry.CheckResult(name, cases, 0.25 if fail else 1e-12, "<= 1e-9", not fail,
                                    metric="max abs error (m)")

    return registry.ReferenceCheck(name, func, 3)


@pytest.fixture
def fake_checks(monkeypatch):
    events: list[str] = []
    checks = {
        "fake_quiet": _fake_check("fake_quiet", events),
        "fake_noisy": _fake_check("fake_noisy", events, noise=True),
        "fake_failing": _fake_check("fake_failing", events, noise=True, fail=True),
        "fake_broken": _fake_check("fake_broken", events, error=True),
    }
    for name, check in checks.items():
        monkeypatch.setitem(registry._REGISTRY, name, check)
    format_row = registry.format_row

    def recording(result, widths):
        events.append(f"{result.name} printed")
        return format_row(result, widths)

    monkeypatch.setattr(registry, "format_row", recording)
    return events


def test_check_prints_each_result_as_it_finishes(fake_checks, capfd):
    status = cli.main(["check", "--only", "fake_quiet", "fake_noisy"])
    assert status == 0
    assert fake_checks == ["fake_quiet runs", "fake_quiet printed",
                           "fake_noisy runs", "fake_noisy printed"]
    out, err = capfd.readouterr()
    lines = out.splitlines()
    header = lines[0].split()
    assert header == ["check", "cases", "result", "seconds", "measured", "bound", "measured",
                      "quantity"]
    assert "agreement" not in out
    assert lines[2].split()[:3] == ["fake_quiet", "3", "PASS"]
    assert lines[2].endswith("max abs error (m)") and "1e-12" in lines[2]
    assert lines[-1].startswith("2 passed, 0 failed, 0 skipped in ")
    # the noise of a passing check stays out of the terminal, Python- and fd-level
    for noise in ("10 shape coefficients", "Warp", "third-party warning"):
        assert noise not in out + err


def test_check_shows_the_output_of_a_failing_check_and_goes_on(fake_checks, capfd):
    status = cli.main(["check", "--only", "fake_failing", "fake_broken", "fake_quiet"])
    assert status == 1
    out, _ = capfd.readouterr()
    assert "fake_quiet printed" in fake_checks  # the checks after the failures ran
    rows = {line.split()[0]: line for line in out.splitlines() if line.startswith("fake_")}
    assert list(rows) == ["fake_failing", "fake_broken", "fake_quiet"]
    assert rows["fake_failing"].split()[2] == "FAIL"
    assert rows["fake_broken"].split()[2] == "FAIL"
    assert "error: RuntimeError: the reference broke" in rows["fake_broken"]
    assert "    | WARNING: You are using a SMPL model" in out
    assert "    | Warp 1.20.1 initialized:" in out
    assert "    | RuntimeError: the reference broke" in out  # the traceback's last line
    assert "1 passed, 2 failed, 0 skipped" in out


def test_check_verbose_shows_every_output(fake_checks, capfd):
    assert cli.main(["check", "--only", "fake_noisy", "--verbose"]) == 0
    out, _ = capfd.readouterr()
    assert "    | Warp CUDA warning: no driver" in out
    assert "    | WARNING: You are using a SMPL model" in out


def test_check_json_keeps_times_and_output(fake_checks, tmp_path):
    import json

    target = tmp_path / "checks.json"
    assert cli.main(["check", "--only", "fake_noisy", "--json", str(target)]) == 0
    (result,) = json.loads(target.read_text())["results"]
    assert result["seconds"] >= 0 and "10 shape coefficients" in result["output"]


def test_check_list(capsys):
    assert cli.main(["check", "--list"]) == 0
    out = capsys.readouterr().out
    lines = out.splitlines()
    assert lines[0].split() == ["check", "cases", "needs", "available", "compares"]
    listed = {line.split()[0] for line in lines[1:]}
    assert listed == set(registry.registered_checks())
    row = next(line for line in lines if line.startswith("procrustes_vs_scipy "))
    assert row.split()[1:4] == ["50", "scipy", "yes"]
    assert "Similarity Procrustes against two independent scipy routes." in row


def test_check_arguments_are_validated(capsys):
    for argv in (["check", "--only"], ["check", "--cases", "0"], ["check", "--seed", "-1"]):
        with pytest.raises(SystemExit) as exit_info:
            cli.main(argv)
        assert exit_info.value.code == 2
        assert capsys.readouterr().err.count("\n") == 1  # one line, no traceback
    assert cli.main(["check", "--only", "no_such_check"]) == 2
    assert "unknown reference checks ['no_such_check']" in capsys.readouterr().err


@pytest.mark.slow
def test_check_silences_smplx_and_warp():
    """The real checks that print: smplx's shape-coefficient warning, warp's banner."""
    pytest.importorskip("smplx")
    names = ["smpl_vs_smplx"]
    if registry.registered_checks()["anny_vs_anny_forward"].available():
        names.append("anny_vs_anny_forward")
    done = _run("check", "--cases", "1", "--only", *names)
    assert done.returncode == 0, done.stdout + done.stderr
    for noise in ("shape coefficients", "Warp", "warp", "CUDA"):
        assert noise not in done.stdout + done.stderr
    assert [line.split()[0] for line in done.stdout.splitlines()[2:-1]] == names


def test_train_without_lightning_names_the_extra(monkeypatch, capsys, tmp_path):
    # "No module named 'pytorch_lightning'": the fix was not said
    import sys

    from kornia_tpose.cli import main

    monkeypatch.setitem(sys.modules, "pytorch_lightning", None)  # as if not installed
    assert main(["train", "--steps", "1", "--out", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err
    assert "train: needs PyTorch Lightning, which is not installed: pip install " \
           "'kornia-tpose[train]'" in err, err
    assert not (tmp_path / "run").exists()
