"""The paper's training protocol (Table 1) and its multi-view variant (Table 5).

Three runs with the same data, regressor and budget, evaluated on held-out subjects
over several seeds (see :mod:`kornia_tpose.training.lightning.protocol`):

* (a) 2D keypoints + adversarial prior;
* (b) the same + texture and shape consistency within groups (and, for multi-view
  groups, mesh consistency with the views' extrinsics);
* (c) 3D supervision, the reference.

The **monocular** protocol groups the 5 frames of each clip (the person moves and
turns); the **multi-view** one groups the 4 calibrated views (90 degrees apart) of
each instant. Prints the CPU, the tables (MPJPE and PA-MPJPE per seed, mean, the
share of the (a)-(c) gap that (b) closes, and whether (b) beats (a) on every seed),
and writes ``results.json``, ``table1.md`` and ``table1.png`` into ``--out``.

Run: ``python -m benchmarks.table1 [--protocol both|monocular|multiview] [--seeds 3]
[--steps N] [--regressor keypoints|image] [--device cpu|cuda] [--jobs 2] [--out DIR]
[--quick]``. The default
runs the two protocols in two processes, within 60 minutes on a 2-core CPU (52 min
measured, AMD EPYC, on a machine shared with other jobs); ``--quick`` is CI's smoke
test.
"""

from __future__ import annotations

import argparse
import json
import logging
import multiprocessing
import os
import statistics
import sys
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path

import torch

from benchmarks.machine import cpu_name
from kornia_tpose.training.lightning.protocol import PROTOCOL_RUNS, ProtocolConfig, run_protocol
from kornia_tpose.training.synthetic.benchmark import SyntheticConfig

#: The validation data seeds (the evaluation's are 0, 1000, 2000, ...): every choice
#: of the protocol was made on data drawn from these, never on the evaluation's.
VALIDATION_SEED = 500


def protocol_config(name: str, args: argparse.Namespace) -> ProtocolConfig:
    """The configuration of protocol ``name`` (``"monocular"`` or ``"multiview"``)."""
    seed = VALIDATION_SEED if args.validation else 0
    if args.quick:
        data = SyntheticConfig(train_subjects=2, test_subjects=1, clips_per_subject=2,
                               frames_per_clip=3, image_size=32, texture_resolution=32,
                               seed=seed)
        config = ProtocolConfig(data=data, seeds=args.seeds or 1, steps=args.steps or 4,
                                groups_per_batch=2, texture_resolution=16, real_poses=64)
    else:
        config = ProtocolConfig(seeds=args.seeds or 3, steps=args.steps or 1000)
        config = replace(config, data=replace(config.data, seed=seed))
    keypoints = {}
    if args.keypoint_noise is not None:
        keypoints["keypoint_noise"] = args.keypoint_noise
    if args.keypoint_dropout is not None:
        keypoints["keypoint_dropout"] = args.keypoint_dropout
    config = replace(config, data=replace(config.data, **keypoints), regressor=args.regressor)
    if name == "multiview":
        views = 4 if not args.quick else 2
        train = config.data.train_subjects if args.quick else 16
        config = replace(config, grouping="instant", groups_per_batch=5 if not args.quick else 2,
                         data=replace(config.data, views=views, train_subjects=train))
    return config


def format_table(name: str, result: dict) -> str:
    """A plain-text table of one protocol's results."""
    runs = result["runs"]
    lines = [f"{name}: {'MPJPE':>8} {'PA-MPJPE':>9}   PA-MPJPE per seed (mm)"]
    for run, r in runs.items():
        per_seed = " ".join(f"{x:6.1f}" for x in r["pa_mpjpe"])
        lines.append(f"  ({run}) {statistics.fmean(r['mpjpe']):8.1f} "
                     f"{statistics.fmean(r['pa_mpjpe']):9.1f}   {per_seed}   {r['label']}")
    summary = result["summary"]
    if "gap_closed" in summary:
        lines.append(f"  (b) closes {100 * summary['gap_closed']:.1f}% of the (a)-(c) gap; "
                     f"beats (a) on every seed: {summary['b_beats_a_every_seed']}")
    return "\n".join(lines)


def markdown(results: dict[str, dict]) -> str:
    """The tables as Markdown (one row per run and protocol)."""
    rows = ["| protocol | run | MPJPE (mm) | PA-MPJPE (mm) | PA-MPJPE per seed |",
            "|---|---|---|---|---|"]
    for name, result in results.items():
        for run, r in result["runs"].items():
            seeds = ", ".join(f"{x:.1f}" for x in r["pa_mpjpe"])
            rows.append(f"| {name} | ({run}) {r['label']} | {statistics.fmean(r['mpjpe']):.1f} "
                        f"| {statistics.fmean(r['pa_mpjpe']):.1f} | {seeds} |")
    lines = ["\n".join(rows), ""]
    for name, result in results.items():
        summary = result["summary"]
        if "gap_closed" in summary:
            lines.append(f"- {name}: (b) closes {100 * summary['gap_closed']:.1f}% of the "
                         f"(a)-(c) gap; beats (a) on every seed: "
                         f"{summary['b_beats_a_every_seed']}")
    return "\n".join(lines) + "\n"


