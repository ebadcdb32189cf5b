"""Benchmark: SMPL forward and forward+backward on the CPU, kornia-tpose vs smplx.

Model: random arrays of SMPL's real sizes (6890 vertices, 13776 faces, 24 joints,
10 betas, 207 pose blend shapes, 4 skinning joints per vertex, no float32 denormals),
loaded into both ``kornia_tpose.body.SMPL`` and ``smplx.SMPL`` (via ``data_struct``),
float32. Input: axis-angle pose (B, 24, 3), betas (B, 10), translation (B, 3).

* forward: under ``torch.no_grad()``.
* forward+backward: pose and betas require grad; ``(vertices * g).sum() +
  joints.sum()`` is back-propagated (``g`` fixed random).

Timing: both implementations in the same process, alternating (the order flips every
repeat). Each repeat runs one implementation for about 0.1 s: its number of calls is
set from its own warm-up calls, as ``timeit``'s autorange and
``torch.utils.benchmark`` do (``--iters`` fixes it for both instead). Median and
interquartile range of the per-call time of the repeats; ratio = ours / smplx (below 1
is faster), as the ratio of the medians and as the median of each repeat's own ratio
(the two timings of a repeat are adjacent in time, so that one is steadier when the
machine's speed drifts). The first call of each repeat, which follows the other
implementation's calls, is also reported on its own: it is slower for both (the
other's work has evicted the caches, and glibc has given freed memory back to the
kernel, whose fresh pages then fault in on first touch: 1-3 us per 4 KiB page here).
Both wall-clock time and the process's CPU time (``time.process_time``, all threads)
are recorded: on a shared, overloaded machine the CPU time is the steadier measure of
the work done. The share of CPU time the hypervisor gave to other guests during the
timings ("steal" in ``/proc/stat``) is printed too: with more than a few percent, the
2 threads do not both run and the figures are not the machine's.

After the two warm-up calls of each case, ours multiplies by a kept pack of its
blend-shape matrix (``kornia_tpose.kernels.blend_path``: the native blend kernel's
panels on x86-64 CPUs with AVX2 + FMA and without AVX-512F, made on the first call;
MKL's pack elsewhere, made from the second call with a batch size on; a per-model
cache of about the matrix's size, 17 MiB, like a buffer; see
``kornia_tpose.kernels``), and skins and places the vertices with the native kernel of
``kornia_tpose.kernels`` where it is built and the CPU supports it (the
forward values and the skinning's backward; the placement's and the blend product's
backwards are PyTorch's). ``KORNIA_TPOSE_NATIVE=0``
measures the PyTorch path instead, whose skinning reuses the thread's kept block
buffer (at most 8 MiB), and MKL's packs (or the plain product) for the blend shapes.
The paths that ran are printed (``kornia_tpose.kernels.blend_path`` and
``native_path``).

Peak memory: for each (implementation, batch, mode) a fresh subprocess builds the
model and inputs, resets the kernel's peak-RSS counter (``/proc/self/clear_refs``),
runs one call and reads ``VmHWM`` minus the RSS before the call (the first call: no
pack is made, so the pack's memory is not counted). glibc's mmap
threshold is pinned (``MALLOC_MMAP_THRESHOLD_``) so that freed tensors go back to the
kernel and RSS follows the live bytes. The median of ``--memory-runs`` runs is kept.
tracemalloc cannot see torch's CPU allocations, hence this process-level measure.

Run: ``python benchmarks/bench_smpl.py [--batches 1 64 512] [--repeats 15]``.
Writes ``benchmarks/results/bench_smpl.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import torch

N_VERTICES, N_FACES, N_JOINTS, N_BETAS = 6890, 13776, 24, 10
PARENTS = [-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19, 20, 21]


def smpl_size_arrays(seed: int = 0) -> dict[str, np.ndarray]:
    """Random model arrays of SMPL's sizes (float32-representable, no denormals)."""
    rng = np.random.default_rng(seed)

    def f32(x: np.ndarray) -> np.ndarray:
        x = x.astype(np.float32).astype(np.float64)
        x[np.abs(x) < 1e-9] = 0.0
        return x

    weights = np.zeros((N_VERTICES, N_JOINTS))
    for n in range(N_VERTICES):
        joints = rng.choice(N_JOINTS, size=4, replace=False)
        weights[n, joints] = rng.dirichlet(np.ones(4))
    regressor = np.zeros((N_JOINTS, N_VERTICES))
    for j in range(N_JOINTS):
        regressor[j, rng.choice(N_VERTICES, size=20, replace=False)] = 1 / 20
    kintree = np.stack([np.array(PARENTS), np.arange(N_JOINTS)]).astype(np.int64)
    kintree[0, 0] = 4294967295
    return {
        "v_template": f32(rng.normal(size=(N_VERTICES, 3)) * 0.3),
        "shapedirs": f32(rng.normal(size=(N_VERTICES, 3, N_BETAS)) * 0.01),
        "posedirs": f32(rng.normal(size=(N_VERTICES, 3, 207)) * 0.002),
        "J_regressor": f32(regressor),
        "weights": f32(weights),
        "f": rng.integers(0, N_VERTICES, size=(N_FACES, 3)).astype(np.uint32),
        "kintree_table": kintree,
    }


