"""The ceiling of image-plane supervision in the training protocol (issue #13's diagnostics).

Under the weak-perspective camera the texture term reaches a regressor only through
where its predicted surface projects in each training image
(``benchmarks.texture_signal``, measurement 2). Its best case is therefore an
*oracle*: run (a) of the monocular training protocol
(:mod:`~kornia_tpose.training.lightning.protocol`: 2D keypoints + adversarial prior,
the keypoint lifter, 1000 updates), with the true 2D projections of about 800 surface points
(every ``N // 800``-th vertex: 807 of Anny's, the benchmark's camera) added to every training
sample's keypoints as extra keypoints (:class:`~benchmarks.texture_signal.SurfaceMarkers`,
weighing together as much as the keypoints);
the lifter still sees only the 24 body keypoints as its input (``--regressor image``:
the image regressor, which sees the images only). A signal the texture
term can never beat: it ties every frame to the truth, on every surface point. Trained
beside (a) and (c) of :func:`~kornia_tpose.training.lightning.protocol.run_protocol`,
with the same data, seeds, initialisation and budget, on the **validation** seeds.

Prints the CPU and PA-MPJPE (mm) per seed with the share of the (a)-(c) gap closed;
writes ``training_ceiling.json`` into ``--out``. A single run of this protocol moves by
5-10 mm between initialisations and under changes that leave the loss the same
(``docs/demo.rst`` measures it): differences smaller than that need several
initialisations per seed to be read.

Run: ``python -m benchmarks.training_ceiling [--seeds 2] [--steps 1000]
[--regressor keypoints|image] [--device cpu|cuda] [--out DIR] [--quick]`` (about 5
minutes of CPU time per seed with the Anny body and the lifter).
"""

from __future__ import annotations

import json
import time
from dataclasses import replace
from pathlib import Path

import pytorch_lightning as pl
import torch
from torch import nn

from benchmarks.common import diagnostic_parser
from benchmarks.machine import cpu_name
from benchmarks.table1 import VALIDATION_SEED
from benchmarks.texture_signal import (
    SurfaceMarkers,
    oracle_confidence,
    oracle_targets,
    oracle_vertex_ids,
)
from kornia_tpose.geometry.rotations import axis_angle_to_rotmat
from kornia_tpose.models import PoseShapeDiscriminator
from kornia_tpose.training.bodies import load_body
from kornia_tpose.training.lightning.module import TexturePoseConfig, TexturePoseModule
from kornia_tpose.training.lightning.protocol import (
    ProtocolConfig,
    evaluate_module,
    gap_closed,
    group_loader,
    make_regressor,
    run_protocol,
    train_module,
)
from kornia_tpose.training.synthetic.benchmark import SyntheticConfig, make_synthetic_benchmark
from kornia_tpose.training.synthetic.motion import real_pose_pool


class FirstKeypoints(nn.Module):
    """A keypoint regressor that sees only the first ``count`` keypoints of its input."""

    def __init__(self, regressor: nn.Module, count: int):
        super().__init__()
        self.regressor, self.count = regressor, count

    def forward(self, keypoints: torch.Tensor, confidence: torch.Tensor):
        return self.regressor(keypoints[:, :self.count], confidence[:, :self.count])


def with_oracle(samples: list, targets: torch.Tensor) -> list:
    """The samples with ``targets[i]`` ``(M, 2)`` appended to sample ``i``'s keypoints.

    The appended points weigh together as much as the sample's keypoints
    (:func:`~benchmarks.texture_signal.oracle_confidence`).
    """
    if len(samples) != len(targets):
        raise ValueError(f"targets: expected one per sample ({len(samples)}), got "
                         f"{len(targets)}")
    return [replace(s, keypoints=torch.cat([s.keypoints, t]),
                    keypoint_confidence=torch.cat([s.keypoint_confidence,
                                                   oracle_confidence(s.keypoint_confidence,
                                                                     len(t))]))
            for s, t in zip(samples, targets, strict=True)]


