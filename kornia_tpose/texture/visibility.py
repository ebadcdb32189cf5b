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
plane and its barycentric coordinates at every point. The faces turned towards the
camera go first and hide most hidden points; the others are then tested only against
the points still seen, which mostly lie in front of them, so that most of their
windows are skipped on a depth bound (the face's nearest corner against the window's
farthest point). Both passes together test every face against every point that no
face has hidden yet, so the result is exact whatever the mesh. Work is done a few
views and a bounded number of pairs at a time, so that the temporaries stay in the
CPU caches, with int32 indices where they fit, and on the CPU two such chunks run at
once (:func:`~kornia_tpose.kernels.run_chunks`; about 1.8x on two cores).

Memory does not grow with the image: a chunk holds about ``points`` points (or one
view's), its views' faces, the first point of every cell of the grid as a table only up
to ``dense_cells`` cells (beyond, a large image, each lookup searches the sorted points'
cells instead: the same integers), the faces cut into cell rows at most ``rows`` rows at
a time (a face taller than that alone), and their point windows, tested ``windows`` at
a time (the fields of the private ``_Budget``). At 2160 x 3840 with 4 views of 16k texels a
dense table took 0.76 GB; now the image size changes none of these bounds.

The bounds depend on the device. On the CPU they keep a chunk's temporaries in the
caches (``_CPU_BUDGET``). On other devices every operation is a kernel launch, and every
chunk and block costs a few host synchronisations (the sizes of data-dependent
results), so the bounds are large (``_DEVICE_BUDGET``, a few hundred MB of temporaries
at most): a batch of 64 views of 128 x 128 texels is one chunk, and the number of
operations no longer grows with the batch.

That is the PyTorch path, which runs on other devices. On the CPU, where the native
kernel is built, :func:`~kornia_tpose.kernels.native_occlusion` runs instead: the loop
reference (:func:`texel_occlusion_naive`) in float64, faces found through a grid over
the texels, its result that loop's bit for bit (``KORNIA_TPOSE_NATIVE=0`` turns it off).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch

from kornia_tpose.core.check import (
    ShapeError,
    check_faces,
    check_floating,
    check_same_device,
    check_shape,
    check_tensor,
)
from kornia_tpose.core.precision import HALF_DTYPES
from kornia_tpose.geometry.camera import check_image_size
from kornia_tpose.kernels import run_chunks
from kornia_tpose.kernels.occlusion import occlusion_of_checked_inputs

__all__ = [
    "COLUMN_CELLS",
    "ROW_CELLS",
    "WINDOW",
    "front_facing",
    "inside_image",
    "texel_occlusion",
    "texel_occlusion_naive",
]

#: Point cells per pixel, ``COLUMN_CELLS`` along ``u`` (a row), ``ROW_CELLS`` along ``v``.
COLUMN_CELLS = 4
ROW_CELLS = 1
#: Points tested against one face at once (a run shorter than this is padded with the
#: points after it, which are tested too: every tested pair is a true test).
WINDOW = 4


@dataclass(frozen=True)
class _Budget:
    """How much of the work the PyTorch path does at once (see the module text)."""

    points: int  # points of the views sorted together (a chunk: whole views)
    windows: int  # (face, point window) pairs tested per block
    rows: int  # face rows (a face cut into the cell rows it spans) handled at once
    dense_cells: int  # the largest grid whose first point per cell is a table (_CellStarts)


_CPU_BUDGET = _Budget(points=1 << 16, windows=1 << 15, rows=1 << 18, dense_cells=1 << 22)
# About 200 MB of temporaries per block of windows, 70 MB for the largest table.
_DEVICE_BUDGET = _Budget(points=1 << 20, windows=1 << 20, rows=1 << 20, dense_cells=1 << 24)


def _budget(device: torch.device) -> _Budget:
    """The bounds for work on ``device``."""
    return _CPU_BUDGET if device.type == "cpu" else _DEVICE_BUDGET


# Index tensors are int32 while every index stays below this (int64 beyond).
_INT32_LIMIT = 2**31


def inside_image(screen: torch.Tensor, image_size: Sequence[int]) -> torch.Tensor:
    """Whether screen points lie where all four bilinear taps are image pixels.

    Args:
        screen: ``(..., 2+)`` pixel coordinates ``(u, v, ...)`` (OpenCV centres).
        image_size: ``(H, W)``.

    Returns:
        ``(...)`` bool, ``0 <= u <= W - 1`` and ``0 <= v <= H - 1``.

    Raises:
        TypeError: when ``screen`` is not a floating-point tensor.
        ShapeError: when ``screen`` is not ``(..., 2+)``.
        ValueError: when ``image_size`` is not two positive ints.

    Convention:
        Pixel centres are integers (OpenCV). A point in the outer half-pixel band of
        the image would be sampled partly from the zero padding of ``grid_sample``, so
        it does not count as inside.

    Example:
        >>> inside_image(torch.tensor([[0.0, 0.0], [3.2, 1.0], [-0.1, 1.0]]), (2, 4))
        tensor([ True, False, False])
    """
    check_tensor(screen, "screen")
    if screen.ndim < 1 or screen.shape[-1] < 2:
        raise ShapeError(f"screen: expected shape (..., 2+) (pixel coordinates u, v, ...), "
                         f"got {tuple(screen.shape)}")
    check_floating(screen, "screen")
    height, width = check_image_size(image_size)
    u, v = screen[..., 0], screen[..., 1]
    return (u >= 0) & (u <= width - 1) & (v >= 0) & (v <= height - 1)


def front_facing(screen_vertices: torch.Tensor, faces: torch.Tensor) -> torch.Tensor:
    """Whether each face is turned towards the camera, from its screen-space winding.

    Args:
        screen_vertices: ``(B, N, 2+)`` floating-point pixel coordinates ``(u, v, ...)``.
        faces: ``(F, 3)`` int64 indices into the ``N`` vertices, counter-clockwise seen
            from outside, on the device of ``screen_vertices``.

    Returns:
        ``(B, F)`` bool: the signed area
        ``(u1 - u0) (v2 - v0) - (v1 - v0) (u2 - u0)`` is negative.

    Raises:
        ShapeError: on ``screen_vertices`` that are not ``(B, N, 2+)`` or faces that
            are not ``(F, 3)``.
        TypeError: on non-floating ``screen_vertices`` or faces that are not int64.
        ValueError: on a face index out of ``[0, N - 1]`` or tensors on two devices.

    Convention:
        In the OpenCV camera frame (y down) an outward-facing counter-clockwise face
        appears clockwise in pixels, i.e. with negative signed area (the rasterizer's
        ``cull_backfaces`` rule). Edge-on faces (zero area) are not front-facing.

    Example:
        >>> screen = torch.tensor([[[0.0, 0.0], [0.0, 1.0], [1.0, 0.0]]])
        >>> front_facing(screen, torch.tensor([[0, 1, 2], [0, 2, 1]]))
        tensor([[ True, False]])
    """
    check_tensor(screen_vertices, "screen_vertices")
    if screen_vertices.ndim != 3 or screen_vertices.shape[-1] < 2:
        raise ShapeError(
            f"screen_vertices: expected shape (B, N, 2+) (pixel coordinates u, v, ...), got "
            f"{tuple(screen_vertices.shape)}"
        )
    check_floating(screen_vertices, "screen_vertices")
    check_faces(faces, screen_vertices.shape[1], "faces")
    check_same_device({"screen_vertices": screen_vertices, "faces": faces})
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
) -> torch.Tensor:
    """Check the arguments; return the texels to look up (``(B, M)`` bool)."""
    check_floating(texel_screen, "texel_screen")
    dims = check_shape(texel_screen, ["B", "M", 3], "texel_screen")
    check_floating(screen_vertices, "screen_vertices", texel_screen.dtype)
    check_shape(screen_vertices, ["B", "N", 3], "screen_vertices", dims)
    check_faces(faces, screen_vertices.shape[1], "faces")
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
    image_size = check_image_size(image_size)
    query = inside_image(texel_screen, image_size)
    if active is not None:
        query = query & active
    return query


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

    Raises:
        ShapeError: when ``texel_screen`` is not ``(B, M, 3)``, ``screen_vertices`` not
            ``(B, N, 3)``, ``faces`` not ``(F, 3)``, ``tolerance`` not ``(B,)`` or
            ``active`` not ``(B, M)``.
        TypeError: when ``texel_screen`` is not floating point, ``screen_vertices`` or
            ``tolerance`` not of its dtype, ``faces`` not ``int64`` or ``active`` not
            bool.
        ValueError: when a face index is out of ``[0, N - 1]``, the tensors are not all
            on one device, or ``image_size`` is not two positive ints.

    Convention:
        Screen positions are OpenCV pixels (``u`` right, ``v`` down, pixel centres at
        integers) and depth grows away from the camera. A point on a face's edge or
        corner is covered by it. Faces of zero screen area cover nothing.

    float16 and bfloat16 inputs are tested in float32 (their values are exact in
    float32): the result equals that of the same values cast to float32. In half
    precision itself a face's depth plane, evaluated at a texel of that face, misses the
    texel's depth by far more than a useful ``tolerance``, so faces would hide their own
    texels.

    Example:
        >>> screen = torch.tensor([[[0.0, 0.0, 1.0], [4.0, 0.0, 1.0], [0.0, 4.0, 1.0]]])
        >>> texels = torch.tensor([[[1.0, 1.0, 2.0], [1.0, 1.0, 1.0], [3.5, 3.5, 2.0]]])
        >>> texel_occlusion(texels, screen, torch.tensor([[0, 1, 2]]),
        ...                 torch.tensor([0.01]), (5, 5))
        tensor([[ True, False, False]])
    """
    query = _check_inputs(texel_screen, screen_vertices, faces, tolerance, image_size, active)
    if texel_screen.dtype in HALF_DTYPES:
        texel_screen, screen_vertices = texel_screen.float(), screen_vertices.float()
        tolerance = tolerance.float()
    native = occlusion_of_checked_inputs(texel_screen, screen_vertices, faces, tolerance,
                                         perspective, query)
    if native is not None:
        return native
    batch, count = texel_screen.shape[:2]
    out = torch.zeros(batch, count, dtype=torch.bool, device=texel_screen.device)
    budget = _budget(texel_screen.device)
    step = max(1, budget.points // max(count, 1))
    chunks = [slice(first, min(first + step, batch)) for first in range(0, batch, step)]

    def work(views: slice) -> None:
        with torch.no_grad():  # grad mode is per thread
            out[views] = _occlusion_chunk(
                texel_screen[views], screen_vertices[views], faces, tolerance[views],
                perspective, query[views], budget,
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

    Args:
        texel_screen: ``(B, M, 3)`` texel ``(u, v, depth)``.
        screen_vertices: ``(B, N, 3)`` the mesh's ``(u, v, depth)``, one mesh per view.
        faces: ``(F, 3)`` int64, the mesh's faces.
        tolerance: ``(B,)`` depth slack (see :func:`texel_occlusion`).
        image_size: ``(H, W)``; texels outside the image are not occluded.
        perspective: whether the depth is a perspective camera's z.
        active: optional ``(B, M)`` bool; texels where it is ``False`` are skipped.

    Returns:
        ``(B, M)`` bool, as :func:`texel_occlusion`.

    Raises:
        ShapeError: when ``texel_screen`` is not ``(B, M, 3)``, ``screen_vertices`` not
            ``(B, N, 3)``, ``faces`` not ``(F, 3)``, ``tolerance`` not ``(B,)`` or
            ``active`` not ``(B, M)``.
        TypeError: when ``texel_screen`` is not floating point, ``screen_vertices`` or
            ``tolerance`` not of its dtype, ``faces`` not ``int64`` or ``active`` not
            bool.
        ValueError: when a face index is out of ``[0, N - 1]``, the tensors are not all
            on one device, or ``image_size`` is not two positive ints.
    """
    query = _check_inputs(texel_screen, screen_vertices, faces, tolerance, image_size, active)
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
    """The queried points sorted by cell.

    The cell grid covers the points' range only: cell rows ``row_lo ..`` and columns
    ``col_lo ..`` (``rows x cols`` cells per view, the views one after the other).

    Returns:
        ``ids`` ``(P,)`` the flat ids ``b * M + m`` of the points in sorted order, their
        ``cell`` ``(P,)``, their ``(u, v, key)`` ``(P, 3)`` and ``(row_lo, col_lo, rows,
        cols)``. A face hides a point where its depth key is below the point's
        ``key``: ``z - tolerance`` (weak perspective; the face's key is its depth) or
        ``-1 / (z - tolerance)`` (perspective; the face's key is minus its inverse
        depth, which is affine in screen space; ``-inf`` where ``z - tolerance <= 0``,
        where nothing is nearer).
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
    cell, order = torch.sort(key.int() if cells < _INT32_LIMIT - 1 else key)
    total = int(mask.sum())
    ids, cell = order[:total], cell[:total]
    points = flat.index_select(0, ids)
    view = torch.div(ids, count, rounding_mode="floor")
    limit = points[:, 2].sub_(tolerance.index_select(0, view))
    if perspective:
        points[:, 2] = torch.where(limit > 0, -limit.reciprocal(), -torch.inf)
    return ids, cell, points, (row_lo, col_lo, rows, cols)


def _slots(
    ids: torch.Tensor, cell: torch.Tensor, points: torch.Tensor, count: int, batch: int,
    cells: int, itype: torch.dtype, dense_cells: int,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, _CellStarts]:
    """Sorted points laid out in slots, read in windows of ``WINDOW`` consecutive slots.

    Args:
        ids: ``(P,)`` from :func:`_sorted_points` (or an order-keeping subset).
        cell: ``(P,)`` their cells.
        points: ``(P, 3)`` their ``(u, v, key)``.
        count: points per view (``M``).
        batch: views.
        cells: cells of the grid.
        itype: the integer dtype of ``starts`` (that of the chunk's index pipeline).
        dense_cells: the largest grid whose ``starts`` is a table (:class:`_CellStarts`).

    Returns:
        * ``slot`` ``(P,)``: the slot of every point;
        * ``table`` ``(3 * WINDOW, S)``: for every slot (a column), the ``u`` of the
          ``WINDOW`` slots from it on, then their ``v``, then their keys;
        * ``far`` ``(S,)``: the largest key of those ``WINDOW`` slots: a face whose key
          is nowhere below it hides none of them;
        * ``starts``: the first point of every cell, counted without the padding (see
          :class:`_CellStarts`).

    Each view's points are followed by ``WINDOW`` padding slots (NaN positions, key
    ``-inf``), so that a window that runs past a view's last point tests padding (which
    fails every comparison), never a point of the next view.
    """
    total = ids.shape[0]
    starts = _CellStarts(cell, cells, itype, dense_cells)
    view = torch.div(ids, count, rounding_mode="floor")
    slot = torch.arange(total, device=ids.device).add_(view, alpha=WINDOW)
    data = points.new_full((3, total + batch * WINDOW), torch.nan)
    data[2] = -torch.inf  # padding: NaN positions and a key below every depth
    data = data.t().index_copy_(0, slot, points).t().contiguous()
    size = data.shape[1] - WINDOW + 1
    table = torch.stack([data[c, k:k + size] for c in range(3) for k in range(WINDOW)])
    return slot, table, table[2 * WINDOW:].amax(0), starts


def _face_coefficients(
    corner: torch.Tensor, area: torch.Tensor, perspective: bool
) -> torch.Tensor:
    """Per-face coefficients ``(9, K)`` from corners ``(coordinate, corner, K)``.

    ``area`` ``(K,)`` is twice the signed screen area,
    ``(u0 - u2) (v1 - v2) - (v0 - v2) (u1 - u2)``.

    Rows: corner 2's ``(u, v)``; the ``(du, dv)`` slopes of the barycentric weights
    of corners 0 and 1; the depth key's plane (value at corner 2 and its two slopes;
    see :func:`_sorted_points`); ``du, dv`` are offsets from corner 2.
    """
    x, y, z = corner
    ax, ay, bx, by = x[0] - x[2], y[0] - y[2], x[1] - x[2], y[1] - y[2]
    inv = area.reciprocal()
    wa_u, wa_v, wb_u, wb_v = by * inv, -bx * inv, -ay * inv, ax * inv
    key = -z.reciprocal() if perspective else z
    da, db = key[0] - key[2], key[1] - key[2]
    return torch.stack(
        [x[2], y[2], wa_u, wa_v, wb_u, wb_v, key[2], da * wa_u + db * wb_u,
         da * wa_v + db * wb_v]
    )


class _CellStarts:
    """The first sorted point of every cell of the grid, ``starts[c]``, looked up by cell.

    ``starts[c]`` is the number of points in cells below ``c`` (``c`` in ``[0, cells]``).
    A grid of at most ``dense_cells`` cells keeps it as a table (one gather per lookup);
    a larger one (a large image: the grid has ``COLUMN_CELLS * ROW_CELLS`` cells per
    pixel of the points' range) searches the points' sorted cells instead, so that its
    memory follows the points, not the image. Both give the same integers.
    """

    def __init__(self, cell: torch.Tensor, cells: int, itype: torch.dtype,
                 dense_cells: int) -> None:
        self.itype = itype
        if cells + 1 <= dense_cells:
            self.table: torch.Tensor | None = torch.zeros(cells + 1, dtype=itype,
                                                          device=cell.device)
            torch.cumsum(torch.bincount(cell, minlength=cells), 0, dtype=itype,
                         out=self.table[1:])
            self.cell = None
        else:
            self.table, self.cell = None, cell.to(itype)

    def __call__(self, cells: torch.Tensor) -> torch.Tensor:
        """``starts[cells]`` for ``cells`` of the index dtype, as that dtype."""
        if self.table is not None:
            return self.table.index_select(0, cells)
        return torch.searchsorted(self.cell, cells, out_int32=self.itype == torch.int32)


@dataclass
class _Faces:
    """The faces of a chunk of views, ready to be cut into cell rows."""

    heights: torch.Tensor  # (K,) cell rows spanned (0: the face is skipped)
    cell_lo: torch.Tensor  # (K,) first cell of its columns on its first row
    cell_hi: torch.Tensor  # (K,) one past the last cell of its columns on that row
    view: torch.Tensor  # (K,) its view
    coef: torch.Tensor  # (9, K) see _face_coefficients
    near: torch.Tensor  # (K,) a lower bound of its depth key over the triangle
    front: torch.Tensor  # (K,) bool, turned towards the camera


def _prepare_faces(
    screen_vertices: torch.Tensor,
    faces: torch.Tensor,
    perspective: bool,
    grid: tuple[int, int, int, int],
    itype: torch.dtype,
) -> _Faces:
    """Bounding boxes (in the points' grid) and coefficients of every face of every view."""
    row_lo, col_lo, rows, cols = grid
    batch, num_verts = screen_vertices.shape[:2]
    num_faces, device = faces.shape[0], screen_vertices.device
    index = faces + num_verts * torch.arange(batch, device=device)[:, None, None]
    corner = screen_vertices.reshape(-1, 3).index_select(0, index.reshape(-1))
    # (coordinate, corner, b * F + f): every coordinate of every corner contiguous.
    corner = corner.view(batch * num_faces, 3, 3).permute(2, 1, 0).contiguous()
    x, y, z = corner
    area = (x[0] - x[2]) * (y[1] - y[2]) - (y[0] - y[2]) * (x[1] - x[2])
    gx = x * COLUMN_CELLS - col_lo
    gy = y * ROW_CELLS - row_lo
    gx_lo, gx_hi = gx.amin(0), gx.amax(0)
    row0 = gy.amin(0).floor_().clamp_(min=0)
    row1 = gy.amax(0).floor_().clamp_(max=rows - 1)
    keep = (row0 <= row1) & (gx_hi >= 0) & (gx_lo < cols) & (area != 0)
    if perspective:
        keep &= z.amin(0) > 0
    view = torch.arange(batch, dtype=itype, device=device).repeat_interleave(num_faces)
    first_cell = (view * rows + row0.to(itype)) * cols
    # Inside the triangle the key plane is a convex combination of the corners' keys;
    # the margin (far above float32 rounding) keeps the bound conservative.
    keys = -z.reciprocal() if perspective else z
    low, high = keys.amin(0), keys.amax(0)
    return _Faces(
        heights=torch.where(keep, row1 - row0 + 1, 0).to(itype),
        cell_lo=first_cell + (gx_lo - 1e-3).floor_().clamp_(min=0).to(itype),
        cell_hi=first_cell + (gx_hi + 1e-3).floor_().clamp_(max=cols - 1).to(itype) + 1,
        view=view,
        coef=_face_coefficients(corner, area, perspective),
        near=low - 1e-3 * (low.abs() + high.abs()),
        front=area < 0,  # the winding rule of front_facing()
    )


def _occlusion_chunk(
    texel_screen: torch.Tensor,
    screen_vertices: torch.Tensor,
    faces: torch.Tensor,
    tolerance: torch.Tensor,
    perspective: bool,
    query: torch.Tensor,
    budget: _Budget,
) -> torch.Tensor:
    batch, count = texel_screen.shape[:2]
    device = texel_screen.device
    out = torch.zeros(batch * count, dtype=torch.bool, device=device)
    if faces.numel() == 0 or not bool(query.any()):
        return out.view(batch, count)
    ids, cell, points, grid = _sorted_points(texel_screen, tolerance, perspective, query)
    cells = batch * grid[2] * grid[3]
    # Indices in int32 where they fit: the index pipeline is memory-bound.
    small = max(batch * faces.shape[0], cells + 1, ids.shape[0] + batch * WINDOW) < _INT32_LIMIT
    itype = torch.int32 if small else torch.int64
    prepared = _prepare_faces(screen_vertices, faces, perspective, grid, itype)
    # Two passes, exact either way: the faces turned towards the camera hide most of the
    # hidden points; the others are then tested only against the points still seen
    # (mostly in front of them: their windows are culled by depth).
    for front in (True, False):
        heights = torch.where(prepared.front == front, prepared.heights, 0)
        slot, table, far, starts = _slots(ids, cell, points, count, batch, cells, itype,
                                          budget.dense_cells)
        hidden = _find_covered(prepared, heights, starts, table, grid[3],
                               None if front else far, budget)
        hidden = hidden.index_select(0, slot)
        out[ids[hidden]] = True
        seen = ~hidden
        ids, cell, points = ids[seen], cell[seen], points[seen]
        if ids.numel() == 0:
            break
    return out.view(batch, count)


def _find_covered(
    prepared: _Faces,
    heights: torch.Tensor,
    starts: _CellStarts,
    table: torch.Tensor,
    cols: int,
    far: torch.Tensor | None,
    budget: _Budget,
) -> torch.Tensor:
    """Which slots ``(S + WINDOW,)`` a face of those with ``heights > 0`` hides.

    With ``far`` (see :func:`_slots`), windows that lie wholly in front of the face are
    skipped first. The faces are taken in runs of at most ``budget.rows`` cell rows in
    all (a face that spans more is a run of its own).
    """
    hit = torch.zeros(table.shape[1] + WINDOW, dtype=torch.bool, device=heights.device)
    ends = torch.cumsum(heights, 0, dtype=torch.int64)
    total = int(ends[-1]) if ends.numel() else 0
    first = 0
    while first < heights.shape[0] and total > 0:
        done = int(ends[first - 1]) if first else 0
        if total - done <= budget.rows:
            last = heights.shape[0]
        else:  # the faces whose rows end within the budget, at least one
            last = int(torch.searchsorted(ends, done + budget.rows, right=True))
            last = max(last, first + 1)
        _find_covered_by(prepared, heights, first, last, starts, table, cols, far, hit,
                         budget.windows)
        first = last
    return hit


def _find_covered_by(
    prepared: _Faces,
    heights: torch.Tensor,
    first: int,
    last: int,
    starts: _CellStarts,
    table: torch.Tensor,
    cols: int,
    far: torch.Tensor | None,
    hit: torch.Tensor,
    block_windows: int,
) -> None:
    """Mark in ``hit`` the slots that faces ``first .. last - 1`` hide (see above).

    The (face, point window) pairs are tested ``block_windows`` at a time.
    """
    device, itype = heights.device, heights.dtype
    heights = heights[first:last]
    # Every face cut into the cell rows it spans; on each, the run of points of the
    # columns it spans.
    face = _repeat(heights)
    if face.numel() == 0:
        return
    step = torch.arange(face.shape[0], dtype=itype, device=device)
    step -= (torch.cumsum(heights, 0, dtype=itype) - heights).index_select(0, face)
    step *= cols  # the face-row's offset in cells from the face's first row
    face += first
    lo = starts(prepared.cell_lo.index_select(0, face).add_(step))
    hi = starts(prepared.cell_hi.index_select(0, face).add_(step))
    # Windows of WINDOW points, each tested against one face.
    windows = (hi - lo + (WINDOW - 1)).div_(WINDOW, rounding_mode="floor")
    # Slots: each view's points are followed by its padding.
    lo.add_(prepared.view.index_select(0, face), alpha=WINDOW)
    owner = _repeat(windows)
    offset = torch.arange(owner.shape[0], dtype=itype, device=device)
    offset -= (torch.cumsum(windows, 0, dtype=itype) - windows).index_select(0, owner)
    window_start = lo.index_select(0, owner).add_(offset, alpha=WINDOW)
    window_face = face.index_select(0, owner)
    if far is not None:  # windows wholly in front of the face's nearest corner
        deep = prepared.near.index_select(0, window_face) < far.index_select(0, window_start)
        deep = deep.nonzero().squeeze(1)
        window_start, window_face = window_start[deep], window_face[deep]
    for block in range(0, window_face.shape[0], block_windows):
        part = slice(block, block + block_windows)
        _test_windows(prepared.coef, window_face[part], window_start[part], table, hit)


def _repeat(counts: torch.Tensor) -> torch.Tensor:
    """``repeat_interleave(arange(n), counts)``, told its size (several times faster)."""
    return torch.repeat_interleave(counts, output_size=int(counts.sum()))


def _test_windows(
    coef: torch.Tensor,
    face: torch.Tensor,
    start: torch.Tensor,
    table: torch.Tensor,
    hit: torch.Tensor,
) -> None:
    """Mark in ``hit`` the slots of windows ``start`` covered by, and behind, ``face``."""
    rows = table.index_select(1, start)  # (3 * WINDOW, n): u, v, key of each slot
    c = coef.index_select(1, face)  # (9, n)
    du = rows[:WINDOW] - c[0]
    dv = rows[WINDOW:2 * WINDOW] - c[1]
    depth = torch.addcmul(c[6], c[7], du).addcmul_(c[8], dv)
    covered = depth < rows[2 * WINDOW:]
    wa = torch.addcmul(c[2] * du, c[3], dv)
    wb = torch.addcmul(c[4] * du, c[5], dv)
    covered &= torch.minimum(wa, wb) >= 0
    covered &= wa + wb <= 1
    pair = covered.view(-1).nonzero().squeeze(1)  # k * n + window
    if pair.numel():
        n = start.shape[0]
        slot = start.index_select(0, pair % n)
        hit[slot + torch.div(pair, n, rounding_mode="floor")] = True
