"""Vectorised z-buffer rasterization of triangle meshes in pure PyTorch."""

from __future__ import annotations

from dataclasses import dataclass

import torch

from kornia_tpose.core.check import (
    check_faces,
    check_finite,
    check_floating,
    check_shape,
    is_index,
)
from kornia_tpose.core.precision import HALF_DTYPES
from kornia_tpose.geometry.camera import check_image_size
from kornia_tpose.geometry.camera_model import Camera, CameraLike, as_camera, check_camera_batch
from kornia_tpose.kernels import run_chunks
from kornia_tpose.render.fragments import Fragments

__all__ = ["rasterize", "rasterize_mesh", "check_raster_inputs", "check_mesh_camera"]

def check_raster_inputs(
    screen_vertices: torch.Tensor, faces: torch.Tensor, image_size: tuple[int, int]
) -> tuple[int, int]:
    """Check the arguments shared by :func:`rasterize` and its naive reference.

    Args:
        screen_vertices: ``(B, N, 3)`` floating point screen vertices.
        faces: ``(F, 3)`` ``int64`` indices into the ``N`` vertices, on the vertices'
            device.
        image_size: ``(H, W)``, two positive ints.

    Returns:
        ``(H, W)`` as Python ints.

    Raises:
        ShapeError: when ``screen_vertices`` is not ``(B, N, 3)`` or ``faces`` not
            ``(F, 3)``.
        TypeError: when ``screen_vertices`` is not a floating-point tensor,
            ``faces`` not an ``int64`` tensor, or ``perspective`` or ``cull_backfaces``
            not a bool.
        ValueError: when a face index is out of ``[0, N - 1]``, ``faces`` is on another
            device than ``screen_vertices``, or ``image_size`` is not two positive ints.
    """
    check_shape(screen_vertices, ["B", "N", 3], "screen_vertices")
    check_floating(screen_vertices, "screen_vertices")
    check_faces(faces, screen_vertices.shape[1], "faces")
    if faces.device != screen_vertices.device:
        raise ValueError(
            f"faces: expected a tensor on {screen_vertices.device} (the device of "
            f"screen_vertices), got one on {faces.device}"
        )
    return check_image_size(image_size)


def check_mesh_camera(
    vertices: torch.Tensor, camera: object, image_size: tuple[int, int]
) -> tuple[Camera, tuple[int, int]]:
    """Check the meshes and cameras of :func:`rasterize_mesh` and ``render_mesh``.

    ``vertices`` must be ``(B, N, 3)`` floating point with finite values, ``camera`` a
    camera (see :func:`~kornia_tpose.geometry.camera_model.as_camera`) of batch ``B``,
    of the vertices' dtype and device, that sees images of ``image_size`` (a kornia
    ``PinholeCamera`` built for another image size would draw the mesh at the pixels
    of that size), with valid parameters (value checks).

    Args:
        vertices: ``(B, N, 3)`` floating-point vertices, one mesh per camera.
        camera: ``B`` cameras, anything
            :func:`~kornia_tpose.geometry.camera_model.as_camera` accepts.
        image_size: ``(H, W)``, two positive ints.

    Returns:
        The camera as a :class:`~kornia_tpose.geometry.camera_model.Camera` and
        ``(H, W)`` as Python ints.

    Raises:
        ShapeError: on vertices that are not ``(B, N, 3)``, a batch of cameras other than
            ``B`` or cameras of another image size.
        TypeError: on non-floating vertices, another dtype than the camera's or an
            object that is no camera.
        ValueError: on an invalid ``image_size`` or vertices on another device.
        ValueCheckError: on non-finite vertices or invalid camera parameters.
    """
    check_floating(vertices, "vertices")
    dims = check_shape(vertices, ["B", "N", 3], "vertices")
    size = check_image_size(image_size)
    cam = as_camera(camera)
    check_camera_batch(cam, dims["B"], "vertices")
    if cam.dtype != vertices.dtype:
        raise TypeError(
            f"vertices: expected dtype {cam.dtype} (the camera's), got {vertices.dtype}"
        )
    if cam.device != vertices.device:
        raise ValueError(
            f"vertices: expected a tensor on {cam.device} (the device of camera), got one "
            f"on {vertices.device}"
        )
    cam.check_image(size, "camera")
    check_finite(vertices, "vertices")  # value checks: see kornia_tpose.core.check
    cam.check_values("camera")
    return cam, size


