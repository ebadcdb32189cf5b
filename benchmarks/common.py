"""Helpers the benchmarks share: denormal-free inputs, timing, the diagnostics' options.

Denormal float32 values slow matrix products on some CPUs by 30x, so every synthetic
array of a benchmark goes through :func:`no_denormals`. :func:`timed` waits for a CUDA
device before reading the clock, so a GPU figure is the work's, not its launch's.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import torch

__all__ = ["diagnostic_parser", "no_denormals", "timed", "timed_both"]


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


def _at_least_one(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {value}")
    return value


def diagnostic_parser(doc: str, *, seeds: int, steps: int, steps_help: str,
                      out: str) -> argparse.ArgumentParser:
    """The options every validation-seed diagnostic takes (``--seeds``, ``--steps``,
    ``--body``, ``--out``, ``--quick``); the script adds its own."""
    parser = argparse.ArgumentParser(description=doc.split("\n")[0],
                                     formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    parser.add_argument("--seeds", type=_at_least_one, default=seeds, help="validation seeds")
    parser.add_argument("--steps", type=_at_least_one, default=steps, help=steps_help)
    parser.add_argument("--body", default="auto", help="auto, anny or synthetic")
    parser.add_argument("--out", default=out, help="output folder")
    parser.add_argument("--quick", action="store_true", help="a tiny smoke configuration")
    return parser
