"""Smoke test of benchmarks/bench_gpu.py (issue #16's GPU rows) on the CPU."""

import json

import pytest

pytest.importorskip("smplx")


def test_bench_gpu_quick_runs_every_row(tmp_path, capsys):
    from benchmarks.bench_gpu import main

    out = tmp_path / "bench_gpu.json"
    assert main(["--quick", "--device", "cpu", "--repeats", "2", "--out", str(out)]) == 0
    report = json.loads(out.read_text())
    for mode in ("smpl_forward", "smpl_forward_backward"):
        row = report[mode]
        assert row["ours"] > 0 and row["peer"] > 0
        assert row["ratio"] == pytest.approx(row["ours"] / row["peer"])
    supervision = report.get("supervision_vs_resnet50", report.get("supervision"))
    assert supervision["ours"] > 0
    assert "measure nothing" in capsys.readouterr().out
