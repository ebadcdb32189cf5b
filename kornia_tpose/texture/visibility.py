"""Per-texel visibility: is a surface point the one the camera sees at its pixel?

A texel's 3D point ``P`` projects to the continuous screen position ``p = (u, v)``
with depth ``z``. It is visible when no other surface lies in front of it along its
line of sight. Two rules decide, both exact for closed, consistently oriented
meshes (SMPL, the synthetic body) away from silhouettes:

* **Facing.** A texel on a face turned away from the camera is hidden: the line
  of sight from it enters the body and has to leave it through a nearer face.
* **Occlusion.** The rasterizer knows the nearest face at pixel centres only, so
  the surface in front of ``p`` is reconstructed from the faces seen at the four
  pixel centres ``q`` around ``p`` (``floor(u) + {0, 1}``, ``floor(v) + {0, 1}``).
  A candidate face ``c`` (not the texel's own face ``o``) occludes the texel when
  it is nearer by more than the tolerance both *at p* (``c``'s plane evaluated at
  ``p``, trusted only when ``p`` is inside ``c`` or close to it: every barycentric
  coordinate ``>= -PLANE_MARGIN``) and *at q* (the z-buffer at ``q`` against ``o``'s
  plane evaluated at ``q``). Planes are linear in screen space for the
  weak-perspective camera (``1 / z`` linear for a perspective one).

Reading the z-buffer at the nearest pixel centre instead would make an error of
half a pixel times the surface's depth slope, which on grazing surfaces (near the
silhouette, where many texels crowd together) exceeds any sensible tolerance. The
two-sided test removes it: on the texel's own, convex surface a neighbouring face's
plane can overshoot at ``p`` but the z-buffer at ``q`` lies behind ``o``'s plane;
a real occluder is nearer in both. This agrees with open3d ray casting on about
99.9% of the texels of overlapping spheres and on about 95-99.2% of those of the
synthetic body (:mod:`kornia_tpose.reference.texture`); the rest are within a
pixel of a silhouette, of an occlusion boundary or of a curve where two closed
parts of the mesh intersect.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch

from kornia_tpose.core.check import check_floating, check_same_device, check_shape

__all__ = [
    "PLANE_MARGIN",
    "face_planes",
    "front_facing",
    "inside_image",
    "texel_occlusion",
    "texel_occlusion_naive",
]

#: How far outside a candidate face's screen triangle (in barycentric units) its
#: plane is still trusted to give the surface depth at a texel's position.
PLANE_MARGIN = 0.5


def inside_image(screen: torch.Tensor, image_size: Sequence[int]) -> torch.Tensor:
    """Whether screen points lie where all four bilinear taps are image pixels.

    Args:
        screen: ``(..., 2+)`` pixel coordinates ``(u, v, ...)`` (OpenCV centres).
        image_size: ``(H, W)``.

    Returns:
        ``(...)`` bool, ``0 <= u <= W - 1`` and ``0 <= v <= H - 1``.

    Convention:
        Pixel centres are integers (OpenCV). A point in the outer half-pixel band of
        the image would be sampled partly from the zero padding of ``grid_sample``, so
        it does not count as inside.

    Example:
        >>> inside_image(torch.tensor([[0.0, 0.0], [3.2, 1.0], [-0.1, 1.0]]), (2, 4))
        tensor([ True, False, False])
    """
    height, width = image_size
    u, v = screen[..., 0], screen[..., 1]
    return (u >= 0) & (u <= width - 1) & (v >= 0) & (v <= height - 1)


def front_facing(screen_vertices: torch.Tensor, faces: torch.Tensor) -> torch.Tensor:
    """Whether each face is turned towards the camera, from its screen-space winding.

    Args:
        screen_vertices: ``(B, N, 2+)`` pixel coordinates ``(u, v, ...)``.
        faces: ``(F, 3)`` int64, counter-clockwise seen from outside.

    Returns:
        ``(B, F)`` bool: the signed area
        ``(u1 - u0) (v2 - v0) - (v1 - v0) (u2 - u0)`` is negative.

    Convention:
        In the OpenCV camera frame (y down) an outward-facing counter-clockwise face
        appears clockwise in pixels, i.e. with negative signed area (the rasterizer's
        ``cull_backfaces`` rule). Edge-on faces (zero area) are not front-facing.

    Example:
        >>> screen = torch.tensor([[[0.0, 0.0], [0.0, 1.0], [1.0, 0.0]]])
        >>> front_facing(screen, torch.tensor([[0, 1, 2], [0, 2, 1]]))
        tensor([[ True, False]])
    """
    check_shape(faces, ["F", 3], "faces")
    tri = screen_vertices[:, faces.reshape(-1), :2].reshape(screen_vertices.shape[0], -1, 3, 2)
    d1, d2 = tri[:, :, 1] - tri[:, :, 0], tri[:, :, 2] - tri[:, :, 0]
    return d1[..., 0] * d2[..., 1] - d1[..., 1] * d2[..., 0] < 0


def face_planes(
    screen_vertices: torch.Tensor, faces: torch.Tensor, perspective: bool = False
) -> torch.Tensor:
    """Affine screen-space functions of every face: two barycentrics and the depth.

    Args:
        screen_vertices: ``(B, N, 3)`` ``(u, v, depth)``.
        faces: ``(F, 3)`` int64.
        perspective: interpolate ``1 / depth`` (perspective) instead of ``depth``.

    Returns:
        ``(B, F, 3, 3)``: row ``r`` holds ``(a, b, c)`` with value ``a u + b v + c``;
        rows are the barycentric weight of corner 0, of corner 1 (corner 2's is one
        minus both) and the interpolated ``depth`` (or ``1 / depth``). Degenerate faces
        (zero screen area) get ``-inf`` weights and ``nan`` depths.
    """
    batch = screen_vertices.shape[0]
    corners = screen_vertices[:, faces.reshape(-1)].reshape(batch, -1, 3, 3)
    (ax, ay, az), (bx, by, bz), (cx, cy, cz) = corners.permute(2, 3, 0, 1).contiguous()
    area = (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)
    degenerate = area.abs() <= 1e-12
    inv = 1.0 / torch.where(degenerate, torch.ones_like(area), area)
    if perspective:
        az, bz, cz = 1.0 / az, 1.0 / bz, 1.0 / cz
    wa = ((by - cy) * inv, (cx - bx) * inv, (bx * cy - by * cx) * inv)
    wb = ((cy - ay) * inv, (ax - cx) * inv, (cx * ay - cy * ax) * inv)
    da, db = az - cz, bz - cz
    depth = (da * wa[0] + db * wb[0], da * wa[1] + db * wb[1], da * wa[2] + db * wb[2] + cz)
    planes = torch.stack([*wa, *wb, *depth], dim=-1).reshape(batch, -1, 3, 3)
    dead = torch.tensor(
        [[0.0, 0.0, -torch.inf], [0.0, 0.0, -torch.inf], [torch.nan] * 3],
        dtype=area.dtype, device=area.device,
    )
    return torch.where(degenerate[..., None, None], dead, planes)


def _check_inputs(
    texel_screen: torch.Tensor,
    texel_faces: torch.Tensor,
    screen_vertices: torch.Tensor,
    faces: torch.Tensor,
    pix_to_face: torch.Tensor,
    zbuf: torch.Tensor,
    tolerance: torch.Tensor,
) -> dict[str, int]:
    check_floating(texel_screen, "texel_screen")
    dims = check_shape(texel_screen, ["B", "M", 3], "texel_screen")
    check_shape(texel_faces, ["M"], "texel_faces", dims)
    check_floating(screen_vertices, "screen_vertices", texel_screen.dtype)
    check_shape(screen_vertices, ["B", "N", 3], "screen_vertices", dims)
    check_shape(faces, ["F", 3], "faces", dims)
    check_shape(pix_to_face, ["B", "H", "W"], "pix_to_face", dims)
    check_shape(zbuf, ["B", "H", "W"], "zbuf", dims)
    check_shape(tolerance, ["B"], "tolerance", dims)
    check_same_device(
        {
            "texel_screen": texel_screen,
            "texel_faces": texel_faces,
            "screen_vertices": screen_vertices,
            "faces": faces,
            "pix_to_face": pix_to_face,
            "zbuf": zbuf,
            "tolerance": tolerance,
        }
    )
    return dims


@torch.no_grad()
def texel_occlusion(
    texel_screen: torch.Tensor,
    texel_faces: torch.Tensor,
    screen_vertices: torch.Tensor,
    faces: torch.Tensor,
    pix_to_face: torch.Tensor,
    zbuf: torch.Tensor,
    tolerance: torch.Tensor,
    perspective: bool = False,
    active: torch.Tensor | None = None,
) -> torch.Tensor:
    """Whether another surface lies in front of each texel (see the module text).

    Args:
        texel_screen: ``(B, M, 3)`` texel ``(u, v, depth)`` (pixels, camera depth).
        texel_faces: ``(M,)`` the face each texel lies on.
        screen_vertices: ``(B, N, 3)`` the mesh's ``(u, v, depth)``.
        faces: ``(F, 3)`` the mesh's faces.
        pix_to_face: ``(B, H, W)`` the rasterizer's nearest face per pixel (``-1``
            background), rasterized from ``screen_vertices`` and ``faces``.
        zbuf: ``(B, H, W)`` the rasterizer's depth per pixel.
        tolerance: ``(B,)`` depth slack: a face occludes a texel only when it is nearer
            by more than this.
        perspective: whether the depth is a perspective camera's z (interpolate
            ``1 / z``) or a weak-perspective depth (interpolate ``z``).
        active: optional ``(B, M)`` bool; texels where it is ``False`` (already known
            to be hidden) are skipped and reported as not occluded.

    Returns:
        ``(B, M)`` bool, ``True`` where a candidate face at the texel's position is
        nearer than its depth by more than ``tolerance``. Not differentiable.

    Convention:
        Pixel ``(row y, col x)`` is the rasterizer's sample at ``(u, v) = (x, y)``;
        the four candidates are the pixels ``(floor(v) + i, floor(u) + j)``,
        ``i, j in {0, 1}``, clamped to the image.
    """
    _check_inputs(
        texel_screen, texel_faces, screen_vertices, faces, pix_to_face, zbuf, tolerance
    )
    batch, count = texel_screen.shape[:2]
    height, width = pix_to_face.shape[1:]
    u, v, z = texel_screen.unbind(-1)
    x0, y0 = torch.floor(u).long(), torch.floor(v).long()
    offsets = torch.tensor([0, 1], device=u.device)
    xs = (x0[..., None, None] + offsets[None, None, None, :]).clamp(0, width - 1)
    ys = (y0[..., None, None] + offsets[None, None, :, None]).clamp(0, height - 1)
    xs, ys = (t.reshape(batch, count, 4) for t in torch.broadcast_tensors(xs, ys))
    flat = (ys * width + xs).reshape(batch, count * 4)
    cand = torch.gather(pix_to_face.reshape(batch, -1), 1, flat).reshape(batch, count, 4)
    pairs = (cand >= 0) & (cand != texel_faces[None, :, None])
    if active is not None:
        check_shape(active, [batch, count], "active")
        pairs &= active[..., None]
    index = torch.nonzero(pairs.reshape(-1)).squeeze(1)  # flat (b, m, k)
    texel = index // 4  # flat (b, m)
    b = texel // count
    planes = face_planes(screen_vertices, faces, perspective).reshape(-1, 9)
    num_faces = faces.shape[0]
    other = planes.index_select(0, b * num_faces + cand.reshape(-1).take(index)).T  # (9, P)
    own_face = b * num_faces + texel_faces.take(texel % count)
    own = planes.index_select(0, own_face)[:, 6:].T  # (3, P)
    pu, pv, pz = u.reshape(-1).take(texel), v.reshape(-1).take(texel), z.reshape(-1).take(texel)
    wa = other[0] * pu + other[1] * pv + other[2]
    wb = other[3] * pu + other[4] * pv + other[5]
    depth_p = other[6] * pu + other[7] * pv + other[8]
    least = torch.minimum(torch.minimum(wa, wb), 1.0 - wa - wb)
    pixel = flat.reshape(-1).take(index)
    own_q = own[0] * (pixel % width).to(u.dtype) + own[1] * (pixel // width).to(u.dtype) + own[2]
    if perspective:
        depth_p, own_q = 1.0 / depth_p, 1.0 / own_q
    tol = tolerance.take(b)
    near = (least >= -PLANE_MARGIN) & (depth_p < pz - tol)
    near &= zbuf.reshape(-1).take(b * (height * width) + pixel) < own_q - tol
    out = torch.zeros(batch * count, dtype=torch.bool, device=u.device)
    out[texel[near]] = True
    return out.reshape(batch, count)


def texel_occlusion_naive(
    texel_screen: torch.Tensor,
    texel_faces: torch.Tensor,
    screen_vertices: torch.Tensor,
    faces: torch.Tensor,
    pix_to_face: torch.Tensor,
    zbuf: torch.Tensor,
    tolerance: torch.Tensor,
    perspective: bool = False,
) -> torch.Tensor:
    """Loop reference of :func:`texel_occlusion` (same contract; slow, for tests)."""
    _check_inputs(
        texel_screen, texel_faces, screen_vertices, faces, pix_to_face, zbuf, tolerance
    )
    batch, count = texel_screen.shape[:2]
    height, width = pix_to_face.shape[1:]

    def plane(face: int, b: int, x: float, y: float) -> tuple[float, float]:
        (ax, ay, az), (bx, by, bz), (cx, cy, cz) = (
            [float(t) for t in screen_vertices[b, int(i)]] for i in faces[face]
        )
        area = (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)
        if abs(area) <= 1e-12:
            return float("nan"), -float("inf")
        wa = ((bx - x) * (cy - y) - (by - y) * (cx - x)) / area
        wb = ((cx - x) * (ay - y) - (cy - y) * (ax - x)) / area
        wc = 1.0 - wa - wb
        if perspective:
            depth = 1.0 / (wa / az + wb / bz + wc / cz)
        else:
            depth = wa * az + wb * bz + wc * cz
        return depth, min(wa, wb, wc)

    out = torch.zeros(batch, count, dtype=torch.bool)
    for b in range(batch):
        tol = float(tolerance[b])
        for m in range(count):
            u, v, z = (float(t) for t in texel_screen[b, m])
            own = int(texel_faces[m])
            x0, y0 = math.floor(u), math.floor(v)
            for y in (min(max(y0, 0), height - 1), min(max(y0 + 1, 0), height - 1)):
                for x in (min(max(x0, 0), width - 1), min(max(x0 + 1, 0), width - 1)):
                    face = int(pix_to_face[b, y, x])
                    if face < 0 or face == own:
                        continue
                    depth_p, least = plane(face, b, u, v)
                    own_q, _ = plane(own, b, float(x), float(y))
                    if (
                        least >= -PLANE_MARGIN
                        and depth_p < z - tol
                        and float(zbuf[b, y, x]) < own_q - tol
                    ):
                        out[b, m] = True
    return out.to(texel_screen.device)
