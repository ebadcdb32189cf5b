"""Benchmark: rasterize 64 views of an SMPL-size mesh at 224x224 vs open3d ray casting.

Ours: ``kornia_tpose.render.rasterize`` on the whole batch of views (weak-perspective
screen vertices). Peer: open3d ``RaycastingScene``, built and cast for each view
(orthographic rays along +z from every pixel centre), which gives the same face-index
image. Both run in the same process, alternating, median and spread over repeats.
open3d is optional (the ``reference`` extra): without it the peer is skipped and the
report says so (``"open3d": null``, its timings and the agreement ``null``).

Run: ``python benchmarks/bench_rasterize.py [--views 64] [--size 224] [--repeats 7]
[--device cuda] [--out FILE]``. Writes ``--out`` (JSON; by default
``benchmarks/results/bench_rasterize.json``).
"""

from __future__ import annotations

import os

# torch and open3d each bring an OpenMP runtime; with the default (active) wait policy
# the idle threads of one spin against the other's workers and both slow down by
# several times on a small machine. Passive waiting is fair to both.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import argparse
import importlib.util
import json
import platform
import resource
import statistics
from pathlib import Path

import numpy as np
import torch
import trimesh

from benchmarks.common import timed
from kornia_tpose.geometry import WeakPerspectiveCamera, axis_angle_to_rotmat
from kornia_tpose.render import rasterize


def humanoid_mesh() -> tuple[np.ndarray, np.ndarray]:
    """A T-posed capsule humanoid of SMPL size (about 6.9k vertices, 13.8k faces), y up."""
    parts = [trimesh.creation.icosphere(subdivisions=3, radius=0.14)]
    parts[0].apply_translation([0.0, 0.66, 0.0])

    def capsule(length: float, radius: float, start, direction) -> trimesh.Trimesh:
        mesh = trimesh.creation.capsule(height=length, radius=radius, count=[32, 39])
        axis = np.asarray(direction, dtype=float)
        mesh.apply_transform(trimesh.geometry.align_vectors([0, 0, 1], axis))
        mesh.apply_translation(np.asarray(start) + axis * length / 2)
        return mesh

    parts.append(capsule(0.5, 0.2, [0.0, -0.05, 0.0], [0, 1, 0]))
    for side in (-1.0, 1.0):
        parts.append(capsule(0.55, 0.07, [side * 0.25, 0.38, 0.0], [side, 0, 0]))
        parts.append(capsule(0.75, 0.1, [side * 0.1, -0.15, 0.0], [0, -1, 0]))
    mesh = trimesh.util.concatenate(parts)
    vertices = np.asarray(mesh.vertices)
    vertices = vertices - (vertices.max(0) + vertices.min(0)) / 2
    return vertices, np.asarray(mesh.faces)


def make_views(vertices: np.ndarray, views: int, size: int, seed: int) -> torch.Tensor:
    """Screen vertices (views, N, 3) of the humanoid under random weak-perspective cameras."""
    gen = torch.Generator().manual_seed(seed)
    verts = torch.as_tensor(vertices, dtype=torch.float32)[None].expand(views, -1, -1)
    upright = torch.tensor([torch.pi, 0.0, 0.0]).expand(views, 3)
    spin = torch.zeros(views, 3)
    spin[:, 1] = torch.rand(views, generator=gen) * 2 * torch.pi
    spin[:, 0] = (torch.rand(views, generator=gen) - 0.5) * 0.6
    rotation = axis_angle_to_rotmat(upright) @ axis_angle_to_rotmat(spin)
    scale = 1.0 + 0.1 * torch.rand(views, generator=gen)
    translation = (torch.rand(views, 2, generator=gen) - 0.5) * 0.2
    camera = WeakPerspectiveCamera(scale, translation, rotation)
    screen = camera.to_screen(verts.contiguous(), (size, size))
    screen = torch.where(screen.abs() < 1e-9, torch.zeros_like(screen), screen)
    return screen.contiguous()


def ours(screen: torch.Tensor, faces: torch.Tensor, size: int) -> None:
    rasterize(screen, faces, (size, size))


