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
columns (a grid over the points' range only); every face is cut into the cell rows
its bounding box spans, and on each row the box's columns hold one contiguous run of
the sorted points. The face is tested against that run (a ``WINDOW`` of points at a
time, so that the face's coefficients broadcast instead of being gathered): its depth
plane and its barycentric coordinates at every point. Work is done a few views and a
bounded number of pairs at a time, so that the temporaries stay in the CPU caches,
with int32 indices where they fit, and on the CPU two such chunks run at once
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
    perspective: bool,
    query: torch.Tensor,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, tuple[int, int, int, int]]:
    """The queried points sorted by cell, in windows of ``WINDOW`` consecutive slots.

    The cell grid covers the points' range only: cell rows ``row_lo ..`` and columns
    ``col_lo ..`` (``rows x cols`` cells per view).

    Returns:
        * ``slot_ids`` ``(S,)``: the flat id ``b * M + m`` of the point in every slot
          (``-1`` for padding);
        * ``table`` ``(3 * WINDOW, S)``: for every slot (a column), the ``u`` of the
          ``WINDOW`` slots from it on, then their ``v``, then their depth limits
          (``z - tolerance``, its inverse for a perspective camera);
        * ``starts`` ``(B * rows * cols + 1,)``: the first slot of every cell, counted
          without the padding;
        * ``(row_lo, col_lo, rows, cols)``.

    Each view's points are followed by ``WINDOW`` NaN slots, so that a window that runs
    past a view's last point tests NaN (which fails every comparison), never a point of
    the next view.
    """
    batch, count = texel_screen.shape[:2]
    device = texel_screen.device
    flat = texel_screen.reshape(-1, 3)
    # Queried points lie inside the image (u, v >= 0): truncation is the floor.
    col = (flat[:, 0] * COLUMN_CELLS).to(torch.int64)
    row = (flat[:, 1] * ROW_CELLS).to(torch.int64)
    mask = query.reshape(-1)
    low = torch.stack([row, col]).where(mask, 2**62).amin(1)
    high = torch.stack([row, col]).where(mask, -1).amax(1)
    (row_lo, col_lo), (row_hi, col_hi) = low.tolist(), high.tolist()
    rows, cols = row_hi - row_lo + 1, col_hi - col_lo + 1
    cells = batch * rows * cols
    view = torch.arange(batch, device=device).repeat_interleave(count)
    key = (view * rows + row - row_lo).mul_(cols).add_(col - col_lo)
    key = torch.where(mask, key, cells)  # texels not queried sort last, then are dropped
    cell, order = torch.sort(key.int() if cells < 2**31 - 1 else key)
    total = int(mask.sum())
    ids, cell = order[:total], cell[:total]
    itype = torch.int32 if total < 2**31 else torch.int64
    starts = torch.zeros(cells + 1, dtype=itype, device=device)
    torch.cumsum(torch.bincount(cell, minlength=cells), 0, dtype=itype, out=starts[1:])
    points = flat.index_select(0, ids)
    view = torch.div(ids, count, rounding_mode="floor")
    limit = points[:, 2].sub_(tolerance.index_select(0, view))  # points: (u, v, limit)
    if perspective:  # compare inverse depths; nothing is nearer than a depth <= 0
        points[:, 2] = torch.where(limit > 0, limit.reciprocal(), torch.inf)
    slot = torch.arange(total, device=device).add_(view, alpha=WINDOW)
    data = points.new_full((total + batch * WINDOW, 3), torch.nan).index_copy_(0, slot, points)
    slot_ids = ids.new_full((data.shape[0],), -1).index_copy_(0, slot, ids)
    data = data.t().contiguous()
    size = data.shape[1] - WINDOW + 1
    table = torch.stack([data[c, k:k + size] for c in range(3) for k in range(WINDOW)])
    return slot_ids, table, starts, (row_lo, col_lo, rows, cols)


def _face_coefficients(
    corner: torch.Tensor, area: torch.Tensor, perspective: bool
) -> torch.Tensor:
    """Per-face coefficients ``(9, K)`` from corners ``(K, corner, coordinate)``.

    ``area`` ``(K,)`` is twice the signed screen area,
    ``(u0 - u2) (v1 - v2) - (v0 - v2) (u1 - u2)``.

    Rows: corner 2's ``(u, v)``; the ``(du, dv)`` slopes of the barycentric weights
    of corners 0 and 1; the depth plane (value at corner 2 and its two slopes; inverse
    depth when ``perspective``); ``du, dv`` are offsets from corner 2.
    """
    x, y, z = corner[..., 0], corner[..., 1], corner[..., 2]
    ax, ay, bx, by = x[:, 0] - x[:, 2], y[:, 0] - y[:, 2], x[:, 1] - x[:, 2], y[:, 1] - y[:, 2]
    inv = area.reciprocal()
    wa_u, wa_v, wb_u, wb_v = by * inv, -bx * inv, -ay * inv, ax * inv
    depth = z.reciprocal() if perspective else z
    da, db = depth[:, 0] - depth[:, 2], depth[:, 1] - depth[:, 2]
    return torch.stack(
        [x[:, 2], y[:, 2], wa_u, wa_v, wb_u, wb_v, depth[:, 2], da * wa_u + db * wb_u,
         da * wa_v + db * wb_v]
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
    device = texel_screen.device
    out = torch.zeros(batch * count, dtype=torch.bool, device=device)
    if faces.numel() == 0 or not bool(query.any()):
        return out.view(batch, count)
    ids, table, starts, (row_lo, col_lo, rows, cols) = _sorted_points(
        texel_screen, tolerance, perspective, query
    )
    num_faces, num_verts = faces.shape[0], screen_vertices.shape[1]
    index = faces + num_verts * torch.arange(batch, device=device)[:, None, None]
    corner = screen_vertices.reshape(-1, 3).index_select(0, index.reshape(-1))
    corner = corner.view(batch * num_faces, 3, 3)  # (b * F + f, corner, coordinate)
    x, y = corner[..., 0], corner[..., 1]
    area = (x[:, 0] - x[:, 2]) * (y[:, 1] - y[:, 2]) - (y[:, 0] - y[:, 2]) * (x[:, 1] - x[:, 2])
    # Every face's cell rows and columns (its bounding box, in the points' grid).
    gx = x * COLUMN_CELLS - col_lo
    gy = y * ROW_CELLS - row_lo
    gx_lo, gx_hi = gx.amin(1), gx.amax(1)
    row0 = gy.amin(1).floor_().clamp_(min=0)
    row1 = gy.amax(1).floor_().clamp_(max=rows - 1)
    keep = (row0 <= row1) & (gx_hi >= 0) & (gx_lo < cols) & (area != 0)
    if perspective:
        keep &= corner[..., 2].amin(1) > 0
    # Indices in int32 where they fit: the index pipeline is memory-bound.
    small = max(batch * num_faces, starts.shape[0], table.shape[1]) < 2**31 - WINDOW * 4
    itype = torch.int32 if small else torch.int64
    heights = torch.where(keep, row1 - row0 + 1, 0).to(itype)
    view = torch.arange(batch, dtype=itype, device=device).repeat_interleave(num_faces)
    # The first and one-past-the-last cell of the face's columns on its first row.
    first_cell = (view * rows + row0.to(itype)) * cols
    cell_lo = first_cell + (gx_lo - 1e-3).floor_().clamp_(min=0).to(itype)
    cell_hi = first_cell + (gx_hi + 1e-3).floor_().clamp_(max=cols - 1).to(itype) + 1
    coef = _face_coefficients(corner, area, perspective)
    # Every face cut into the cell rows it spans; on each, the run of points of the
    # columns it spans.
    face = _repeat(heights)
    if face.numel() == 0:
        return out.view(batch, count)
    step = torch.arange(face.shape[0], dtype=itype, device=device)
    step -= (torch.cumsum(heights, 0, dtype=itype) - heights).index_select(0, face)
    step *= cols  # the face-row's offset in cells from the face's first row
    lo = starts.index_select(0, cell_lo.index_select(0, face).add_(step))
    hi = starts.index_select(0, cell_hi.index_select(0, face).add_(step))
    # Windows of WINDOW points, each tested against one face.
    windows = (hi - lo + (WINDOW - 1)).div_(WINDOW, rounding_mode="floor")
    # Slots: each view's points are followed by its padding.
    lo.add_(view.index_select(0, face), alpha=WINDOW)
    owner = _repeat(windows)
    offset = torch.arange(owner.shape[0], dtype=itype, device=device)
    offset -= (torch.cumsum(windows, 0, dtype=itype) - windows).index_select(0, owner)
    window_start = lo.index_select(0, owner).add_(offset, alpha=WINDOW)
    window_face = face.index_select(0, owner)
    hit = torch.zeros(table.shape[1] + WINDOW, dtype=torch.bool, device=device)
    for block in range(0, owner.shape[0], _WINDOWS_PER_BLOCK):
        part = slice(block, block + _WINDOWS_PER_BLOCK)
        _test_windows(coef, window_face[part], window_start[part], table, perspective, hit)
    hit = hit[: ids.shape[0]]
    out[ids[hit & (ids >= 0)]] = True
    return out.view(batch, count)


def _repeat(counts: torch.Tensor) -> torch.Tensor:
    """``repeat_interleave(arange(n), counts)``, told its size (several times faster)."""
    return torch.repeat_interleave(counts, output_size=int(counts.sum()))


def _test_windows(
    coef: torch.Tensor,
    face: torch.Tensor,
    start: torch.Tensor,
    table: torch.Tensor,
    perspective: bool,
    hit: torch.Tensor,
) -> None:
    """Mark in ``hit`` the slots of windows ``start`` covered by, and behind, ``face``."""
    rows = table.index_select(1, start)  # (3 * WINDOW, n): u, v, limit of each slot
    c = coef.index_select(1, face)  # (9, n)
    du = rows[:WINDOW] - c[0]
    dv = rows[WINDOW:2 * WINDOW] - c[1]
    depth = torch.addcmul(c[6], c[7], du).addcmul_(c[8], dv)
    limit = rows[2 * WINDOW:]
    covered = depth > limit if perspective else depth < limit
    wa = torch.addcmul(c[2] * du, c[3], dv)
    wb = torch.addcmul(c[4] * du, c[5], dv)
    covered &= torch.minimum(wa, wb) >= 0
    covered &= wa + wb <= 1
    pair = covered.view(-1).nonzero().squeeze(1)  # k * n + window
    if pair.numel():
        n = start.shape[0]
        slot = start.index_select(0, pair % n)
        hit[slot + torch.div(pair, n, rounding_mode="floor")] = True
