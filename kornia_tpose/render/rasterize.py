"""Vectorised z-buffer rasterization of triangle meshes in pure PyTorch."""

from __future__ import annotations

import torch
from kornia.geometry.camera import PinholeCamera
from kornia.geometry.linalg import transform_points

from kornia_tpose.core.check import check_floating, check_shape, check_tensor
from kornia_tpose.geometry.camera import WeakPerspectiveCamera
from kornia_tpose.render.fragments import Fragments

__all__ = ["rasterize", "rasterize_mesh", "screen_vertices_for", "check_raster_inputs"]

# Columns of the per-face table that candidates gather from.
_X0, _Y0, _X1, _Y1, _X2, _Y2, _Z0, _Z1, _Z2, _AREA = range(10)


def check_raster_inputs(
    screen_vertices: torch.Tensor, faces: torch.Tensor, image_size: tuple[int, int]
) -> tuple[int, int]:
    """Check the arguments shared by :func:`rasterize` and its naive reference.

    Returns:
        ``(H, W)`` as Python ints.
    """
    check_shape(screen_vertices, ["B", "N", 3], "screen_vertices")
    check_floating(screen_vertices, "screen_vertices")
    check_tensor(faces, "faces")
    check_shape(faces, ["F", 3], "faces")
    if faces.dtype != torch.int64:
        raise TypeError(f"faces: expected dtype torch.int64, got {faces.dtype}")
    if faces.device != screen_vertices.device:
        raise ValueError(
            f"faces: expected a tensor on {screen_vertices.device} (the device of "
            f"screen_vertices), got one on {faces.device}"
        )
    if faces.numel() > 0:
        low, high = int(faces.min()), int(faces.max())
        n = screen_vertices.shape[1]
        if low < 0 or high >= n:
            raise ValueError(
                f"faces: expected vertex indices in [0, {n - 1}] (screen_vertices has {n} "
                f"vertices), got values in [{low}, {high}]"
            )
    if (
        not isinstance(image_size, (tuple, list))
        or len(image_size) != 2
        or not all(isinstance(s, int) and not isinstance(s, bool) and s > 0 for s in image_size)
    ):
        raise ValueError(f"image_size: expected (H, W) with two positive ints, got {image_size!r}")
    return int(image_size[0]), int(image_size[1])