# Rows of _FaceSetup.coef: edge function i is w_i = (B_i dy + C_i) + A_i dx in box-local
# pixel coordinates (dx, dy), signed so that w_i >= 0 inside; the z-buffer key is
# (NB dy + NC) + NA dx; IZ_i are the inverse corner depths (perspective only).
_A, _B, _C, _NEAR, _IZ = 0, 3, 6, 9, 12
# Faces set up at once: this many divided by F views per chunk. On the CPU a cache's
# worth; on other devices, where each chunk costs kernel launches and host waits, enough
# for 64 views of a 27k-face mesh (about 0.4 GB of temporaries at 224 x 224).
_FACES_PER_CHUNK = 1 << 15
_DEVICE_FACES_PER_CHUNK = 1 << 21


@dataclass
class _FaceSetup:
    """Per-face data of the ``K`` faces whose box holds a pixel centre, one column each.

    Coordinates are local to each face's box origin (its first pixel centre), which
    keeps the edge functions accurate far from the image origin.

    Attributes:
        ids: ``(K,)`` global ids ``b * F + f``, increasing.
        coef: ``(12, K)`` or ``(15, K)``, the rows named by ``_A, _B, _C, _NEAR, _IZ``.
        box: ``(4, K)`` ``int64``: first column, first row, width and height of the
            pixel-centre box; the height is zero for faces that are not rasterized.
        pixel0: ``(K,)`` ``int64`` flat index ``b * H * W + row * W + col`` of the origin.
    """

    ids: torch.Tensor
    coef: torch.Tensor
    box: torch.Tensor
    pixel0: torch.Tensor


def _min3(a: torch.Tensor) -> torch.Tensor:
    return torch.minimum(torch.minimum(a[0], a[1]), a[2])


def _max3(a: torch.Tensor) -> torch.Tensor:
    return torch.maximum(torch.maximum(a[0], a[1]), a[2])


def _setup_faces(
    screen: torch.Tensor,
    faces: torch.Tensor,
    image_size: tuple[int, int],
    perspective: bool,
    cull_backfaces: bool,
) -> _FaceSetup:
    height, width = image_size
    batch, num_verts = screen.shape[:2]
    num_faces = faces.shape[0]
    # corner[k, c] is coordinate k (u, v, depth) of corner c of every face, (B * F,).
    index = faces.t()[:, None, :] + num_verts * torch.arange(batch, device=faces.device)[:, None]
    corner = screen.reshape(-1, 3).t().index_select(1, index.reshape(-1)).view(3, 3, -1)
    x, y = corner[0], corner[1]
    # Pixel centres are the integer points; NaN bounds fail the comparisons below.
    col0 = _min3(x).ceil_().clamp_(0, width)
    col1 = _max3(x).floor_().clamp_(-1, width - 1)
    row0 = _min3(y).ceil_().clamp_(0, height)
    row1 = _max3(y).floor_().clamp_(-1, height - 1)
    sel = ((col0 <= col1) & (row0 <= row1)).nonzero().squeeze(1)
    picked = corner.view(9, -1).index_select(1, sel)
    x, y, z = picked[0:3], picked[3:6], picked[6:9]
    col0, row0, col1, row1 = (b.index_select(0, sel) for b in (col0, row0, col1, row1))
    x, y = x - col0, y - row0
    # Edge i runs from corner a = i + 1 to corner b = i + 2: w_i(p) = (b - a) x (p - a).
    ax, ay, bx, by = x.roll(-1, 0), y.roll(-1, 0), x.roll(-2, 0), y.roll(-2, 0)
    coef_a = ay - by
    coef_b = bx - ax
    coef_c = -coef_a * ax - coef_b * ay
    area = coef_c.sum(0)  # twice the signed area: the edge functions sum to it everywhere
    valid = (area != 0) & torch.isfinite(picked).all(0)
    if perspective:
        valid &= _min3(z) > 0
    if cull_backfaces:
        valid &= area < 0
    sign = area.sign()
    weight = 1.0 / z if perspective else z
    rows = [coef_a * sign + 0.0, coef_b * sign, coef_c * sign]  # + 0.0: no -0 slopes
    near = [(c * weight).sum(0) / area.abs() for c in rows]
    rows.append(-torch.stack(near) if perspective else torch.stack(near))
    if perspective:
        rows.append(weight)
    box = torch.stack([col0, row0, col1 - col0 + 1, (row1 - row0 + 1) * valid]).long()
    view = torch.div(sel, max(num_faces, 1), rounding_mode="floor")
    return _FaceSetup(
        ids=sel,
        coef=torch.cat(rows),
        box=box,
        pixel0=view * (height * width) + box[1] * width + box[0],
    )


