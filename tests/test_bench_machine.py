"""The line every benchmark prints first: the CPU, the skinning paths and the kernel's threads."""

from __future__ import annotations

import torch

import kornia_tpose.kernels.parallel as parallel
from benchmarks.machine import machine_line
from kornia_tpose.kernels import native_path


def test_the_line_names_the_paths_and_the_threads_the_kernel_runs_on(monkeypatch):
    line = machine_line()
    assert f"float32 {native_path(torch.float32)}" in line
    assert f"float64 {native_path(torch.float64)}" in line
    if parallel.openmp_team_entry():
        assert f"on an OpenMP team of {torch.get_num_threads()} threads" in line
    monkeypatch.setattr(parallel, "openmp_team_entry", lambda: 0)
    assert machine_line().endswith("(the native kernel on the calling thread)")
