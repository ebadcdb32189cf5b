"""What the benchmarks print about the machine they ran on."""

from __future__ import annotations

import platform
from pathlib import Path


def cpu_name() -> str:
    """The CPU model (``/proc/cpuinfo``'s model name, else ``platform.processor()``)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown"


def cpu_simd() -> str:
    """The vector instruction sets the CPU reports that the native kernel can use."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("flags"):
                flags = set(line.split(":", 1)[1].split())
                names = [f for f in ("avx2", "fma", "avx512f") if f in flags]
                return " ".join(names) if names else "none of avx2/fma/avx512f"
    except OSError:
        pass
    return "unknown"


def skinning_path() -> str:
    """Which skinning code CPU inputs run, per dtype, and on which threads the kernel runs."""
    import torch

    from kornia_tpose.kernels import native_available, native_path
    from kornia_tpose.kernels.parallel import openmp_team_entry

    paths = ", ".join(f"{name} {native_path(dtype)}"
                      for name, dtype in (("float32", torch.float32), ("float64", torch.float64)))
    if not native_available():
        return paths
    team = (f"an OpenMP team of {torch.get_num_threads()} threads" if openmp_team_entry()
            else "the calling thread")
    return f"{paths} (the native kernel on {team})"


def machine_line() -> str:
    """One line naming the CPU, its vector instructions and the native paths that run."""
    from kornia_tpose.kernels import blend_path, native_occlusion_available

    occlusion = "native" if native_occlusion_available() else "pytorch"
    return (f"CPU: {cpu_name()} ({cpu_simd()}); blend product (float32): {blend_path()}; "
            f"skinning path: {skinning_path()}; texel occlusion: {occlusion}")