def open3d_views(screen: np.ndarray, faces: np.ndarray, size: int) -> list[np.ndarray]:
    import open3d as o3d

    ys, xs = np.meshgrid(np.arange(size, dtype=np.float32), np.arange(size, dtype=np.float32),
                         indexing="ij")
    tri = faces.astype(np.uint32)
    ids = []
    for view in screen:
        z0 = float(view[:, 2].min()) - 1.0
        rays = np.stack([xs, ys, np.full_like(xs, z0), np.zeros_like(xs), np.zeros_like(xs),
                         np.ones_like(xs)], axis=-1)
        scene = o3d.t.geometry.RaycastingScene()
        scene.add_triangles(o3d.core.Tensor(view), o3d.core.Tensor(tri))
        ids.append(scene.cast_rays(o3d.core.Tensor(rays))["primitive_ids"].numpy())
    return ids


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--views", type=int, default=64)
    parser.add_argument("--size", type=int, default=224)
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--out", default=str(Path(__file__).parent / "results"
                                             / "bench_rasterize.json"),
                        help="the JSON report (default: benchmarks/results/)")
    args = parser.parse_args()
    peer = importlib.util.find_spec("open3d") is not None
    if not peer:
        print("open3d is not installed: the open3d peer (agreement and timings) is skipped")

    vertices, faces_np = humanoid_mesh()
    screen = make_views(vertices, args.views, args.size, args.seed)
    screen_np = screen.numpy().astype(np.float32)
    faces = torch.as_tensor(faces_np, dtype=torch.int64)
    screen_dev, faces_dev = screen.to(args.device), faces.to(args.device)
    sync = torch.cuda.synchronize if args.device.startswith("cuda") else (lambda: None)

    def run_ours() -> None:
        ours(screen_dev, faces_dev, args.size)
        sync()

    frags = rasterize(screen_dev, faces_dev, (args.size, args.size))
    coverage = float(frags.mask.float().mean())
    agreement, o3d_version = None, None
    if peer:
        import open3d as o3d

        o3d_version = o3d.__version__
        # Untimed: the face images agree with open3d's (misses are INVALID_ID = 2**32 - 1).
        ref = np.stack(open3d_views(screen_np, faces_np, args.size)).astype(np.int64)
        ref[ref == 2**32 - 1] = -1
        ours_ids = frags.pix_to_face.cpu().numpy()
        either = (ours_ids >= 0) | (ref >= 0)
        agreement = float(((ours_ids == ref) & either).sum() / either.sum())
        open3d_views(screen_np[:2], faces_np, args.size)
    run_ours()
    t_ours, t_o3d = [], []
    for _ in range(args.repeats):
        t_ours.append(timed(run_ours))
        if peer:
            t_o3d.append(timed(open3d_views, screen_np, faces_np, args.size))
    med_ours = statistics.median(t_ours)
    med_o3d = statistics.median(t_o3d) if peer else None
    result = {
        "benchmark": "rasterize",
        "views": args.views,
        "image_size": args.size,
        "vertices": int(vertices.shape[0]),
        "faces": int(faces_np.shape[0]),
        "coverage": coverage,
        "agreement_with_open3d": agreement,
        "device": args.device,
        "ours_ms_per_view": 1e3 * med_ours / args.views,
        "ours_spread_ms": [1e3 * min(t_ours) / args.views, 1e3 * max(t_ours) / args.views],
        "open3d_ms_per_view": 1e3 * med_o3d / args.views if peer else None,
        "open3d_spread_ms": ([1e3 * min(t_o3d) / args.views, 1e3 * max(t_o3d) / args.views]
                             if peer else None),
        "ratio_ours_over_open3d": med_ours / med_o3d if peer else None,
        "peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        "torch": torch.__version__,
        "open3d": o3d_version,
        "threads": torch.get_num_threads(),
        "omp_wait_policy": os.environ.get("OMP_WAIT_POLICY"),
        "machine": platform.platform(),
        "processor": platform.processor(),
    }
    if args.device.startswith("cuda"):
        result["cuda_peak_mib"] = torch.cuda.max_memory_allocated() / 2**20
        result["gpu"] = torch.cuda.get_device_name()
    print(json.dumps(result, indent=2))
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
