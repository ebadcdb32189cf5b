"""Benchmark: the full TexturePose loss step and its parts, forward + backward.

The step (B = 64 frames in 13 groups: 12 clips of 5 frames + 1 of 4, R = 128,
224 x 224 images, the synthetic SMPL-layout body):

1. body forward (``synthetic_smpl``) from axis-angle poses and betas;
2. texture-map extraction (``TextureMapper``) from the images, posed vertices and
   weak-perspective cameras;
3. the losses: texture consistency (all pairs in each group), shape consistency,
   keypoint reprojection, the LSGAN generator term on the discriminator's scores;
4. backward to the poses, betas and cameras.

Parts are timed alone on the same inputs, forward + backward each: the body, the
extraction (upstream gradient on the texture), the losses themselves (on detached
texture maps, betas, joints and scores: pairing, masking, normalisation,
reductions), the discriminator network, and the peer: the naive per-pair loop
reference ``texture_consistency_loss_naive`` against the vectorised texture loss.
The figure of merit is ``losses / extraction`` (target <= 0.10), from the medians
and, as a check on a shared machine, from the minima. Runs alternate within each
repeat; median and spread (min, max) over repeats. Peak memory: on CUDA
``torch.cuda.max_memory_allocated`` per part; on the CPU the process's peak RSS
after each part (parts run from the smallest to the largest, so the figures grow).

Run: ``python benchmarks/bench_loss_step.py [--device cpu|cuda] [--repeats 5]``.
Writes ``benchmarks/results/bench_loss_step.json``.
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import resource
import statistics
from pathlib import Path

import kornia
import numpy as np
import torch

from benchmarks.common import no_denormals, timed
from kornia_tpose.body.synthetic import synthetic_smpl, synthetic_uv
from kornia_tpose.geometry import WeakPerspectiveCamera
from kornia_tpose.losses import (
    keypoint_loss,
    lsgan_generator_loss,
    shape_consistency_loss,
    texture_consistency_loss,
    texture_consistency_loss_naive,
)
from kornia_tpose.models.discriminator import PoseShapeDiscriminator
from kornia_tpose.texture import TextureMapper, UVAtlas


def make_inputs(batch: int, group_size: int, size: int, device: torch.device, seed: int):
    gen = torch.Generator().manual_seed(seed)
    groups = torch.arange(batch) // group_size  # 64 -> 12 groups of 5 and one of 4
    clips = int(groups.max()) + 1
    base = 0.25 * torch.randn(clips, 24, 3, generator=gen)
    base[:, 0] = torch.tensor([math.pi, 0.0, 0.0])  # upright, facing the camera
    base[:, 0, 1] = 2 * math.pi * torch.rand(clips, generator=gen)
    pose = base[groups] + 0.05 * torch.randn(batch, 24, 3, generator=gen)
    betas = 0.5 * torch.randn(clips, 10, generator=gen)[groups]
    cam = torch.cat([0.9 + 0.05 * torch.rand(batch, 1, generator=gen),
                     0.05 * torch.randn(batch, 2, generator=gen)], dim=1)
    images = torch.rand(batch, 3, size, size, generator=gen)
    keypoints = torch.rand(batch, 24, 2, generator=gen) * 2 - 1
    confidence = (torch.rand(batch, 24, generator=gen) > 0.2).float()
    tensors = [no_denormals(x).to(device) for x in (pose, betas, cam, images, keypoints,
                                                    confidence)]
    return (*tensors, groups.to(device))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    parser.add_argument("--batch", type=int, default=64)
    parser.add_argument("--group-size", type=int, default=5)
    parser.add_argument("--resolution", type=int, default=128)
    parser.add_argument("--size", type=int, default=224)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--peer-repeats", type=int, default=2,
                        help="repeats of the slow naive-loop peer (it takes seconds per call)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="benchmarks/results/bench_loss_step.json")
    args = parser.parse_args()
    device = torch.device(args.device)

    smpl = synthetic_smpl(device=device)
    uv, uv_faces = synthetic_uv()
    atlas = UVAtlas.from_arrays(uv, uv_faces, args.resolution, faces=smpl.faces.cpu())
    mapper = TextureMapper(smpl.faces.cpu(), atlas).to(device)
    disc = PoseShapeDiscriminator().to(device)
    pose, betas, cam, images, keypoints, confidence, group = make_inputs(
        args.batch, args.group_size, args.size, device, args.seed
    )

    def body_forward(p, b):
        return smpl(pose=p, betas=b, pose_type="axis_angle")

    def losses(texture, visibility, b, joints, camera, scores):
        return (
            texture_consistency_loss(texture, visibility, group)
            + 0.1 * shape_consistency_loss(b, group)
            + keypoint_loss(joints, keypoints, confidence, camera=camera)
            + 0.01 * lsgan_generator_loss(scores)
        )

    def full_step() -> None:
        p, b, c = (x.detach().requires_grad_() for x in (pose, betas, cam))
        body = body_forward(p, b)
        camera = WeakPerspectiveCamera.from_vector(c)
        maps = mapper(images, body.vertices, camera)
        scores = disc(body.rotmats[:, 1:], body.betas)
        losses(maps.texture, maps.visibility, b, body.joints, camera, scores).backward()

    with torch.no_grad():
        body0 = body_forward(pose, betas)
        camera0 = WeakPerspectiveCamera.from_vector(cam)
        maps0 = mapper(images, body0.vertices, camera0)
        scores0 = disc(body0.rotmats[:, 1:], body0.betas)
    upstream = no_denormals(torch.randn(maps0.texture.shape, generator=torch.Generator()
                                        .manual_seed(1)).to(device))

    def body_only() -> None:
        p, b = pose.detach().requires_grad_(), betas.detach().requires_grad_()
        out = body_forward(p, b)
        (out.vertices.sum() + out.joints.sum()).backward()

    def extraction_only() -> None:
        v = body0.vertices.detach().requires_grad_()
        c = cam.detach().requires_grad_()
        maps = mapper(images, v, WeakPerspectiveCamera.from_vector(c))
        (maps.texture * upstream).sum().backward()

    def losses_only() -> None:
        t = maps0.texture.detach().requires_grad_()
        b = betas.detach().requires_grad_()
        j = body0.joints.detach().requires_grad_()
        c = cam.detach().requires_grad_()
        s = scores0.detach().requires_grad_()
        losses(t, maps0.visibility, b, j, WeakPerspectiveCamera.from_vector(c), s).backward()

    def texture_loss_only() -> None:
        t = maps0.texture.detach().requires_grad_()
        texture_consistency_loss(t, maps0.visibility, group).backward()

    def texture_loss_naive() -> None:
        t = maps0.texture.detach().requires_grad_()
        texture_consistency_loss_naive(t, maps0.visibility, group).backward()

    def discriminator_only() -> None:
        r = body0.rotmats[:, 1:].detach().requires_grad_()
        lsgan_generator_loss(disc(r, body0.betas)).backward()

    parts = {
        "texture_loss": texture_loss_only,
        "texture_loss_naive_peer": texture_loss_naive,
        "losses": losses_only,
        "discriminator": discriminator_only,
        "body": body_only,
        "extraction": extraction_only,
        "full_step": full_step,
    }
    times: dict[str, list[float]] = {k: [] for k in parts}
    memory: dict[str, float] = {}
    for name, fn in parts.items():  # warm-up and memory, smallest part first
        if device.type == "cuda":
            torch.cuda.reset_peak_memory_stats()
        fn()
        if device.type == "cuda":
            torch.cuda.synchronize()
            memory[name] = torch.cuda.max_memory_allocated() / 2**20
        else:
            memory[name] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    for repeat in range(args.repeats):
        for name, fn in parts.items():
            if name == "texture_loss_naive_peer" and repeat >= args.peer_repeats:
                continue
            times[name].append(timed(fn, device=device))

    def summary(values: list[float]) -> dict[str, float]:
        return {"median_s": statistics.median(values), "min_s": min(values),
                "max_s": max(values)}

    result = {
        "benchmark": "bench_loss_step",
        "config": {k: v for k, v in vars(args).items() if k != "out"},
        "pairs": int(sum(n * (n - 1) // 2 for n in torch.bincount(group).tolist())),
        "machine": {"platform": platform.platform(), "processor": platform.processor(),
                    "threads": torch.get_num_threads(),
                    "device_name": torch.cuda.get_device_name() if device.type == "cuda"
                    else "cpu"},
        "versions": {"torch": torch.__version__, "kornia": kornia.__version__,
                     "numpy": np.__version__, "python": platform.python_version()},
        "parts": {k: summary(v) for k, v in times.items()},
        "peak_memory_mib": memory,
        "peak_memory_kind": "cuda max_memory_allocated per part" if device.type == "cuda"
        else "process peak RSS after each part (cumulative)",
    }
    med = {k: v["median_s"] for k, v in result["parts"].items()}
    best = {k: v["min_s"] for k, v in result["parts"].items()}
    result["ratios"] = {
        "losses_over_extraction": med["losses"] / med["extraction"],
        "losses_over_extraction_of_minima": best["losses"] / best["extraction"],
        "texture_loss_over_extraction": med["texture_loss"] / med["extraction"],
        "naive_peer_over_vectorised_texture_loss":
            med["texture_loss_naive_peer"] / med["texture_loss"],
        "parts_sum_over_full_step": (med["body"] + med["extraction"] + med["losses"]
                                     + med["discriminator"]) / med["full_step"],
    }
    for name, stats in result["parts"].items():
        print(f"{name:26s} median {1000 * stats['median_s']:9.2f} ms "
              f"[{1000 * stats['min_s']:.2f}, {1000 * stats['max_s']:.2f}]  "
              f"peak {memory[name]:.0f} MiB")
    for name, value in result["ratios"].items():
        print(f"{name:40s} {value:.4f}")
    print(f"target losses / extraction <= 0.10: "
          f"{'met' if result['ratios']['losses_over_extraction'] <= 0.10 else 'NOT met'}")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