def figure(results: dict[str, dict], path: Path) -> None:
    """PA-MPJPE per seed and run, one panel per protocol."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(results), figsize=(5 * len(results), 3.6), squeeze=False)
    colours = {"a": "tab:red", "b": "tab:blue", "c": "tab:green"}
    for ax, (name, result) in zip(axes[0], results.items(), strict=True):
        runs = result["runs"]
        seeds = len(next(iter(runs.values()))["pa_mpjpe"])
        width = 0.8 / len(runs)
        for k, (run, r) in enumerate(runs.items()):
            xs = [s + (k - (len(runs) - 1) / 2) * width for s in range(seeds)]
            ax.bar(xs, r["pa_mpjpe"], width, color=colours.get(run), label=f"({run})")
        ax.set_xticks(range(seeds), [f"seed {s}" for s in range(seeds)])
        ax.set_ylabel("PA-MPJPE (mm)")
        ax.set_title(name)
        ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.table1",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("--protocol", choices=("both", "monocular", "multiview"),
                        default="both")
    parser.add_argument("--seeds", type=int, default=None, help="seeds (default 3)")
    parser.add_argument("--steps", type=int, default=None,
                        help="regressor updates per run (default 1000)")
    parser.add_argument("--keypoint-noise", type=float, default=None, metavar="PX",
                        help="standard deviation of the 2D keypoints' noise in pixels "
                        "(default: the benchmark's 1.0)")
    parser.add_argument("--keypoint-dropout", type=float, default=None, metavar="P",
                        help="probability that a keypoint is missing (default 0)")
    parser.add_argument("--regressor", choices=("keypoints", "image"), default="keypoints",
                        help="the keypoint lifter (default) or the image regressor (the "
                        "paper's architecture; needs far more updates, a GPU)")
    parser.add_argument("--body", choices=("auto", "anny", "synthetic"), default="auto")
    parser.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    parser.add_argument("--threads", type=int, default=1, help="CPU threads per run")
    parser.add_argument("--jobs", type=int, default=min(2, os.cpu_count() or 1),
                        help="protocols run in parallel processes (default: 2 where the "
                        "CPU has 2 cores; on a GPU use 1)")
    parser.add_argument("--out", default="benchmarks/results/table1", help="output folder")
    parser.add_argument("--quick", action="store_true", help="a tiny smoke configuration")
    parser.add_argument("--validation", action="store_true",
                        help="run on the validation seeds (for choosing settings)")
    return parser


def _stop_with_parent(parent: int) -> None:
    """Worker initializer: the worker ends when the process that started it does.

    A killed parent otherwise leaves its spawned workers training on (``kill`` of the
    ``python -m benchmarks.table1`` process does not reach them). On Linux the kernel
    sends the worker SIGTERM when its parent dies (``prctl(PR_SET_PDEATHSIG)``);
    elsewhere this does nothing.
    """
    if not sys.platform.startswith("linux"):
        return
    import ctypes
    import signal

    pr_set_pdeathsig = 1
    ctypes.CDLL(None, use_errno=True).prctl(pr_set_pdeathsig, int(signal.SIGTERM))
    if os.getppid() != parent:  # the parent (pid ``parent``) died before the request
        os._exit(1)


def _run_one(name: str, args: argparse.Namespace, loaded) -> dict:
    """Protocol ``name`` (in this process or a worker, which loads the body itself)."""
    logging.getLogger("pytorch_lightning").setLevel(logging.WARNING)
    logging.getLogger("lightning.pytorch").setLevel(logging.WARNING)
    torch.set_num_threads(max(1, args.threads))
    if loaded is None:
        from kornia_tpose.training.bodies import load_body

        loaded = load_body(args.body)[:2]
    body, layout = loaded
    config = protocol_config(name, args)
    return run_protocol(body, layout, config, device=args.device,
                        log=lambda line: print(f"{name} {line}", flush=True))


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.getLogger("pytorch_lightning").setLevel(logging.WARNING)
    logging.getLogger("lightning.pytorch").setLevel(logging.WARNING)
    torch.set_num_threads(max(1, args.threads))
    from kornia_tpose.training.bodies import load_body

    body, layout, body_name = load_body(args.body)
    names = ("monocular", "multiview") if args.protocol == "both" else (args.protocol,)
    print(f"CPU: {cpu_name()}; device {args.device}; torch threads {torch.get_num_threads()}; "
          f"body: {body_name}; seeds: {'validation' if args.validation else 'evaluation'}",
          flush=True)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    results, start = {}, time.perf_counter()
    jobs = max(1, min(args.jobs, len(names)))
    if jobs == 1:
        for name in names:
            results[name] = _run_one(name, args, (body, layout))
    else:  # one process per protocol (each with its own threads), the CPU's cores
        with ProcessPoolExecutor(jobs, mp_context=multiprocessing.get_context("spawn"),
                                 initializer=_stop_with_parent,
                                 initargs=(os.getpid(),)) as pool:
            futures = {name: pool.submit(_run_one, name, args, None) for name in names}
            results = {name: future.result() for name, future in futures.items()}
    for name in names:
        print(format_table(name, results[name]), flush=True)
    seconds = time.perf_counter() - start
    report = {"benchmark": "table1", "cpu": cpu_name(), "device": args.device,
              "threads": torch.get_num_threads(), "jobs": jobs, "body": body_name,
              "seeds": "validation" if args.validation else "evaluation",
              "seconds": seconds, "runs": PROTOCOL_RUNS, "protocols": results}
    (out / "results.json").write_text(json.dumps(report, indent=1, allow_nan=False))
    (out / "table1.md").write_text(markdown(results))
    figure(results, out / "table1.png")
    print(f"total {seconds / 60:.1f} min; wrote {out / 'results.json'}, table1.md, table1.png")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
