"""``kornia-tpose check``: a wrong ``--only`` or ``--json`` is refused before any check runs."""

from __future__ import annotations

import json

import pytest

from kornia_tpose.reference import registry
from tests.cli_run import run_cli

_run = run_cli


@pytest.fixture
def no_checks(monkeypatch):
    def refuse(*args, **kwargs):
        raise AssertionError("no check may run")

    monkeypatch.setattr(registry, "run_checks", refuse)


def test_an_unknown_check_is_refused_before_the_table(capsys, no_checks):
    status, out, err = _run(["check", "--only", "rotations_vs_scipy", "bogus"], capsys)
    assert status == 2
    assert out == ""  # not even the table's header
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err
    assert lines[0].startswith("kornia-tpose check: error: --only: expected names of checks")
    assert "'bogus'" in lines[0] and "rotations_vs_scipy" in lines[0]


@pytest.mark.parametrize("where", ["folder", "missing folder", "empty"])
def test_a_json_path_that_cannot_be_written_is_refused_first(tmp_path, capsys, no_checks,
                                                             where):
    target = {"folder": tmp_path, "missing folder": tmp_path / "nope" / "r.json",
              "empty": ""}[where]
    status, out, err = _run(["check", "--only", "rotations_vs_scipy", "--json", str(target)],
                            capsys)
    assert status == 2 and out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err
    assert lines[0].startswith("kornia-tpose check: error: --json: expected ")
    assert repr(str(target)) in lines[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == []


def test_the_json_file_is_written_whole(tmp_path, capsys):
    target = tmp_path / "r.json"
    target.write_text("earlier results")
    status, _, err = _run(["check", "--only", "rotations_vs_scipy", "--cases", "2", "--json",
                           str(target), "--overwrite"], capsys)
    assert status == 0, err
    assert json.loads(target.read_text())["results"][0]["name"] == "rotations_vs_scipy"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.json"]


def test_an_existing_json_file_is_kept_without_overwrite(tmp_path, capsys, no_checks):
    # the other commands need --overwrite to replace a file; so does check --json
    target = tmp_path / "annotations.json"
    target.write_text("a data set's annotations")
    status, out, err = _run(["check", "--only", "rotations_vs_scipy", "--json", str(target)],
                            capsys)
    assert status == 2 and out == ""  # refused before the table
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err
    assert lines[0] == (f"kornia-tpose check: error: --json: expected a new file, got "
                        f"{target}, which exists; pass --overwrite to replace it")
    assert target.read_text() == "a data set's annotations"


def test_a_json_file_that_appeared_during_the_checks_is_kept(tmp_path, capsys, monkeypatch):
    target = tmp_path / "r.json"
    run_checks = registry.run_checks

    def other_run_meanwhile(*args, **kwargs):
        results = run_checks(*args, **kwargs)
        target.write_text("the other run's results")
        return results

    monkeypatch.setattr(registry, "run_checks", other_run_meanwhile)
    status, _, err = _run(["check", "--only", "rotations_vs_scipy", "--cases", "2", "--json",
                           str(target)], capsys)
    assert status == 2
    line = err.strip().splitlines()[-1]
    assert line.startswith(f"kornia-tpose check: error: --json: expected a new file, got "
                           f"{target}, which did not exist when the checks started")
    assert target.read_text() == "the other run's results"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.json"]


@pytest.fixture
def without_smplx(monkeypatch):
    """``smplx`` looks missing (as the checks detect it); only two checks are registered."""
    import importlib.util

    checks = registry.registered_checks()
    pair = {name: checks[name] for name in ("rotations_vs_scipy", "smpl_vs_smplx")}
    find_spec = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a, **k: None if name == "smplx" else find_spec(name, *a, **k))
    monkeypatch.setattr(registry, "registered_checks", lambda: dict(pair))


_SKIPPED = ("kornia-tpose check: --only: 1 of the {n} check(s) named did not run: "
            "smpl_vs_smplx skipped (needs ['smplx']; pip install smplx); install the missing "
            "packages (see --list)")


@pytest.mark.parametrize("only", [["smpl_vs_smplx"], ["rotations_vs_scipy", "smpl_vs_smplx"]])
def test_a_check_named_by_only_that_is_skipped_is_not_a_success(tmp_path, capsys,
                                                                without_smplx, only):
    target = tmp_path / "r.json"
    status, out, err = _run(["check", "--only", *only, "--cases", "2", "--json", str(target)],
                            capsys)
    assert status == 1
    assert out.splitlines()[-1].startswith(
        f"{len(only) - 1} passed, 0 failed, 1 skipped in ")
    assert err.strip().splitlines() == [_SKIPPED.format(n=len(only))]
    results = json.loads(target.read_text())["results"]  # still written, the skip in it
    assert [r["name"] for r in results] == only
    assert results[-1]["detail"] == "skipped: needs ['smplx']; pip install smplx"


def test_a_skipped_check_of_the_default_set_keeps_status_0(capsys, without_smplx):
    status, out, err = _run(["check", "--cases", "2"], capsys)
    assert status == 0, err
    assert out.splitlines()[-1].startswith("1 passed, 0 failed, 1 skipped in ")
    assert "smpl_vs_smplx" in out and err == ""
