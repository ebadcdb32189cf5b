"""Procedural clothing-like texture maps for the synthetic benchmark's people.

Each subject gets its own texture in UV space: skin, hair, a shirt, trousers and
shoes, chosen per texel from the body part that skins it (the dominant joint of its
skinning weights) and from its position on the rest-pose surface; the shirt and
trousers carry stripes or checks that differ between the front and the back of the
body, which is what lets texture consistency tell a front view from a back view.
Patterns are defined on the 3D rest-pose surface, so they are continuous across UV
seams.
"""

from __future__ import annotations

import math

import torch

from kornia_tpose.core.check import check_shape
from kornia_tpose.texture.atlas import UVAtlas
from kornia_tpose.texture.mapper import texel_points

__all__ = ["clothing_texture", "REGIONS"]

REGIONS = ("skin", "hair", "shirt", "trousers", "shoes")

# SMPL joints (24-joint tree) -> region when worn with long sleeves.
_JOINT_REGION = {
    0: "trousers", 1: "trousers", 2: "trousers", 4: "trousers", 5: "trousers",
    7: "trousers", 8: "trousers", 10: "shoes", 11: "shoes",
    3: "shirt", 6: "shirt", 9: "shirt", 13: "shirt", 14: "shirt", 16: "shirt", 17: "shirt",
    18: "shirt", 19: "shirt", 12: "skin", 15: "skin", 20: "skin", 21: "skin",
    22: "skin", 23: "skin",
}


def _colour(g: torch.Generator, low: float = 0.1, high: float = 0.9) -> torch.Tensor:
    return low + (high - low) * torch.rand(3, generator=g, dtype=torch.float64)


def _pattern(points: torch.Tensor, g: torch.Generator, kind: str) -> torch.Tensor:
    """A {0, 1} pattern on 3D points ``(M, 3)``: stripes, checks or dots."""
    period = 0.04 + 0.06 * float(torch.rand((), generator=g, dtype=torch.float64))
    angle = math.pi * float(torch.rand((), generator=g, dtype=torch.float64))
    direction = torch.tensor([math.cos(angle), math.sin(angle), 0.0], dtype=torch.float64)
    if kind == "stripes":
        return (torch.sin(2 * math.pi * (points @ direction) / period) > 0).double()
    if kind == "checks":
        a = torch.sin(2 * math.pi * points[:, 0] / period)
        b = torch.sin(2 * math.pi * points[:, 1] / period)
        return ((a * b) > 0).double()
    cells = torch.remainder(points[:, :2] / period, 1.0) - 0.5
    return (cells.norm(dim=-1) < 0.25).double()


def clothing_texture(
    atlas: UVAtlas,
    rest_vertices: torch.Tensor,
    faces: torch.Tensor,
    lbs_weights: torch.Tensor,
    generator: torch.Generator,
) -> torch.Tensor:
    """Draw one subject's clothing texture ``(3, R, R)`` (values in ``[0, 1]``).

    Args:
        atlas: the UV atlas of the body's layout (resolution ``R``).
        rest_vertices: ``(N, 3)`` rest-pose vertices in the body frame (y up, z front).
        faces: ``(F, 3)`` int64 faces of the body.
        lbs_weights: ``(N, 24)`` skinning weights of an SMPL-layout body.
        generator: the random source: colours, patterns, sleeve and trouser length.

    Returns:
        The texture map, zero on texels outside the atlas.

    Raises:
        ShapeError: when ``rest_vertices`` is not ``(N, 3)``, ``lbs_weights`` not
            ``(N, 24)`` (an SMPL-layout body), or ``faces`` not ``(F, 3)`` with the
            atlas's face count.
        TypeError: when one of them is not a tensor.
        ValueError: when ``faces`` are not the atlas layout's (see
            :meth:`~kornia_tpose.texture.atlas.UVAtlas.check_faces`).

    Convention:
        Texture rows follow :class:`~kornia_tpose.texture.atlas.UVAtlas` (row 0 is
        the top, ``v`` near 1). "Front" means a rest-pose surface point with
        ``z`` above the body's mid-plane (the body faces +z).
    """
    dims = check_shape(rest_vertices, ["N", 3], "rest_vertices")
    check_shape(lbs_weights, ["N", 24], "lbs_weights (an SMPL-layout body)", dims)
    atlas.check_faces(faces)
    g = generator
    flat, texel_faces, bary = atlas.texels()
    verts = rest_vertices.detach().double()
    points = texel_points(verts[None], faces, texel_faces, bary.double())[0]
    weights = lbs_weights.detach().double()
    texel_weights = (bary.double()[:, :, None] * weights[faces[texel_faces]]).sum(1)
    joint = texel_weights.argmax(-1)
    short_sleeves = bool(torch.rand((), generator=g) < 0.5)
    shorts = bool(torch.rand((), generator=g) < 0.3)
    region = [_JOINT_REGION[int(j)] for j in joint]
    if short_sleeves:
        region = ["skin" if int(j) in (18, 19) else r for j, r in zip(joint, region)]
    if shorts:
        region = ["skin" if int(j) in (4, 5, 7, 8) else r for j, r in zip(joint, region)]
    head = weights.argmax(-1) == 15
    head_centre = verts[head].mean(0) if head.any() else verts.mean(0)
    mid_z = verts[:, 2].mean()
    is_front = points[:, 2] > mid_z
    hair = (joint == 15) & (
        (points[:, 1] > head_centre[1] + 0.03) | (points[:, 2] < head_centre[2] - 0.01)
    )
    colours = {
        "skin": torch.tensor([0.85, 0.65, 0.5], dtype=torch.float64) * (0.5 + 0.6 * _colour(g)),
        "hair": _colour(g, 0.0, 0.4),
        "shirt": _colour(g),
        "trousers": _colour(g, 0.05, 0.7),
        "shoes": _colour(g, 0.0, 0.3),
    }
    second = {name: _colour(g) for name in ("shirt", "trousers")}
    kinds = ("stripes", "checks", "dots")
    out = torch.zeros(flat.shape[0], 3, dtype=torch.float64)
    for name in REGIONS:
        sel = torch.tensor([r == name for r in region], dtype=torch.bool)
        if name == "hair":
            sel = hair
        elif name == "skin":
            sel = sel & ~hair
        if not sel.any():
            continue
        out[sel] = colours[name].clamp(0, 1)
        if name in second:
            front = _pattern(points[sel], g, kinds[int(torch.randint(3, (1,), generator=g))])
            back = _pattern(points[sel], g, kinds[int(torch.randint(3, (1,), generator=g))])
            mark = torch.where(is_front[sel], front, back)[:, None]
            out[sel] = (1 - mark) * out[sel] + mark * second[name]
    res = atlas.resolution
    texture = torch.zeros(3, res * res, dtype=torch.float64)
    texture[:, flat] = out.T
    texture = torch.where(texture.abs() < 1e-9, torch.zeros_like(texture), texture)
    return texture.reshape(3, res, res).float()
