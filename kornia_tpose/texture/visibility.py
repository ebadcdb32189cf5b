"""Per-texel visibility: does the line of sight from a surface point meet the mesh?

A texel's 3D point ``P`` projects to the continuous screen position ``p = (u, v)``
with depth ``z``. It is **occluded** when some face of the mesh covers ``p`` (the
screen triangle contains it, edges included) and is nearer than ``z - tolerance``
there. That is ray casting done in screen space: the line of sight of ``p`` is the
set of points that project to ``p``, so a face crosses it exactly when its screen
triangle contains ``p``, and the face's depth there is its plane evaluated at ``p``
(``depth`` is affine in ``(u, v)`` for the weak-perspective camera, ``1 / depth``
for a perspective one). No z-buffer is involved, so the answer does not depend on
the image resolution: faces smaller than a pixel, slivers in folds and the curves
where two closed parts of a mesh intersect are all found, and the result equals
open3d ray casting (``RaycastingScene``, rays from the texel towards the camera) on
all but a few texels in ten thousand (:mod:`kornia_tpose.reference.texture`).

Finding the faces that cover each point, without a loop over either: the points
are sorted into cells of ``1 / ROW_CELLS`` pixel rows by ``1 / COLUMN_CELLS`` pixel
columns; every face is cut into the cell rows it spans; on each row the part of
the triangle inside the row spans a range of columns, hence one contiguous run of
the sorted points. The face is tested against that run (a ``WINDOW`` of points at a
time, so that the face's coefficients broadcast instead of being gathered): first
its depth plane (most pairs are a point in front of the face, or on it), then, for
the pairs where the face is nearer, the barycentric coordinates. Work is done a
few views and a bounded number of pairs at a time, so that the temporaries stay in
the CPU caches, and on the CPU two such chunks run at once
(:func:`~kornia_tpose.core.parallel.run_chunks`; about 1.6x on two cores).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch

from kornia_tpose.core.check import check_floating, check_same_device, check_shape
from kornia_tpose.core.parallel import run_chunks
from kornia_tpose.geometry.camera import check_image_size

__all__ = [
    "COLUMN_CELLS",
    "ROW_CELLS",
    "WINDOW",
    "front_facing",
    "inside_image",
    "texel_occlusion",
    "texel_occlusion_naive",
]

#: Point cells per pixel: ``COLUMN_CELLS`` along ``u`` (a row), ``ROW_CELLS`` along ``v``.
COLUMN_CELLS = 4
ROW_CELLS = 1
#: Points tested against one face at once (a run shorter than this is padded with the
#: points after it, which are tested too: every tested pair is a true test).
WINDOW = 4
# Views whose points are sorted together, and (face, point window) pairs per block.
_POINTS_PER_CHUNK = 1 << 16
_WINDOWS_PER_BLOCK = 1 << 15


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


def _check_inputs(
    texel_screen: torch.Tensor,
    screen_vertices: torch.Tensor,
    faces: torch.Tensor,
    tolerance: torch.Tensor,
    image_size: Sequence[int],
    active: torch.Tensor | None,
) -> tuple[tuple[int, int], torch.Tensor]:
    """Check the arguments; return ``(H, W)`` and the texels to look up (``(B, M)`` bool)."""
    check_floating(texel_screen, "texel_screen")
    dims = check_shape(texel_screen, ["B", "M", 3], "texel_screen")
    check_floating(screen_vertices, "screen_vertices", texel_screen.dtype)
    check_shape(screen_vertices, ["B", "N", 3], "screen_vertices", dims)
    check_shape(faces, ["F", 3], "faces", dims)
    if faces.dtype != torch.int64:
        raise TypeError(f"faces: expected dtype torch.int64, got {faces.dtype}")
    check_floating(tolerance, "tolerance", texel_screen.dtype)
    check_shape(tolerance, ["B"], "tolerance", dims)
    if active is not None:
        check_shape(active, ["B", "M"], "active", dims)
        if active.dtype != torch.bool:
            raise TypeError(f"active: expected dtype torch.bool, got {active.dtype}")
    check_same_device(
        {"texel_screen": texel_screen, "screen_vertices": screen_vertices, "faces": faces,
         "tolerance": tolerance, "active": active}
    )
    height, width = check_image_size(image_size)
    query = inside_image(texel_screen, (height, width))
    if active is not None:
        query = query & active
    return (height, width), query


@torch.no_grad()
def texel_occlusion(
    texel_screen: torch.Tensor,
    screen_vertices: torch.Tensor,
    faces: torch.Tensor,
    tolerance: torch.Tensor,
    image_size: Sequence[int],
    perspective: bool = False,
    active: torch.Tensor | None = None,
) -> torch.Tensor:
    """Whether a face of the mesh lies in front of each texel (see the module text).

    Args:
        texel_screen: ``(B, M, 3)`` texel ``(u, v, depth)`` (pixels, camera depth).
        screen_vertices: ``(B, N, 3)`` the mesh's ``(u, v, depth)``, one mesh per view.
        faces: ``(F, 3)`` int64, the mesh's faces (either winding; all faces occlude).
        tolerance: ``(B,)`` depth slack: a face occludes a texel only where it is nearer
            than the texel's depth by more than this (in depth units), so that the
            texel's own face and its neighbours never do.
        image_size: ``(H, W)``; texels are looked up only where they project inside the
            image (see :func:`inside_image`) and reported as not occluded elsewhere.
        perspective: whether the depth is a perspective camera's z (``1 / z`` is then
            the affine screen-space quantity; faces with a corner at ``z <= 0`` are
            skipped, as the rasterizer does) or a weak-perspective depth.
        active: optional ``(B, M)`` bool; texels where it is ``False`` (already known to
            be hidden) are skipped and reported as not occluded.

    Returns:
        ``(B, M)`` bool, ``True`` where a face covers the texel's screen position and is
        nearer there than its depth minus ``tolerance``. Not differentiable.

    Convention:
        Screen positions are OpenCV pixels (``u`` right, ``v`` down, pixel centres at
        integers) and depth grows away from the camera. A point on a face's edge or
        corner is covered by it. Faces of zero screen area cover nothing.

    Example:
        >>> screen = torch.tensor([[[0.0, 0.0, 1.0], [4.0, 0.0, 1.0], [0.0, 4.0, 1.0]]])
        >>> texels = torch.tensor([[[1.0, 1.0, 2.0], [1.0, 1.0, 1.0], [3.5, 3.5, 2.0]]])
        >>> texel_occlusion(texels, screen, torch.tensor([[0, 1, 2]]),
        ...                 torch.tensor([0.01]), (5, 5))
        tensor([[ True, False, False]])
    """
    size, query = _check_inputs(texel_screen, screen_vertices, faces, tolerance, image_size,
                                active)
    batch, count = texel_screen.shape[:2]
    out = torch.zeros(batch, count, dtype=torch.bool, device=texel_screen.device)
    step = max(1, _POINTS_PER_CHUNK // max(count, 1))
    chunks = [slice(first, min(first + step, batch)) for first in range(0, batch, step)]

    def work(views: slice) -> None:
        with torch.no_grad():  # grad mode is per thread
            out[views] = _occlusion_chunk(
                texel_screen[views], screen_vertices[views], faces, tolerance[views], size,
                perspective, query[views],
            )

    run_chunks(work, chunks, texel_screen.device)
    return out


def texel_occlusion_naive(
    texel_screen: torch.Tensor,
    screen_vertices: torch.Tensor,
    faces: torch.Tensor,
    tolerance: torch.Tensor,
    image_size: Sequence[int],
    perspective: bool = False,
    active: torch.Tensor | None = None,
) -> torch.Tensor:
    """Loop reference of :func:`texel_occlusion` (same contract; slow, for tests).

    Every queried texel is tested against every face, in float64, with barycentric
    coordinates from signed areas.
    """
    _, query = _check_inputs(texel_screen, screen_vertices, faces, tolerance, image_size,
                             active)
    batch, count = texel_screen.shape[:2]
    out = torch.zeros(batch, count, dtype=torch.bool)
    for b in range(batch):
        tri = screen_vertices[b].double().cpu()[faces.cpu()]  # (F, 3 corners, 3)
        (ax, ay, az), (bx, by, bz), (cx, cy, cz) = (tri[:, k].T for k in range(3))
        area = (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)
        usable = area != 0
        if perspective:
            usable &= (az > 0) & (bz > 0) & (cz > 0)
        for m in range(count):
            if not query[b, m]:
                continue
            u, v, z = (float(t) for t in texel_screen[b, m])
            wa = ((bx - u) * (cy - v) - (by - v) * (cx - u)) / area
            wb = ((cx - u) * (ay - v) - (cy - v) * (ax - u)) / area
            wc = ((ax - u) * (by - v) - (ay - v) * (bx - u)) / area
            inside = (wa >= 0) & (wb >= 0) & (wc >= 0)
            if perspective:
                depth = 1.0 / (wa / az + wb / bz + wc / cz)
            else:
                depth = wa * az + wb * bz + wc * cz
            nearer = depth < z - float(tolerance[b])
            out[b, m] = bool((usable & inside & nearer).any())
    return out.to(texel_screen.device)


def _sorted_points(
    texel_screen: torch.Tensor,
    tolerance: torch.Tensor,
    grid: tuple[int, int],
    perspective: bool,
    query: torch.Tensor,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The queried points sorted by cell, each view's followed by ``WINDOW`` NaN slots.

    Returns the flat id ``b * M + m`` of the point in every slot ``(P + B * WINDOW,)``
    (``-1`` for padding), the slots' data ``(3, P + B * WINDOW)`` (``u``, ``v`` and the
    depth limit, ``z - tolerance``, or its inverse for a perspective camera) and the
    end of every cell's run ``(B * rows * cols,)`` counted without the padding. The
    padding makes a window that runs past a view's last point test NaN (which fails
    every comparison), never a point of the next view.
    """
    batch, count = texel_screen.shape[:2]
    rows, cols = grid
    ids = query.reshape(-1).nonzero().squeeze(1)
    points = texel_screen.reshape(-1, 3).index_select(0, ids)
    view = torch.div(ids, count, rounding_mode="floor")
    col = (points[:, 0] * COLUMN_CELLS).long().clamp_(0, cols - 1)
    row = (points[:, 1] * ROW_CELLS).long().clamp_(0, rows - 1)
    cell, order = torch.sort((view * rows + row) * cols + col)
    ends = torch.bincount(cell, minlength=batch * rows * cols).cumsum_(0)
    points = points.index_select(0, order)
    limit = points[:, 2] - tolerance.index_select(0, view.index_select(0, order))
    if perspective:  # compare inverse depths; nothing is nearer than a depth <= 0
        limit = torch.where(limit > 0, limit.reciprocal(), torch.inf)
    slot = torch.arange(ids.shape[0], device=ids.device)
    slot += WINDOW * torch.div(cell, rows * cols, rounding_mode="floor")
    data = points.new_full((3, ids.shape[0] + batch * WINDOW), torch.nan)
    data[:, slot] = torch.stack([points[:, 0], points[:, 1], limit])
    slot_ids = ids.new_full((data.shape[1],), -1)
    slot_ids[slot] = ids.index_select(0, order)
    return slot_ids, data, ends


