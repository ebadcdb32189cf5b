"""Benchmark: the Anny body (AnnyBody) against the anny package's own forward pass.

Forward and forward + backward at batch 64 on the CPU:

* peer: ``anny.Anny()`` (float64, its default warp skinning), all 104 bones posed by
  random ``"local-ref"`` deltas, the six phenotypes as a ``(B, 6)`` tensor; backward
  to the deltas and the phenotypes;
* ours: :class:`kornia_tpose.body.anny.AnnyBody` in float64 and float32, 24 axis-angle
  joint rotations and six betas; backward to both.

The loss is the sum of the vertices plus the sum of the joints (ours) or of the bone
poses (anny). Runs alternate within each repeat; median and spread (min, max) over
repeats, of the wall-clock time and of the process CPU time (all threads; less
sensitive to other processes on a shared machine). Figure of merit:
``ours float64 fwd+bwd / anny fwd+bwd`` (target <= 0.5), from both clocks.
Also timed: anny's (warm-cache) construction, the conversion from a warm anny cache,
and loading the converted file (in-process, and a fresh interpreter including
imports). Peak memory: the process's peak RSS after each part.

Run: ``python benchmarks/bench_anny.py [--repeats 7] [--batch 64]``.
Writes ``benchmarks/results/bench_anny.json``.
"""

from __future__ import annotations

import os

# torch and anny (through warp) each bring an OpenMP runtime; with the default (active) wait
# policy the idle threads of one spin against the other's workers and both slow down
# by several times on a small machine. Passive waiting is fair to both.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import argparse
import json
import platform
import resource
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

import torch

from benchmarks.common import no_denormals, timed, timed_both
from benchmarks.machine import cpu_name, machine_line, skinning_path
from kornia_tpose.kernels import blend_path


def summary(values: list[float]) -> dict[str, float]:
    return {"median_s": statistics.median(values), "min_s": min(values), "max_s": max(values)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, default=64)
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="benchmarks/results/bench_anny.json")
    args = parser.parse_args()
    print(machine_line(), flush=True)

    import anny
    import roma

    from kornia_tpose.body.anny import anny_body, convert_anny, find_converted

    construction: dict[str, float] = {}
    construction["anny_construction_warm_s"] = timed(lambda: anny.Anny())
    if find_converted() is None:
        construction["first_conversion_s"] = timed(lambda: convert_anny(progress=False))
    with tempfile.TemporaryDirectory() as tmp:
        construction["conversion_warm_anny_cache_s"] = timed(
            lambda: convert_anny(tmp, progress=False)
        )
    construction["anny_body_load_s"] = min(timed(lambda: anny_body()) for _ in range(3))
    code = "from kornia_tpose.body.anny import anny_body; anny_body()"
    construction["anny_body_fresh_interpreter_s"] = timed(
        lambda: subprocess.run([sys.executable, "-c", code], check=True)
    )

    model = anny.Anny()
    ours64 = anny_body(dtype=torch.float64)
    ours32 = anny_body(dtype=torch.float32)
    gen = torch.Generator().manual_seed(args.seed)
    b = args.batch
    rotvec = no_denormals(0.3 * torch.randn(b, model.bone_count, 3, generator=gen,
                                            dtype=torch.float64))
    phenotypes = no_denormals(0.25 + 0.5 * torch.rand(b, 6, generator=gen, dtype=torch.float64))
    pose = no_denormals(0.3 * torch.randn(b, 24, 3, generator=gen, dtype=torch.float64))
    betas = no_denormals(0.5 * torch.rand(b, 6, generator=gen, dtype=torch.float64) - 0.25)

    def anny_run(backward: bool) -> None:
        r = rotvec.detach().requires_grad_(backward)
        p = phenotypes.detach().requires_grad_(backward)
        deltas = roma.Rigid(roma.rotvec_to_rotmat(r), torch.zeros_like(r)).to_homogeneous()
        with torch.set_grad_enabled(backward):
            out = model(pose_parameters=deltas, phenotype_kwargs=p)
            loss = out["vertices"].sum() + out["bone_poses"].sum()
            if backward:
                loss.backward()

    def ours_run(body, dtype: torch.dtype, backward: bool) -> None:
        p = pose.to(dtype).detach().requires_grad_(backward)
        s = betas.to(dtype).detach().requires_grad_(backward)
        with torch.set_grad_enabled(backward):
            out = body(pose=p, betas=s)
            loss = out.vertices.sum() + out.joints.sum()
            if backward:
                loss.backward()

    parts = {
        "ours_f32_forward": lambda: ours_run(ours32, torch.float32, False),
        "ours_f32_fwd_bwd": lambda: ours_run(ours32, torch.float32, True),
        "ours_f64_forward": lambda: ours_run(ours64, torch.float64, False),
        "ours_f64_fwd_bwd": lambda: ours_run(ours64, torch.float64, True),
        "anny_forward": lambda: anny_run(False),
        "anny_fwd_bwd": lambda: anny_run(True),
    }
    memory = {}
    for name, fn in parts.items():  # warm-up, smallest first
        fn()
        memory[name] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    times: dict[str, list[float]] = {k: [] for k in parts}
    cpu_times: dict[str, list[float]] = {k: [] for k in parts}
    for _ in range(args.repeats):
        for name, fn in parts.items():
            wall, cpu = timed_both(fn)
            times[name].append(wall)
            cpu_times[name].append(cpu)

    ratios = {}
    for clock, values in (("wall", times), ("cpu", cpu_times)):
        med = {k: statistics.median(v) for k, v in values.items()}
        for ours, peer in (("f64_fwd_bwd", "fwd_bwd"), ("f64_forward", "forward"),
                           ("f32_fwd_bwd", "fwd_bwd"), ("f32_forward", "forward")):
            ratios[f"{clock}_{ours}_vs_anny"] = med[f"ours_{ours}"] / med[f"anny_{peer}"]
    result = {
        "benchmark": "bench_anny",
        "config": {k: v for k, v in vars(args).items() if k != "out"},
        "machine": {
            "platform": platform.platform(),
            "processor": platform.processor(),
            "cpu": cpu_name(),
            "skinning_path": skinning_path(), "blend_path": blend_path(),
            "torch_threads": torch.get_num_threads(),
            "torch": torch.__version__,
            "anny": anny.__version__,
            "python": platform.python_version(),
        },
        "construction": construction,
        "times": {k: summary(v) for k, v in times.items()},
        "cpu_times": {k: summary(v) for k, v in cpu_times.items()},
        "peak_rss_mib_after": memory,
        "ratios": ratios,
        "target": "f64_fwd_bwd_vs_anny <= 0.5",
        "load_average": list(os.getloadavg()),
    }
    for name, values in times.items():
        s, c = summary(values), summary(cpu_times[name])
        print(f"{name:18s} wall median {1000 * s['median_s']:8.1f} ms "
              f"[{1000 * s['min_s']:.1f}, {1000 * s['max_s']:.1f}]  cpu median "
              f"{1000 * c['median_s']:8.1f} ms [{1000 * c['min_s']:.1f}, "
              f"{1000 * c['max_s']:.1f}]  peak RSS {memory[name]:.0f} MiB")
    for name, value in ratios.items():
        print(f"ratio {name}: {value:.3f}")
    for name, value in construction.items():
        print(f"{name}: {value:.2f} s")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