def build(impl: str, arrays: dict[str, np.ndarray]) -> torch.nn.Module:
    if impl == "ours":
        from kornia_tpose.body import SMPL

        return SMPL.from_arrays(arrays)
    import smplx
    from smplx.utils import Struct

    return smplx.SMPL(model_path="", data_struct=Struct(**arrays), dtype=torch.float32)


def make_call(impl: str, model: torch.nn.Module, batch: int, mode: str, seed: int = 0):
    gen = torch.Generator().manual_seed(seed)
    pose = torch.randn(batch, N_JOINTS, 3, generator=gen) * 0.5
    betas = torch.randn(batch, N_BETAS, generator=gen)
    transl = torch.randn(batch, 3, generator=gen)
    g = torch.randn(batch, N_VERTICES, 3, generator=gen)
    backward = mode == "forward_backward"
    if backward:
        pose.requires_grad_(True)
        betas.requires_grad_(True)

    def forward():
        if impl == "ours":
            out = model(pose=pose, betas=betas, transl=transl)
            return out.vertices, out.joints
        out = model(global_orient=pose[:, 0], body_pose=pose[:, 1:].reshape(batch, -1),
                    betas=betas, transl=transl)
        return out.vertices, out.joints

    def call():
        if backward:
            vertices, joints = forward()
            ((vertices * g).sum() + joints.sum()).backward()
            pose.grad = betas.grad = None
        else:
            with torch.no_grad():
                forward()

    return call


def memory_child(impl: str, batch: int, mode: str) -> None:
    model = build(impl, smpl_size_arrays())
    call = make_call(impl, model, batch, mode)

    def status(key: str) -> int:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith(key + ":"):
                return int(line.split()[1]) * 1024
        raise KeyError(key)

    Path("/proc/self/clear_refs").write_text("5")
    before = status("VmRSS")
    call()
    print(json.dumps({"peak_bytes": status("VmHWM") - before}))


def measure_memory(impl: str, batch: int, mode: str, runs: int) -> float | None:
    if runs <= 0:  # --memory-runs 0: timings only
        return None
    env = dict(os.environ, MALLOC_MMAP_THRESHOLD_="131072")
    peaks = []
    for _ in range(runs):
        proc = subprocess.run(
            [sys.executable, __file__, "--memory-child", impl, str(batch), mode],
            capture_output=True, text=True, env=env, check=False,
        )
        lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("{")]
        if proc.returncode != 0 or not lines:
            print(f"memory run failed for {impl} {batch} {mode}: {proc.stderr[-500:]}")
            return None
        peaks.append(json.loads(lines[-1])["peak_bytes"])
    return float(statistics.median(peaks))


def cpu_ticks() -> tuple[int, int] | None:
    """(steal, total) ticks of all CPUs from ``/proc/stat`` (Linux), or None."""
    try:
        fields = Path("/proc/stat").read_text().splitlines()[0].split()[1:]
    except OSError:
        return None
    ticks = [int(x) for x in fields[:8]]  # user nice system idle iowait irq softirq steal
    return ticks[7], sum(ticks)


def steal_fraction(before: tuple[int, int] | None, after: tuple[int, int] | None) -> float | None:
    """Share of the CPUs' time taken by the hypervisor for other guests in between."""
    if before is None or after is None or after[1] == before[1]:
        return None
    return (after[0] - before[0]) / (after[1] - before[1])


