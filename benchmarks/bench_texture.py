"""Benchmark: texture-map extraction (A and V), forward + backward, vs an open3d pipeline.

Ours: :func:`kornia_tpose.texture.extract_texture_maps` on a batch of B views
(default 64 images of 224x224, texture R = 128, an SMPL-size mesh of about 6.9k
vertices and 13.8k faces), then ``backward`` of a loss on the texture.
Peer: the same texel points and projection in torch and ``grid_sample`` for the
colours (forward + backward), with the visibility from open3d ``RaycastingScene``:
for every view a scene is built from the posed mesh and one ray per valid texel is
cast towards the camera. Both run in the same process, alternating, median and
spread over repeats; the ratio is given as the ratio of the medians and as the median
of each repeat's own ratio (steadier when the machine's speed drifts).

The mesh is the synthetic SMPL-layout body with about 1.1k of its faces split in
four (positions and UV alike) to reach SMPL's size.

Run: ``python -m benchmarks.bench_texture [--views 64] [--size 224] [--resolution 128]``.
Writes ``benchmarks/results/bench_texture.json``.
"""

from __future__ import annotations

import os

# torch and open3d each bring an OpenMP runtime; with the default (active) wait
# policy the idle threads of one spin against the other's workers and both slow down
# by several times on a small machine. Passive waiting is fair to both.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import argparse
import json
import math
import platform
import resource
import statistics
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
import trimesh

from benchmarks.common import no_denormals, timed
from benchmarks.machine import machine_line
from kornia_tpose.body.synthetic import synthetic_smpl, synthetic_uv
from kornia_tpose.geometry import (
    WeakPerspectiveCamera,
    axis_angle_to_rotmat,
    pixels_to_normalized,
    rotmat_to_axis_angle,
)
from kornia_tpose.texture import UVAtlas, extract_texture_maps, inside_image, texel_points


def smpl_size_mesh(views: int, seed: int):
    """Posed vertices (B, N, 3), faces, uv, uv_faces of the refined synthetic body."""
    rng = np.random.default_rng(seed)
    model = synthetic_smpl()
    uv, uv_faces = synthetic_uv()
    faces = model.faces.numpy()
    split = np.sort(rng.choice(len(faces), size=1070, replace=False))
    pose = torch.from_numpy(rng.normal(0.0, 0.2, (views, 24, 3))).float()
    upright = axis_angle_to_rotmat(torch.tensor([[math.pi, 0.0, 0.0]]))
    yaw = axis_angle_to_rotmat(torch.from_numpy(rng.uniform(-3, 3, (views, 1)) * [0, 1, 0]).float())
    pose[:, 0] = rotmat_to_axis_angle(upright @ yaw)
    with torch.no_grad():
        posed = model(pose=pose).vertices.numpy()
    out = []
    for b in range(views):
        v, f = trimesh.remesh.subdivide(posed[b], faces, face_index=split)
        out.append(v)
    new_uv, new_uv_faces = trimesh.remesh.subdivide(uv, uv_faces, face_index=split)
    vertices = torch.from_numpy(np.stack(out)).float()
    return vertices, torch.from_numpy(f).long(), new_uv, new_uv_faces


def ours(images, vertices, faces, camera, atlas):
    vertices = vertices.clone().requires_grad_(True)
    maps = extract_texture_maps(images, vertices, faces, camera, atlas)
    (maps.texture * maps.visibility).square().mean().backward()
    return maps.visibility


