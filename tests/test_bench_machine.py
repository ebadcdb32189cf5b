"""The line every benchmark prints first: the CPU, the blend and skinning paths, the threads."""

from __future__ import annotations

import torch

import kornia_tpose.kernels.parallel as parallel
from benchmarks.machine import machine_line
from kornia_tpose.kernels import (
    blend_path,
    native_available,
    native_occlusion_available,
    native_path,
)


def test_the_line_names_the_paths_and_the_threads_the_kernel_runs_on(monkeypatch):
    line = machine_line()
    assert f"; blend product (float32): {blend_path()};" in line
    assert f"float32 {native_path(torch.float32)}" in line
    assert f"float64 {native_path(torch.float64)}" in line
    if native_available() and parallel.openmp_team_entry():
        assert f"on an OpenMP team of {torch.get_num_threads()} threads" in line
    monkeypatch.setattr(parallel, "openmp_team_entry", lambda: 0)
    assert ("(the native kernel on the calling thread)" in machine_line()) == native_available()
    assert machine_line().endswith("texel occlusion: " + (
        "native" if native_occlusion_available() else "pytorch"))


def test_without_the_skinning_kernel_the_line_names_no_team(monkeypatch):
    monkeypatch.setenv("KORNIA_TPOSE_NATIVE", "0")
    line = machine_line()
    assert "float32 pytorch, float64 pytorch; texel occlusion: pytorch" in line
    assert "team" not in line and "calling thread" not in line