def quartiles(values: list[float]) -> tuple[float, float, float]:
    q = statistics.quantiles(values, n=4) if len(values) > 1 else [values[0]] * 3
    return q[0], statistics.median(values), q[2]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batches", type=int, nargs="+", default=[1, 64, 512])
    parser.add_argument("--repeats", type=int, default=15)
    parser.add_argument("--iters", type=int, default=0,
                        help="calls per repeat (default: about 0.1 s of work)")
    parser.add_argument("--memory-runs", type=int, default=3,
                        help="subprocess runs per peak-memory figure (0: no memory figures)")
    parser.add_argument("--threads", type=int, default=0, help="torch threads (0: default)")
    parser.add_argument("--output", default="bench_smpl.json",
                        help="file name under benchmarks/results/")
    parser.add_argument("--memory-child", nargs=3, metavar=("IMPL", "BATCH", "MODE"))
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    if args.memory_child:
        impl, batch, mode = args.memory_child
        memory_child(impl, int(batch), mode)
        return
    import smplx

    from benchmarks.machine import cpu_name, machine_line, skinning_path
    from kornia_tpose.kernels import blend_path

    print(machine_line(), flush=True)
    arrays = smpl_size_arrays()
    models = {impl: build(impl, arrays) for impl in ("ours", "smplx")}
    results = []
    for batch in args.batches:
        for mode in ("forward", "forward_backward"):
            calls = {impl: make_call(impl, m, batch, mode) for impl, m in models.items()}
            iters = {}
            for impl, call in calls.items():  # warm-up, then calls per repeat (autorange)
                call()
                call()
                elapsed = []
                for _ in range(3):
                    start = time.perf_counter()
                    call()
                    elapsed.append(time.perf_counter() - start)
                per_call = max(statistics.median(elapsed), 1e-4)
                iters[impl] = args.iters or max(1, int(0.1 / per_call))
            times: dict[str, list[float]] = {"ours": [], "smplx": []}
            cpu: dict[str, list[float]] = {"ours": [], "smplx": []}
            first: dict[str, list[float]] = {"ours": [], "smplx": []}
            ticks = cpu_ticks()
            for r in range(args.repeats):
                order = ("ours", "smplx") if r % 2 == 0 else ("smplx", "ours")
                for impl in order:
                    start, start_cpu = time.perf_counter(), time.process_time()
                    calls[impl]()
                    first[impl].append(time.perf_counter() - start)
                    for _ in range(iters[impl] - 1):
                        calls[impl]()
                    times[impl].append((time.perf_counter() - start) / iters[impl])
                    cpu[impl].append((time.process_time() - start_cpu) / iters[impl])
            row = {"batch": batch, "mode": mode, "iters": iters, "repeats": args.repeats,
                   "steal": steal_fraction(ticks, cpu_ticks())}
            for impl, values in times.items():
                q1, med, q3 = quartiles(values)
                c1, cmed, c3 = quartiles(cpu[impl])
                row[impl] = {"median_ms": med * 1e3, "q1_ms": q1 * 1e3, "q3_ms": q3 * 1e3,
                             "cpu_median_ms": cmed * 1e3, "cpu_q1_ms": c1 * 1e3,
                             "cpu_q3_ms": c3 * 1e3}
            row["ratio"] = row["ours"]["median_ms"] / row["smplx"]["median_ms"]
            # Each repeat's two timings are adjacent in time: the median of their ratios
            # is steadier than the ratio of medians when the machine's speed drifts.
            row["paired_ratio"] = statistics.median(
                o / s for o, s in zip(times["ours"], times["smplx"], strict=True)
            )
            row["cpu_ratio"] = row["ours"]["cpu_median_ms"] / row["smplx"]["cpu_median_ms"]
            for impl in ("ours", "smplx"):
                row[impl]["first_call_median_ms"] = statistics.median(first[impl]) * 1e3
            row["first_call_ratio"] = (row["ours"]["first_call_median_ms"]
                                       / row["smplx"]["first_call_median_ms"])
            for impl in ("ours", "smplx"):
                row[impl]["peak_mib"] = None
                peak = measure_memory(impl, batch, mode, args.memory_runs)
                if peak is not None:
                    row[impl]["peak_mib"] = peak / 2**20
            results.append(row)
            o, s = row["ours"], row["smplx"]
            parts = [
                f"B={batch:4d} {mode:16s} wall: ours {o['median_ms']:8.2f} ms "
                f"[{o['q1_ms']:.2f}, {o['q3_ms']:.2f}] smplx {s['median_ms']:8.2f} ms "
                f"[{s['q1_ms']:.2f}, {s['q3_ms']:.2f}] ratio {row['ratio']:.3f} "
                f"(paired {row['paired_ratio']:.3f})",
                f"cpu: ours {o['cpu_median_ms']:.2f} smplx {s['cpu_median_ms']:.2f} ratio "
                f"{row['cpu_ratio']:.3f}",
                f"first call of a repeat: ours {o['first_call_median_ms']:.2f} smplx "
                f"{s['first_call_median_ms']:.2f} ratio {row['first_call_ratio']:.3f}",
                f"calls/repeat {iters['ours']}/{iters['smplx']}",
            ]
            if o["peak_mib"] is not None and s["peak_mib"] is not None:
                parts.append(f"peak {o['peak_mib']:.1f} vs {s['peak_mib']:.1f} MiB")
            if row["steal"] is not None:
                parts.append(f"CPU stolen {100 * row['steal']:.0f}%")
            print(" | ".join(parts), flush=True)
    report = {
        "benchmark": "bench_smpl",
        "machine": {"platform": platform.platform(), "processor": platform.processor(),
                    "cpu": cpu_name(), "skinning_path": skinning_path(), "blend_path": blend_path(),
                    "cpu_count": os.cpu_count(), "torch_threads": torch.get_num_threads(),
                    "load_average": os.getloadavg()},
        "versions": {"python": platform.python_version(), "torch": torch.__version__,
                     "numpy": np.__version__, "smplx": getattr(smplx, "__version__", "?")},
        "model": {"vertices": N_VERTICES, "faces": N_FACES, "betas": N_BETAS,
                  "posedirs": 207, "dtype": "float32", "device": "cpu"},
        "results": results,
    }
    out = Path(__file__).resolve().parent / "results" / args.output
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(report, indent=2))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