def train_oracle(body, layout, config: ProtocolConfig, seed: int,
                 device: torch.device | str = "cpu") -> float:
    """PA-MPJPE (mm) of run (a) trained with the image-plane oracle, on one seed.

    The data, sampler, seeds, regressor and trainer are those of
    :func:`~kornia_tpose.training.lightning.protocol.run_protocol`'s run (a).
    """
    data = make_synthetic_benchmark(replace(config.data, seed=config.data.seed + 1000 * seed),
                                    body, layout)
    train = data.indices("train")
    ids = oracle_vertex_ids(int(body.faces.max()) + 1)
    targets = oracle_targets(body, ids, axis_angle_to_rotmat(data.pose[train]),
                             data.betas[train].to(data.images.dtype),
                             data.camera[train].to(data.images.dtype))
    samples = with_oracle(data.samples(train, grouping="clip", labels="keypoints"), targets)
    loader = group_loader(samples, config.groups_per_batch, seed)
    pl.seed_everything(seed, workers=False, verbose=False)
    net, inputs = make_regressor(config.regressor, body)
    if config.regressor == "keypoints":
        net = FirstKeypoints(net, body.num_joints)
    real = real_pose_pool(body.num_betas, config.real_poses, seed, data.config.beta_std)
    module = TexturePoseModule(
        net, SurfaceMarkers(body, ids),
        discriminator=PoseShapeDiscriminator(body.num_joints - 1, body.num_betas),
        real_poses=real,
        config=TexturePoseConfig(weights=config.weights["a"], lr=config.lr,
                                 discriminator_lr=config.lr, regressor_inputs=inputs,
                                 keypoint_joints=list(range(body.num_joints + len(ids)))))
    device = torch.device(device)
    train_module(module, loader, config.steps, device)
    return evaluate_module(module, body, data, "clip", device)["pa_mpjpe"]


def main(argv: list[str] | None = None) -> int:
    parser = diagnostic_parser(__doc__, seeds=2, steps=1000, steps_help="regressor updates",
                               out="benchmarks/results/training_ceiling")
    parser.add_argument("--regressor", choices=("keypoints", "image"), default="keypoints",
                        help="the keypoint lifter (the protocol's) or the image regressor")
    parser.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    body, layout, name = load_body(args.body)
    config = ProtocolConfig(data=replace(ProtocolConfig().data, seed=VALIDATION_SEED),
                            seeds=args.seeds, steps=args.steps, runs=("a", "c"),
                            regressor=args.regressor)
    if args.quick:
        config = replace(config, data=SyntheticConfig(
            train_subjects=2, test_subjects=1, clips_per_subject=2, frames_per_clip=3,
            image_size=32, texture_resolution=32, seed=VALIDATION_SEED),
            groups_per_batch=2, real_poses=64)
    print(f"cpu: {cpu_name()}; body: {name}; validation seeds "
          f"{[VALIDATION_SEED + 1000 * s for s in range(args.seeds)]}; {args.steps} updates; "
          f"{args.regressor} regressor")
    start = time.process_time()
    base = run_protocol(body, layout, config, device=args.device)["runs"]
    rows = {"a": base["a"]["pa_mpjpe"],
            "a + oracle": [train_oracle(body.cpu(), layout, config, seed, args.device)
                           for seed in range(args.seeds)],
            "c": base["c"]["pa_mpjpe"]}
    print("PA-MPJPE (mm) per seed; in brackets the share of the (a)-(c) gap closed")
    for run, values in rows.items():
        cells = [f"{v:6.1f} ({100 * gap_closed(a, v, c):4.0f}%)"
                 for v, a, c in zip(values, rows["a"], rows["c"], strict=True)]
        print(f"  {run:<11} " + "  ".join(cells))
    print(f"CPU time {time.process_time() - start:.0f} s")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "training_ceiling.json").write_text(json.dumps(
        {"body": name, "cpu": cpu_name(), "steps": args.steps, "regressor": args.regressor,
         "pa_mpjpe": rows}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