def _face_table(
    screen_vertices: torch.Tensor,
    faces: torch.Tensor,
    image_size: tuple[int, int],
    perspective: bool,
    cull_backfaces: bool,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Per-face data of the faces that can cover a pixel centre.

    Returns:
        ``table (K, 10)`` (vertex x, y for the three corners, depths, signed area),
        ``face_ids (K,)`` global ids ``b * F + f``, and ``boxes (K, 4)`` ``int64``
        (first column, first row, width, height of the pixel-centre bounding box).
    """
    height, width = image_size
    tri = screen_vertices[:, faces].reshape(-1, 3, 3)  # (B*F, corner, xyz)
    x, y, z = tri[..., 0], tri[..., 1], tri[..., 2]
    area = (x[:, 1] - x[:, 0]) * (y[:, 2] - y[:, 0]) - (y[:, 1] - y[:, 0]) * (x[:, 2] - x[:, 0])
    keep = torch.isfinite(tri).flatten(1).all(1) & (area != 0)
    if perspective:
        keep &= (z > 0).all(1)
    if cull_backfaces:
        keep &= area < 0
    # Pixel centres are the integer points; clamp in floating point before the cast.
    col0 = x.amin(1).clamp(-1.0, width).ceil()
    col1 = x.amax(1).clamp(-1.0, width).floor().clamp(max=width - 1)
    row0 = y.amin(1).clamp(-1.0, height).ceil()
    row1 = y.amax(1).clamp(-1.0, height).floor().clamp(max=height - 1)
    col0 = col0.clamp(min=0)
    row0 = row0.clamp(min=0)
    keep &= (col0 <= col1) & (row0 <= row1)
    ids = keep.nonzero().squeeze(1)
    table = torch.cat([tri[ids, :, :2].reshape(-1, 6), z[ids], area[ids, None]], dim=1)
    boxes = torch.stack([col0[ids], row0[ids], col1[ids] - col0[ids] + 1,
                         row1[ids] - row0[ids] + 1], dim=1).long()
    return table, ids, boxes


def _edge_weights(
    table: torch.Tensor, px: torch.Tensor, py: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Edge functions of the point (px, py) opposite each corner (unnormalised bary)."""
    x0, y0 = table[:, _X0], table[:, _Y0]
    x1, y1 = table[:, _X1], table[:, _Y1]
    x2, y2 = table[:, _X2], table[:, _Y2]
    w0 = (x2 - x1) * (py - y1) - (y2 - y1) * (px - x1)
    w1 = (x0 - x2) * (py - y2) - (y0 - y2) * (px - x2)
    w2 = (x1 - x0) * (py - y0) - (y1 - y0) * (px - x0)
    return w0, w1, w2


def _depth(table: torch.Tensor, w0, w1, w2, perspective: bool) -> torch.Tensor:
    """Interpolated depth from unnormalised weights (perspective: harmonic in camera z)."""
    area = table[:, _AREA]
    z0, z1, z2 = table[:, _Z0], table[:, _Z1], table[:, _Z2]
    if perspective:
        return area / (w0 / z0 + w1 / z1 + w2 / z2)
    return (w0 * z0 + w1 * z1 + w2 * z2) / area


def _candidates(
    table: torch.Tensor, boxes: torch.Tensor, first: int, last: int, width: int
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Every (face, pixel) pair of the bounding boxes of faces ``first:last``.

    Returns the row of ``table`` of each candidate and its column, row as floats and
    its flat pixel index within the view (``row * width + col``).
    """
    box = boxes[first:last]
    counts = box[:, 2] * box[:, 3]
    local_face = torch.repeat_interleave(
        torch.arange(first, last, device=table.device), counts
    )
    starts = torch.cumsum(counts, 0) - counts
    offset = torch.arange(local_face.shape[0], device=table.device) - starts[local_face - first]
    rows_box = box[local_face - first]
    col = rows_box[:, 0] + offset % rows_box[:, 2]
    row = rows_box[:, 1] + offset // rows_box[:, 2]
    return local_face, col, row, row * width + col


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
        max_candidates: how many (face, pixel) pairs are tested at once; bounds the
            memory (about 100 bytes per pair) without changing the result.

    Returns:
        :class:`~kornia_tpose.render.fragments.Fragments`: ``pix_to_face (B, H, W)`` int64
        (``-1`` background), ``bary (B, H, W, 3)`` and ``zbuf (B, H, W)`` (``+inf``
        background), in the dtype of ``screen_vertices``.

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
    if not isinstance(max_candidates, int) or max_candidates < 1:
        raise ValueError(f"max_candidates: expected a positive int, got {max_candidates!r}")
    with torch.no_grad():
        return _rasterize(
            screen_vertices.detach(), faces, (height, width), perspective, cull_backfaces,
            max_candidates,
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
    batch, device, dtype = screen_vertices.shape[0], screen_vertices.device, screen_vertices.dtype
    num_faces = faces.shape[0]
    num_pixels = height * width
    table, face_ids, boxes = _face_table(
        screen_vertices, faces, image_size, perspective, cull_backfaces
    )
    view = torch.div(face_ids, max(num_faces, 1), rounding_mode="floor")

    # Split the faces into groups of at most max_candidates (face, pixel) pairs.
    counts = boxes[:, 2] * boxes[:, 3]
    ends = torch.cumsum(counts, 0)
    bounds = [0]
    while bounds[-1] < table.shape[0]:
        start = bounds[-1]
        before = int(ends[start - 1]) if start > 0 else 0
        stop = int(torch.searchsorted(ends, before + max_candidates, right=True))
        bounds.append(max(stop, start + 1))

    # Pass 1: nearest depth per pixel. Pass 2: lowest face index among the nearest.
    zmin = torch.full((batch * num_pixels,), float("inf"), dtype=dtype, device=device)
    inside = []
    for first, last in zip(bounds[:-1], bounds[1:]):
        local, col, row, pix = _candidates(table, boxes, first, last, width)
        rows = table[local]
        w0, w1, w2 = _edge_weights(rows, col.to(dtype), row.to(dtype))
        sign = rows[:, _AREA].sign()
        hit = ((w0 * sign) >= 0) & ((w1 * sign) >= 0) & ((w2 * sign) >= 0)
        local, pix = local[hit], pix[hit] + view[local[hit]] * num_pixels
        depth = _depth(rows[hit], w0[hit], w1[hit], w2[hit], perspective) + 0.0
        zmin.scatter_reduce_(0, pix, depth, "amin")
        inside.append((local, pix, depth))
    best = torch.full((batch * num_pixels,), table.shape[0], dtype=torch.int64, device=device)
    for local, pix, depth in inside:
        nearest = depth == zmin[pix]
        best.scatter_reduce_(0, pix[nearest], local[nearest], "amin")

    # Barycentrics and depth of the winners, recomputed per pixel.
    covered = (best < table.shape[0]).nonzero().squeeze(1)
    winner = best[covered]
    rows = table[winner]
    within = covered % num_pixels
    w0, w1, w2 = _edge_weights(rows, (within % width).to(dtype), (within // width).to(dtype))
    weights = torch.stack([w0, w1, w2], dim=1)
    if perspective:
        weights = weights / rows[:, _Z0:_Z2 + 1]
    bary_hit = weights / weights.sum(1, keepdim=True)

    pix_to_face = torch.full((batch * num_pixels,), -1, dtype=torch.int64, device=device)
    pix_to_face[covered] = face_ids[winner] - view[winner] * num_faces
    bary = torch.zeros(batch * num_pixels, 3, dtype=dtype, device=device)
    bary[covered] = bary_hit
    zbuf = zmin
    return Fragments(
        pix_to_face=pix_to_face.view(batch, height, width),
        bary=bary.view(batch, height, width, 3),
        zbuf=zbuf.view(batch, height, width),
    )


def screen_vertices_for(
    vertices: torch.Tensor,
    camera: WeakPerspectiveCamera | PinholeCamera,
    image_size: tuple[int, int],
) -> tuple[torch.Tensor, bool]:
    """Screen-space vertices ``(u, v, depth)`` of a mesh seen by a camera.

    Convention:
        A :class:`~kornia_tpose.geometry.WeakPerspectiveCamera` gives
        :meth:`~kornia_tpose.geometry.WeakPerspectiveCamera.to_screen` (OpenCV pixels,
        depth ``(R X)_z``) and orthographic rasterization. A kornia ``PinholeCamera``
        gives ``(u, v) = pinhole.project(X)`` read as OpenCV pixels (the principal
        point ``(cx, cy)`` in the same convention) and depth the camera-frame z of
        ``extrinsics @ X``; rasterization is then perspective.

    Args:
        vertices: ``(B, N, 3)`` world (body-frame) vertices, one mesh per camera.
        camera: ``B`` weak-perspective cameras or a kornia ``PinholeCamera`` of batch ``B``.
        image_size: ``(H, W)``.

    Returns:
        ``(screen_vertices (B, N, 3), perspective)``.
    """
    check_floating(vertices, "vertices")
    check_shape(vertices, ["B", "N", 3], "vertices")
    if isinstance(camera, WeakPerspectiveCamera):
        return camera.to_screen(vertices, image_size), False
    if isinstance(camera, PinholeCamera):
        if camera.batch_size != vertices.shape[0]:
            raise ValueError(
                f"camera: expected a PinholeCamera of batch {vertices.shape[0]} (one per mesh "
                f"of vertices), got batch {camera.batch_size}"
            )
        if camera.intrinsics.device != vertices.device or camera.intrinsics.dtype != vertices.dtype:
            raise ValueError(
                f"camera: expected intrinsics on {vertices.device} with dtype {vertices.dtype} "
                f"(those of vertices), got {camera.intrinsics.device}, {camera.intrinsics.dtype}"
            )
        depth = transform_points(camera.extrinsics, vertices)[..., 2:]
        return torch.cat([camera.project(vertices), depth], dim=-1), True
    raise TypeError(
        "camera: expected a kornia_tpose.geometry.WeakPerspectiveCamera or a kornia "
        f"PinholeCamera, got {type(camera).__name__}"
    )


def rasterize_mesh(
    vertices: torch.Tensor,
    faces: torch.Tensor,
    camera: WeakPerspectiveCamera | PinholeCamera,
    image_size: tuple[int, int],
    cull_backfaces: bool = False,
) -> Fragments:
    """Rasterize meshes seen by cameras: :func:`screen_vertices_for` then :func:`rasterize`.

    Convention:
        See :func:`screen_vertices_for` (which projection, which depth) and
        :func:`rasterize` (pixel centres, ties, windings). Weak-perspective cameras give
        screen-space barycentrics and ``zbuf = (R X)_z``; pinhole cameras give
        perspective-correct barycentrics and ``zbuf`` = camera-frame z.

    Args:
        vertices: ``(B, N, 3)`` vertices, one mesh per camera.
        faces: ``(F, 3)`` ``int64``.
        camera: a batch of ``B`` weak-perspective cameras or a kornia ``PinholeCamera``.
        image_size: ``(H, W)``.
        cull_backfaces: skip faces turned away from the camera.

    Returns:
        :class:`~kornia_tpose.render.fragments.Fragments`.

    Example:
        >>> import torch
        >>> from kornia_tpose.geometry import WeakPerspectiveCamera
        >>> verts = torch.tensor([[[-1.0, -1.0, 0.0], [1.0, -1.0, 0.0], [-1.0, 1.0, 0.0]]])
        >>> cam = WeakPerspectiveCamera(torch.tensor([1.0]), torch.zeros(1, 2))
        >>> rasterize_mesh(verts, torch.tensor([[0, 1, 2]]), cam, (2, 2)).pix_to_face[0]
        tensor([[ 0,  0],
                [ 0, -1]])
    """
    screen, perspective = screen_vertices_for(vertices, camera, image_size)
    return rasterize(screen, faces, image_size, perspective=perspective,
                     cull_backfaces=cull_backfaces)
