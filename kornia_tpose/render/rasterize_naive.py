"""A slow, obviously-correct rasterizer: loops over meshes, faces and pixels."""

from __future__ import annotations

import math

import torch

from kornia_tpose.render.fragments import Fragments
from kornia_tpose.render.rasterize import check_raster_inputs

__all__ = ["rasterize_naive"]


def _edge(ax: float, ay: float, bx: float, by: float, px: float, py: float) -> float:
    """Twice the signed area of (a, b, p): positive when p is left of a->b (y up)."""
    return (bx - ax) * (py - ay) - (by - ay) * (px - ax)


def rasterize_naive(
    screen_vertices: torch.Tensor,
    faces: torch.Tensor,
    image_size: tuple[int, int],
    perspective: bool = False,
    cull_backfaces: bool = False,
) -> Fragments:
    """Reference rasterizer with the contract of :func:`~kornia_tpose.render.rasterize`.

    Visits every face of every mesh in index order and every pixel centre of its
    bounding box, in Python double precision; a face replaces the stored one only when
    strictly nearer, which gives the lower face index on equal depths. Meant for tests
    on tiny meshes (a few dozen faces, images of a few dozen pixels).

    Convention:
        The same as :func:`~kornia_tpose.render.rasterize`: pixel (row ``y``, column
        ``x``) is sampled at ``(u, v) = (x, y)``; boundary points are covered; nearest
        depth wins, then the lower face index.

    Args:
        screen_vertices: ``(B, N, 3)`` ``(u, v, depth)`` per vertex.
        faces: ``(F, 3)`` ``int64``.
        image_size: ``(H, W)``.
        perspective: perspective-correct barycentrics and camera-z depth.
        cull_backfaces: skip faces with signed area ``>= 0``.

    Returns:
        :class:`~kornia_tpose.render.fragments.Fragments` on the input's device and dtype.

    Raises:
        ShapeError: when ``screen_vertices`` is not ``(B, N, 3)`` or ``faces`` not
            ``(F, 3)``.
        TypeError: when ``screen_vertices`` is not a floating-point tensor or
            ``faces`` not an ``int64`` tensor.
        ValueError: when a face index is out of ``[0, N - 1]``, ``faces`` is on another
            device than ``screen_vertices``, or ``image_size`` is not two positive ints.

    Example:
        >>> import torch
        >>> verts = torch.tensor([[[0.0, 0.0, 1.0], [3.0, 0.0, 1.0], [0.0, 3.0, 1.0]]])
        >>> rasterize_naive(verts, torch.tensor([[0, 1, 2]]), (2, 2)).pix_to_face[0]
        tensor([[0, 0],
                [0, 0]])
    """
    height, width = check_raster_inputs(screen_vertices, faces, image_size)
    verts = screen_vertices.detach().cpu().double().tolist()
    face_list = faces.cpu().tolist()
    batch = len(verts)
    pix_to_face = [[[-1] * width for _ in range(height)] for _ in range(batch)]
    bary = [[[[0.0, 0.0, 0.0] for _ in range(width)] for _ in range(height)] for _ in range(batch)]
    zbuf = [[[math.inf] * width for _ in range(height)] for _ in range(batch)]
    for b in range(batch):
        for f, (i0, i1, i2) in enumerate(face_list):
            (x0, y0, z0), (x1, y1, z1), (x2, y2, z2) = verts[b][i0], verts[b][i1], verts[b][i2]
            coords = (x0, y0, z0, x1, y1, z1, x2, y2, z2)
            if not all(math.isfinite(c) for c in coords):
                continue
            if perspective and min(z0, z1, z2) <= 0:
                continue
            area = _edge(x0, y0, x1, y1, x2, y2)
            if area == 0 or (cull_backfaces and area >= 0):
                continue
            for y in range(max(0, math.ceil(min(y0, y1, y2))),
                           min(height - 1, math.floor(max(y0, y1, y2))) + 1):
                for x in range(max(0, math.ceil(min(x0, x1, x2))),
                               min(width - 1, math.floor(max(x0, x1, x2))) + 1):
                    w = (_edge(x1, y1, x2, y2, x, y), _edge(x2, y2, x0, y0, x, y),
                         _edge(x0, y0, x1, y1, x, y))
                    if not all(wi * area >= 0 for wi in w):
                        continue
                    lam = [wi / area for wi in w]
                    if perspective:
                        q = [lam[0] / z0, lam[1] / z1, lam[2] / z2]
                        depth = 1.0 / sum(q)
                        lam = [qi * depth for qi in q]
                    else:
                        depth = lam[0] * z0 + lam[1] * z1 + lam[2] * z2
                    if depth < zbuf[b][y][x]:
                        zbuf[b][y][x] = depth
                        pix_to_face[b][y][x] = f
                        bary[b][y][x] = lam
    device, dtype = screen_vertices.device, screen_vertices.dtype
    return Fragments(
        pix_to_face=torch.tensor(pix_to_face, dtype=torch.int64, device=device).view(
            batch, height, width
        ),
        bary=torch.tensor(bary, dtype=dtype, device=device).view(batch, height, width, 3),
        zbuf=torch.tensor(zbuf, dtype=dtype, device=device).view(batch, height, width),
        num_faces=len(face_list),
    )
