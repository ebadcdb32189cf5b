"""Helpers the speed benchmarks share: denormal-free inputs and timing.

Denormal float32 values slow matrix products on some CPUs by 30x, so every synthetic
array of a benchmark goes through :func:`no_denormals`. :func:`timed` waits for a CUDA
device before reading the clock, so a GPU figure is the work's, not its launch's.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import torch

__all__ = ["no_denormals", "timed", "timed_both"]


def no_denormals(x: torch.Tensor) -> torch.Tensor:
    """``x`` with every ``|value| < 1e-9`` set to zero."""
    return torch.where(x.abs() < 1e-9, torch.zeros_like(x), x)


def _synchronize(device: torch.device | str | None) -> None:
    if device is not None and torch.device(device).type == "cuda":
        torch.cuda.synchronize(device)


def timed(fn: Callable[..., object], *args, device: torch.device | str | None = None) -> float:
    """Wall-clock seconds of ``fn(*args)`` (synchronising ``device`` when it is CUDA)."""
    _synchronize(device)
    start = time.perf_counter()
    fn(*args)
    _synchronize(device)
    return time.perf_counter() - start


def timed_both(fn: Callable[..., object], *args) -> tuple[float, float]:
    """Wall-clock and CPU seconds of ``fn(*args)``."""
    wall, cpu = time.perf_counter(), time.process_time()
    fn(*args)
    return time.perf_counter() - wall, time.process_time() - cpu
