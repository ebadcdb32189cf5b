"""Two overlapping UV spheres seen by a random weak-perspective camera (texture tests)."""

from __future__ import annotations

import numpy as np
import torch
from texture_meshes import uv_sphere

from kornia_tpose.geometry import WeakPerspectiveCamera, axis_angle_to_rotmat


def two_spheres(n_lat: int = 12, n_lon: int = 16):
    v, f, uv, uf = uv_sphere(n_lat, n_lon, 0.3)
    verts = np.concatenate([v + [0.2, 0.0, 0.0], v * [1.0, 1.2, 0.8] + [-0.15, 0.1, -0.45]])
    faces = np.concatenate([f, f + len(v)])
    uv2 = np.concatenate([uv * [0.5, 1.0], uv * [0.5, 1.0] + [0.5, 0.0]])
    uf2 = np.concatenate([uf, uf + len(uv)])
    return verts, faces, uv2, uf2


def camera(seed: int, batch: int = 1, dtype=torch.float64) -> WeakPerspectiveCamera:
    g = torch.Generator().manual_seed(seed)
    rot = axis_angle_to_rotmat(0.6 * torch.randn(batch, 3, generator=g, dtype=torch.float64))
    scale = 1.0 + 0.3 * torch.rand(batch, generator=g, dtype=torch.float64)
    shift = 0.1 * torch.randn(batch, 2, generator=g, dtype=torch.float64)
    return WeakPerspectiveCamera(scale, shift, rot).to(dtype=dtype)


def smooth_images(batch, size, dtype, device):
    """Smooth, non-constant test images ``(B, 3, H, W)`` in ``[0.1, 0.9]``."""
    y, x = torch.meshgrid(torch.linspace(0, 1, size[0]), torch.linspace(0, 1, size[1]),
                          indexing="ij")
    img = torch.stack([torch.sin(3 * x + 1), torch.cos(2 * y), x * y])
    return (0.5 + 0.4 * img)[None].repeat(batch, 1, 1, 1).to(dtype=dtype, device=device)