def _face_coefficients(
    corner: torch.Tensor, area: torch.Tensor, perspective: bool
) -> torch.Tensor:
    """Per-face coefficients ``(9, K)`` from corners ``(coordinate, corner, K)``.

    ``area`` ``(K,)`` is twice the signed screen area,
    ``(u0 - u2) (v1 - v2) - (v0 - v2) (u1 - u2)``.

    Rows: corner 2's ``(u, v)``; the ``(du, dv)`` slopes of the barycentric weights of
    corners 0 and 1; the depth plane (value at corner 2 and its two slopes; inverse
    depth when ``perspective``); ``du, dv`` are offsets from corner 2.
    """
    x, y, z = corner[0], corner[1], corner[2]
    ax, ay, bx, by = x[0] - x[2], y[0] - y[2], x[1] - x[2], y[1] - y[2]
    inv = area.reciprocal()
    wa_u, wa_v, wb_u, wb_v = by * inv, -bx * inv, -ay * inv, ax * inv
    depth = z.reciprocal() if perspective else z
    da, db = depth[0] - depth[2], depth[1] - depth[2]
    return torch.stack(
        [x[2], y[2], wa_u, wa_v, wb_u, wb_v, depth[2], da * wa_u + db * wb_u,
         da * wa_v + db * wb_v]
    )