def peer(images, vertices, faces, camera, atlas, size):
    import open3d as o3d

    vertices = vertices.clone().requires_grad_(True)
    flat, texel_faces, bary = atlas.texels()
    points = texel_points(vertices, faces, texel_faces, bary.float())
    pixels = camera.project_pixels(points, (size, size))
    grid = pixels_to_normalized(pixels, (size, size))
    colours = F.grid_sample(images, grid[:, None], align_corners=False)[:, :, 0]
    batch = images.shape[0]
    visible = torch.zeros(batch, flat.shape[0], dtype=torch.bool)
    cam_points = (points.detach() @ camera.rotation.transpose(1, 2)).numpy()
    cam_verts = (vertices.detach() @ camera.rotation.transpose(1, 2)).numpy()
    tris = faces.numpy().astype(np.uint32)
    direction = np.tile(np.float32([0.0, 0.0, -1.0]), (flat.shape[0], 1))
    for b in range(batch):
        scene = o3d.t.geometry.RaycastingScene()
        scene.add_triangles(o3d.core.Tensor(cam_verts[b]), o3d.core.Tensor(tris))
        origin = cam_points[b] - np.float32([0.0, 0.0, 2e-4])
        rays = np.concatenate([origin, direction], axis=1)
        hit = scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy()
        visible[b] = torch.from_numpy(~np.isfinite(hit))
    visible &= inside_image(pixels.detach(), (size, size))
    v = visible.to(colours.dtype)[:, None]
    (colours * v).square().mean().backward()
    return visible


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--views", type=int, default=64)
    parser.add_argument("--size", type=int, default=224)
    parser.add_argument("--resolution", type=int, default=128)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=None, help="torch intra-op threads")
    args = parser.parse_args()
    if args.threads is not None:
        torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    vertices, faces, uv, uv_faces = smpl_size_mesh(args.views, args.seed)
    atlas = UVAtlas.from_arrays(uv, uv_faces, args.resolution, faces=faces.numpy())
    g = torch.Generator().manual_seed(args.seed)
    images = no_denormals(torch.rand(args.views, 3, args.size, args.size, generator=g))
    rot = axis_angle_to_rotmat(0.2 * torch.randn(args.views, 3, generator=g))
    camera = WeakPerspectiveCamera(
        no_denormals(0.85 + 0.1 * torch.rand(args.views, generator=g)),
        no_denormals(0.05 * torch.randn(args.views, 2, generator=g)),
        no_denormals(rot),
    )
    print(machine_line(), flush=True)
    print(f"mesh: {vertices.shape[1]} vertices, {faces.shape[0]} faces; "
          f"{int(atlas.valid.sum())} valid texels at R={args.resolution}; "
          f"{args.views} views of {args.size}x{args.size}; torch threads "
          f"{torch.get_num_threads()}")
    ours(images, vertices, faces, camera, atlas)  # warm-up
    peer(images, vertices, faces, camera, atlas, args.size)
    t_ours, t_peer = [], []
    for _ in range(args.repeats):
        t_ours.append(timed(ours, images, vertices, faces, camera, atlas))
        t_peer.append(timed(peer, images, vertices, faces, camera, atlas, args.size))
    a = ours(images, vertices, faces, camera, atlas)[:, 0].reshape(args.views, -1)
    b = peer(images, vertices, faces, camera, atlas, args.size)
    flat = atlas.texels()[0]
    agreement = float((a[:, flat].bool() == b).float().mean())
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    med_o, med_p = statistics.median(t_ours), statistics.median(t_peer)
    # A repeat's two timings are adjacent in time: the median of their ratios is steadier
    # than the ratio of the medians when the machine's speed drifts.
    paired = statistics.median(o / p for o, p in zip(t_ours, t_peer, strict=True))
    result = {
        "views": args.views, "size": args.size, "resolution": args.resolution,
        "vertices": int(vertices.shape[1]), "faces": int(faces.shape[0]),
        "ours_ms": {"median": 1e3 * med_o, "min": 1e3 * min(t_ours), "max": 1e3 * max(t_ours)},
        "peer_ms": {"median": 1e3 * med_p, "min": 1e3 * min(t_peer), "max": 1e3 * max(t_peer)},
        "ratio": med_o / med_p,
        "paired_ratio": paired,
        "visibility_agreement": agreement,
        "peak_rss_mb": peak_mb,
        "machine": platform.platform(), "processor": platform.processor(),
        "torch": torch.__version__,
    }
    print(f"ours  {1e3 * med_o:8.1f} ms  [{1e3 * min(t_ours):.1f}, {1e3 * max(t_ours):.1f}]")
    print(f"peer  {1e3 * med_p:8.1f} ms  [{1e3 * min(t_peer):.1f}, {1e3 * max(t_peer):.1f}]")
    print(f"ratio {result['ratio']:.2f}, paired {paired:.2f} (target <= 0.7); "
          f"visibility agreement {agreement:.4f}; "
          f"peak RSS {peak_mb:.0f} MB")
    out = Path(__file__).parent / "results" / "bench_texture.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