def _covered_pairs(
    setup: _FaceSetup, first: int, last: int, width: int
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Every covered (face, pixel) pair of faces ``first:last`` of ``setup``.

    Each face's box is cut into pixel rows; on a row the edge functions are affine in
    the column, so the covered pixel centres form one span, from the largest column
    where a rising edge function turns non-negative to the smallest where a falling
    one is still non-negative. Only the covered pairs are enumerated.

    Returns the flat pixel index (``b * H * W + y * W + x``), the z-buffer key and the
    column of ``setup`` of every pair.
    """
    device, dtype = setup.coef.device, setup.coef.dtype
    box = setup.box[:, first:last]
    heights = box[3]
    local = torch.repeat_interleave(torch.arange(last - first, device=device), heights)
    row_start = (torch.cumsum(heights, 0) - heights).index_select(0, local)
    dy = torch.arange(local.shape[0], device=device) - row_start
    dy_f = dy.to(dtype)
    coef = setup.coef[:_IZ, first:last].index_select(1, local)  # (12, R)
    # w_i = offset_i + slope_i * dx >= 0 bounds dx from below where slope_i >= 0 and from
    # above where slope_i < 0, at cross_i = -offset_i / slope_i. A flat edge (slope +0)
    # gives cross = -inf when offset > 0 (no bound), +inf when offset < 0 (empty row)
    # and NaN when offset = 0 (no bound: fmax / fmin ignore NaN).
    slope = coef[_A:_A + 3]
    cross = (coef[_B:_B + 3] * dy_f + coef[_C:_C + 3]).neg_().div_(slope)  # (3, R)
    rising = slope >= 0
    low = cross.ceil().masked_fill_(~rising, -torch.inf)
    high = cross.floor_().masked_fill_(rising, torch.inf)
    low = torch.fmax(torch.fmax(low[0], low[1]), low[2]).clamp_(min=0.0)
    last_col = (box[2].index_select(0, local) - 1).to(dtype)
    high = torch.fmin(torch.fmin(high[0], high[1]), torch.fmin(high[2], last_col))
    count = (high - low).add_(1.0).clamp_(min=0.0)
    low = low.masked_fill_(count == 0, 0.0).long()
    count = count.long()
    span = torch.repeat_interleave(torch.arange(local.shape[0], device=device), count)
    pair = torch.arange(span.shape[0], device=device)
    shift = low - (torch.cumsum(count, 0) - count)  # dx = pair + shift[span]
    ints = torch.stack(
        [shift, setup.pixel0[first:last].index_select(0, local) + dy * width + shift,
         local + first]
    ).index_select(1, span)
    floats = torch.stack([coef[_NEAR + 1] * dy_f + coef[_NEAR + 2], coef[_NEAR]])
    floats = floats.index_select(1, span)
    key = floats[0] + floats[1] * (pair + ints[0]).to(dtype)
    return pair + ints[1], key, ints[2]


def _order_key(key: torch.Tensor, rows: torch.Tensor) -> torch.Tensor:
    """Pack a float32 key and a column index into one int64 ordered as (key, column)."""
    bits = (key + 0.0).view(torch.int32)  # + 0.0 turns -0.0 into +0.0
    bits = bits ^ ((bits >> 31) & 0x7FFFFFFF)  # negative floats: reverse their order
    return bits.long() * (1 << 32) + rows


def _winners(
    setup: _FaceSetup,
    image_size: tuple[int, int],
    batch: int,
    max_candidates: int,
) -> tuple[torch.Tensor, torch.Tensor]:
    """The covered pixels (flat indices) and the column of ``setup`` of their nearest face.

    float32 keys are packed with the face into one int64 and reduced once; other
    dtypes take two reductions (nearest key, then lowest face among the nearest).
    """
    height, width = image_size
    device = setup.coef.device
    num_pixels = batch * height * width
    packed = setup.coef.dtype == torch.float32
    empty = torch.iinfo(torch.int64).max
    best = torch.full((num_pixels,), empty, dtype=torch.int64, device=device)
    if not packed:
        zmin = torch.full((num_pixels,), torch.inf, dtype=setup.coef.dtype, device=device)
        found = []
    # Groups of faces whose boxes hold at most max_candidates pixels (one face at least).
    ends = torch.cumsum(setup.box[2] * setup.box[3], 0)
    first = 0
    while first < ends.shape[0]:
        before = int(ends[first - 1]) if first > 0 else 0
        last = max(first + 1, int(torch.searchsorted(ends, before + max_candidates, right=True)))
        pixel, key, rows = _covered_pairs(setup, first, last, width)
        if packed:
            best.scatter_reduce_(0, pixel, _order_key(key, rows), "amin")
        else:
            zmin.scatter_reduce_(0, pixel, key, "amin")
            found.append((pixel, key, rows))
        first = last
    if not packed:
        for pixel, key, rows in found:
            nearest = key == zmin[pixel]
            best.scatter_reduce_(0, pixel[nearest], rows[nearest], "amin")
    covered = (best != empty).nonzero().squeeze(1)
    cols = best.index_select(0, covered)
    return covered, cols & 0xFFFFFFFF if packed else cols


def rasterize(
    screen_vertices: torch.Tensor,
    faces: torch.Tensor,
    image_size: tuple[int, int],
    perspective: bool = False,
    cull_backfaces: bool = False,
    max_candidates: int = 1 << 22,
) -> Fragments:
    """Rasterize triangle meshes given in screen space: nearest face, barycentrics, depth.

    Every pixel centre is tested against the faces whose bounding box contains it
    (edge functions), and a z-buffer keeps the nearest. Runs without gradients
    (under :func:`torch.no_grad`): texture sampling differentiates through the
    barycentric interpolation of vertices it does itself, not through this function.

    Convention:
        ``screen_vertices[..., :2]`` are pixel coordinates ``(u, v)`` in OpenCV's
        convention: the centre of pixel (row ``y``, column ``x``) is at ``(u, v) = (x, y)``,
        ``u`` to the right, ``v`` down. Pixels are sampled at their centres only (no
        anti-aliasing). ``screen_vertices[..., 2]`` is the depth, larger is farther.
        A face covers a pixel centre that lies inside it or on its boundary (edges and
        corners included), so a centre on an edge shared by two faces is covered by both
        and the z-buffer decides. Both windings are rasterized unless ``cull_backfaces``:
        then only faces with signed area
        ``(u1 - u0) (v2 - v0) - (v1 - v0) (u2 - u0) < 0`` are kept, which are the
        front-facing ones for counter-clockwise-outward faces seen by an OpenCV camera
        (x right, y down, z forward). Ties: the nearest depth wins, equal depths go to the
        lower face index. Degenerate (zero-area) faces, faces with a non-finite
        coordinate and, when ``perspective``, faces with a corner at depth ``<= 0`` (no
        near-plane clipping) are skipped.

    Args:
        screen_vertices: ``(B, N, 3)`` floating point, ``(u, v, depth)`` per vertex of each
            of the ``B`` meshes (one mesh per view).
        faces: ``(F, 3)`` ``int64`` vertex indices, shared by the batch.
        image_size: ``(H, W)`` in pixels.
        perspective: when ``True``, the depth is the camera-frame z (positive) of a
            perspective projection, barycentrics are perspective-correct (screen
            barycentrics divided by each corner's z, renormalised) and ``zbuf`` is the
            camera z of the surface point. When ``False`` (weak-perspective /
            orthographic), screen-space barycentrics and linearly interpolated depth.
        cull_backfaces: skip back-facing faces (see the convention).
        max_candidates: at most this many bounding-box pixels are processed at once
            (one face at least); bounds the memory without changing the result.

    Returns:
        :class:`~kornia_tpose.render.fragments.Fragments`: ``pix_to_face (B, H, W)`` int64
        (``-1`` background), ``bary (B, H, W, 3)`` and ``zbuf (B, H, W)`` (``+inf``
        background), in the dtype of ``screen_vertices`` (float16 and bfloat16 inputs
        are rasterized in float32).

    Raises:
        ShapeError: when ``screen_vertices`` is not ``(B, N, 3)`` or ``faces`` not
            ``(F, 3)``.
        TypeError: when ``screen_vertices`` is not a floating-point tensor,
            ``faces`` not an ``int64`` tensor, or ``perspective`` or ``cull_backfaces``
            not a bool.
        ValueError: when a face index is out of ``[0, N - 1]``, ``faces`` is on another
            device than ``screen_vertices``, ``image_size`` is not two positive ints or
            ``max_candidates`` not a positive int (a bool is refused; numpy ints
            are taken).

    Example:
        >>> import torch
        >>> verts = torch.tensor([[[0.0, 0.0, 1.0], [3.0, 0.0, 1.0], [0.0, 3.0, 1.0]]])
        >>> faces = torch.tensor([[0, 1, 2]])
        >>> frags = rasterize(verts, faces, image_size=(4, 4))
        >>> frags.pix_to_face[0]
        tensor([[ 0,  0,  0,  0],
                [ 0,  0,  0, -1],
                [ 0,  0, -1, -1],
                [ 0, -1, -1, -1]])
        >>> frags.bary[0, 1, 1]
        tensor([0.3333, 0.3333, 0.3333])

    """
    height, width = check_raster_inputs(screen_vertices, faces, image_size)
    if not is_index(max_candidates) or max_candidates < 1:  # a bool is no count
        raise ValueError(f"max_candidates: expected a positive int, got {max_candidates!r}")
    for name, flag in (("perspective", perspective), ("cull_backfaces", cull_backfaces)):
        if not isinstance(flag, bool):  # "no" would count as True
            raise TypeError(f"{name}: expected a bool, got {flag!r}")
    with torch.no_grad():
        return _rasterize(
            screen_vertices.detach(), faces, (height, width), perspective, cull_backfaces,
            int(max_candidates),
        )


def _rasterize(
    screen_vertices: torch.Tensor,
    faces: torch.Tensor,
    image_size: tuple[int, int],
    perspective: bool,
    cull_backfaces: bool,
    max_candidates: int,
) -> Fragments:
    height, width = image_size
    batch, dtype, device = screen_vertices.shape[0], screen_vertices.dtype, faces.device
    work_dtype = torch.float32 if dtype in HALF_DTYPES else dtype
    pix_to_face = torch.full((batch, height, width), -1, dtype=torch.int64, device=device)
    bary = torch.zeros(batch, height, width, 3, dtype=dtype, device=device)
    zbuf = torch.full((batch, height, width), torch.inf, dtype=dtype, device=device)
    # A few views at a time keep the per-face temporaries small (cache-sized on CPUs);
    # on the CPU two chunks run at once (run_chunks).
    budget = _FACES_PER_CHUNK if device.type == "cpu" else _DEVICE_FACES_PER_CHUNK
    step = max(1, budget // max(faces.shape[0], 1))
    chunks = [slice(first, min(first + step, batch)) for first in range(0, batch, step)]

    def work(views: slice) -> None:
        with torch.no_grad():  # grad mode is per thread
            setup = _setup_faces(screen_vertices[views].to(work_dtype), faces, image_size,
                                 perspective, cull_backfaces)
            covered, cols = _winners(setup, image_size, views.stop - views.start,
                                     max_candidates)
            _fill(setup, covered, cols, image_size, perspective, faces.shape[0],
                  (pix_to_face[views].view(-1), bary[views].view(-1, 3), zbuf[views].view(-1)))

    run_chunks(work, chunks, device)
    return Fragments(pix_to_face=pix_to_face, bary=bary, zbuf=zbuf, num_faces=faces.shape[0])


def _fill(
    setup: _FaceSetup,
    covered: torch.Tensor,
    cols: torch.Tensor,
    image_size: tuple[int, int],
    perspective: bool,
    num_faces: int,
    out: tuple[torch.Tensor, torch.Tensor, torch.Tensor],
) -> None:
    """Write face index, barycentrics and depth of the winners into flat outputs.

    ``cols`` are the columns of ``setup`` of the faces nearest at flat pixels ``covered``.
    """
    height, width = image_size
    pix_to_face, bary, zbuf = out
    within = covered % (height * width)
    origin = setup.box[:2].index_select(1, cols)
    dtype = setup.coef.dtype
    dy = (torch.div(within, width, rounding_mode="floor") - origin[1]).to(dtype)
    dx = (within % width - origin[0]).to(dtype)
    coef = setup.coef.index_select(1, cols)
    weights = torch.stack(
        [(coef[_B + i] * dy + coef[_C + i]) + coef[_A + i] * dx for i in range(3)], 1
    )
    key = (coef[_NEAR + 1] * dy + coef[_NEAR + 2]) + coef[_NEAR] * dx
    if perspective:
        weights = weights * coef[_IZ:].t()
        key = -1.0 / key
    pix_to_face.index_copy_(0, covered, setup.ids.index_select(0, cols) % max(num_faces, 1))
    bary.index_copy_(0, covered, (weights / weights.sum(1, keepdim=True)).to(bary.dtype))
    zbuf.index_copy_(0, covered, key.to(zbuf.dtype))


def rasterize_mesh(
    vertices: torch.Tensor,
    faces: torch.Tensor,
    camera: CameraLike,
    image_size: tuple[int, int],
    cull_backfaces: bool = False,
) -> Fragments:
    """Rasterize meshes seen by cameras: their screen vertices, then :func:`rasterize`.

    Convention:
        See :func:`~kornia_tpose.geometry.camera_model.screen_vertices_for` (which
        projection, which depth) and
        :func:`rasterize` (pixel centres, ties, windings). Weak-perspective cameras give
        screen-space barycentrics and ``zbuf = (R X)_z``; pinhole cameras give
        perspective-correct barycentrics and ``zbuf`` = camera-frame z.

    Args:
        vertices: ``(B, N, 3)`` vertices, one mesh per camera, in the cameras' dtype.
        faces: ``(F, 3)`` ``int64``.
        camera: ``B`` cameras: weak-perspective cameras, a kornia ``PinholeCamera`` of
            the image size or any :class:`~kornia_tpose.geometry.camera_model.Camera`.
        image_size: ``(H, W)``.
        cull_backfaces: skip faces turned away from the camera.

    Returns:
        :class:`~kornia_tpose.render.fragments.Fragments`.

    Raises:
        ShapeError: on a batch of vertices other than the cameras' and on a
            ``PinholeCamera`` whose height and width are not ``image_size``; when
            ``vertices`` is not ``(B, N, 3)`` or ``faces`` not ``(F, 3)``.
        TypeError: when ``vertices`` is not floating point or not of the cameras'
            dtype, ``faces`` is not ``int64``, or ``camera`` is no camera.
        ValueError: when ``image_size`` is not two positive ints, ``vertices`` or
            ``faces`` is on another device than the cameras, or a face index is out of
            ``[0, N - 1]``.
        ValueCheckError: on non-finite vertices or camera parameters (value checks,
            see :mod:`kornia_tpose.core.check`; :func:`rasterize` itself skips faces
            with a non-finite screen coordinate).

    Example:
        >>> import torch
        >>> from kornia_tpose.geometry import WeakPerspectiveCamera
        >>> verts = torch.tensor([[[-1.0, -1.0, 0.0], [1.0, -1.0, 0.0], [-1.0, 1.0, 0.0]]])
        >>> cam = WeakPerspectiveCamera(torch.tensor([1.0]), torch.zeros(1, 2))
        >>> rasterize_mesh(verts, torch.tensor([[0, 1, 2]]), cam, (2, 2)).pix_to_face[0]
        tensor([[ 0,  0],
                [ 0, -1]])
    """
    cam, image_size = check_mesh_camera(vertices, camera, image_size)
    return rasterize(cam.to_screen(vertices, image_size), faces, image_size,
                     perspective=cam.perspective, cull_backfaces=cull_backfaces)