def _edge_chains(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """Triangles ``(x, y)`` ``(3, K)`` as their corners sorted by ``y`` and edge slopes.

    Returns ``(8, K)``: ``x_a, y_a, x_b, y_b, y_c`` of the corners from the top (``a``)
    to the bottom (``c``) and the slopes ``dx / dy`` of the edges ``ac``, ``ab`` and
    ``bc`` (zero for a flat edge).
    """
    ys, order = torch.sort(y, dim=0)
    xs = torch.gather(x, 0, order)

    def slope(i: int, j: int) -> torch.Tensor:
        dy = ys[j] - ys[i]
        return torch.where(dy > 0, (xs[j] - xs[i]) / torch.where(dy > 0, dy, 1.0), 0.0)

    return torch.stack(
        [xs[0], ys[0], xs[1], ys[1], ys[2], slope(0, 2), slope(0, 1), slope(1, 2)]
    )


def _row_columns(chains: torch.Tensor, top: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Extent in ``x`` of triangles (see :func:`_edge_chains`) within bands ``[top, top + 1]``.

    The band meets the triangle between ``y0 = max(top, y_a)`` and
    ``y1 = min(top + 1, y_c)``; there the triangle lies between its long edge ``ac``
    and its two-edge chain ``ab``-``bc``, so the extremes are those edges at ``y0`` and
    ``y1`` and the middle corner when it is inside the band.
    """
    x_a, y_a, x_b, y_b, y_c, s_ac, s_ab, s_bc = chains
    y0 = torch.maximum(top, y_a)
    y1 = torch.minimum(top + 1, y_c)
    long0 = torch.addcmul(x_a, y0 - y_a, s_ac)
    long1 = torch.addcmul(x_a, y1 - y_a, s_ac)
    short0 = torch.where(y0 < y_b, torch.addcmul(x_a, y0 - y_a, s_ab),
                         torch.addcmul(x_b, y0 - y_b, s_bc))
    short1 = torch.where(y1 < y_b, torch.addcmul(x_a, y1 - y_a, s_ab),
                         torch.addcmul(x_b, y1 - y_b, s_bc))
    middle = (y_b > y0) & (y_b < y1)
    low = torch.minimum(torch.minimum(long0, long1), torch.minimum(short0, short1))
    high = torch.maximum(torch.maximum(long0, long1), torch.maximum(short0, short1))
    return torch.where(middle, torch.minimum(low, x_b), low), torch.where(
        middle, torch.maximum(high, x_b), high
    )


def _occlusion_chunk(
    texel_screen: torch.Tensor,
    screen_vertices: torch.Tensor,
    faces: torch.Tensor,
    tolerance: torch.Tensor,
    image_size: tuple[int, int],
    perspective: bool,
    query: torch.Tensor,
) -> torch.Tensor:
    batch, count = texel_screen.shape[:2]
    rows, cols = image_size[0] * ROW_CELLS, image_size[1] * COLUMN_CELLS
    device = texel_screen.device
    ids, data, ends = _sorted_points(texel_screen, tolerance, (rows, cols), perspective, query)
    out = torch.zeros(batch * count, dtype=torch.bool, device=device)
    if ids.shape[0] == batch * WINDOW or faces.numel() == 0:  # padding only
        return out.view(batch, count)
    num_faces, num_verts = faces.shape[0], screen_vertices.shape[1]
    index = faces.t()[:, None, :] + num_verts * torch.arange(batch, device=device)[:, None]
    corner = screen_vertices.reshape(-1, 3).t().index_select(1, index.reshape(-1))
    corner = corner.view(3, 3, batch * num_faces)  # (coordinate, corner, b * F + f)
    gx, gy = corner[0] * COLUMN_CELLS, corner[1] * ROW_CELLS
    row0 = gy.amin(0).floor_().clamp_(min=0)
    row1 = gy.amax(0).floor_().clamp_(max=rows - 1)
    x, y = corner[0], corner[1]
    area = (x[0] - x[2]) * (y[1] - y[2]) - (y[0] - y[2]) * (x[1] - x[2])
    keep = (row0 <= row1) & (gx.amax(0) >= 0) & (gx.amin(0) < cols) & (area != 0)
    if perspective:
        keep &= corner[2].amin(0) > 0
    sel = keep.nonzero().squeeze(1)
    if sel.numel() == 0:
        return out.view(batch, count)
    coef = _face_coefficients(corner.index_select(2, sel), area.index_select(0, sel),
                              perspective)
    chains = _edge_chains(gx.index_select(1, sel), gy.index_select(1, sel))
    # Every face cut into the cell rows it spans, and the run of points each row covers.
    row0 = row0.index_select(0, sel).long()
    heights = row1.index_select(0, sel).long() - row0 + 1
    face = _repeat(heights)
    start = (heights.cumsum(0) - heights).index_select(0, face)
    row = row0.index_select(0, face) + torch.arange(face.shape[0], device=device) - start
    picked = sel.index_select(0, face)
    low, high = _row_columns(chains.index_select(1, face), row.to(gx.dtype))
    col0 = (low - 1e-3).floor_().clamp_(min=0).long()
    col1 = (high + 1e-3).floor_().clamp_(max=cols - 1).long()
    view = torch.div(picked, num_faces, rounding_mode="floor")
    base = (view * rows + row) * cols
    first = base + col0
    lo = torch.where(first > 0, ends.index_select(0, (first - 1).clamp_(min=0)), 0)
    hi = ends.index_select(0, (base + col1).clamp_(min=0))
    runs = torch.where(col0 <= col1, hi - lo, 0)
    lo += WINDOW * view  # slots: each view's points are followed by its padding
    # Windows of WINDOW points, each tested against one face.
    windows = torch.div(runs + (WINDOW - 1), WINDOW, rounding_mode="floor")
    owner = _repeat(windows)
    offset = torch.arange(owner.shape[0], device=device)
    offset -= (windows.cumsum(0) - windows).index_select(0, owner)
    window_start = lo.index_select(0, owner) + WINDOW * offset
    window_face = face.index_select(0, owner)
    hit = torch.zeros(data.shape[1], dtype=torch.bool, device=device)
    for block in range(0, owner.shape[0], _WINDOWS_PER_BLOCK):
        part = slice(block, block + _WINDOWS_PER_BLOCK)
        _test_windows(coef, window_face[part], window_start[part], data, perspective, hit)
    out[ids[hit & (ids >= 0)]] = True
    return out.view(batch, count)


def _repeat(counts: torch.Tensor) -> torch.Tensor:
    """``repeat_interleave(arange(n), counts)``, told its size (several times faster)."""
    return torch.repeat_interleave(counts, output_size=int(counts.sum()))


def _test_windows(
    coef: torch.Tensor,
    face: torch.Tensor,
    start: torch.Tensor,
    data: torch.Tensor,
    perspective: bool,
    hit: torch.Tensor,
) -> None:
    """Mark in ``hit`` the points of windows ``start`` covered by, and behind, ``face``."""
    index = start[None, :] + torch.arange(WINDOW, device=start.device)[:, None]  # (WINDOW, n)
    flat = index.view(-1)
    c = coef.index_select(1, face)
    du = data[0].index_select(0, flat).view(index.shape) - c[0]
    dv = data[1].index_select(0, flat).view(index.shape) - c[1]
    depth = torch.addcmul(torch.addcmul(c[6], c[7], du), c[8], dv)
    limit = data[2].index_select(0, flat).view(index.shape)
    nearer = depth > limit if perspective else depth < limit
    pick = nearer.view(-1).nonzero().squeeze(1)
    if pick.numel() == 0:
        return
    column = pick % face.shape[0]
    du, dv = du.view(-1).index_select(0, pick), dv.view(-1).index_select(0, pick)
    w = c[2:6].index_select(1, column)
    wa = torch.addcmul(w[0] * du, w[1], dv)
    wb = torch.addcmul(w[2] * du, w[3], dv)
    inside = (wa >= 0) & (wb >= 0) & (wa + wb <= 1)
    hit[flat.index_select(0, pick[inside])] = True
