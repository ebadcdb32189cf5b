"""Texture maps: an image's colours sampled at the projected texels of a posed mesh.

TexturePose (paper, §3.3) compares, across views of one person, the texture map
``A`` (the image bilinearly sampled where each texel of the UV atlas projects) on
the texels that are visible (``V``) in both. ``A`` depends on the pose and camera
only through the sampling positions, which is the gradient path that supervises
the pose; ``V`` is a hard, non-differentiable mask.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterator
from dataclasses import dataclass, replace
from numbers import Real
from pathlib import Path

import kornia.morphology
import torch
import torch.nn.functional as F
from torch import nn

from kornia_tpose.core.check import (
    ShapeError,
    already_checked,
    check_channels_first,
    check_faces,
    check_finite,
    check_floating,
    check_range,
    check_same_device,
    check_shape,
    check_tensor,
    value_checks_enabled,
)
from kornia_tpose.core.display import dataclass_repr, settings_repr
from kornia_tpose.core.precision import HALF_DTYPES, own_precision
from kornia_tpose.geometry.camera_model import Camera, CameraLike, as_camera
from kornia_tpose.render.rasterize import rasterize
from kornia_tpose.texture import _resolution
from kornia_tpose.texture.atlas import UVAtlas, _index_tensor
from kornia_tpose.texture.obj import UVLayout, load_uv_obj
from kornia_tpose.texture.visibility import inside_image, texel_occlusion

__all__ = [
    "MIN_SPAN_SPACINGS",
    "TextureMaps",
    "TextureMapper",
    "extract_texture_maps",
    "texel_points",
]

#: The projected mesh must span at least this many spacings of its screen coordinates'
#: floating-point values (a rounding of at most 2**-16, 1.5e-5, of its size, about a
#: hundred times that of an ordinary view) for the occlusion test to resolve it: a view
#: whose mesh spans less (a tiny weak-perspective scale or focal length in float32) is
#: refused. Seen by a perspective camera, the mesh's size (its bounding-box diagonal,
#: of which the depth tolerance is a fraction) must also span as many spacings of its
#: depths: a mesh farther away is refused.
MIN_SPAN_SPACINGS = _resolution.MIN_SPAN_SPACINGS


@dataclass
class TextureMaps:
    """Texture maps and their visibility, one per image.

    Attributes:
        texture: ``(B, C, R, R)`` the image colour at each texel's projection
            (``A``); zero on texels outside the atlas. Not masked by ``visibility``.
            Differentiable w.r.t. the images, vertices and camera.
        visibility: ``(B, 1, R, R)`` float in ``{0, 1}`` (``V``): 1 where the texel is
            seen in the image. Detached.

    Convention:
        Row 0 of the maps is the top of the texture (``v`` near 1), see
        :func:`kornia_tpose.texture.atlas.uv_to_texel`.
    """

    __repr__ = dataclass_repr

    texture: torch.Tensor
    visibility: torch.Tensor


def texel_points(
    vertices: torch.Tensor, faces: torch.Tensor, texel_faces: torch.Tensor, texel_bary: torch.Tensor
) -> torch.Tensor:
    """3D points of texels: ``P = sum_k bary[k] * vertices[faces[f, k]]``.

    Args:
        vertices: ``(B, N, 3)`` posed vertices.
        faces: ``(F, 3)`` int64 faces.
        texel_faces: ``(M,)`` the face of each texel.
        texel_bary: ``(M, 3)`` the texel's barycentric coordinates on it.

    Returns:
        ``(B, M, 3)``, differentiable w.r.t. ``vertices``.

    Example:
        >>> v = torch.tensor([[[0.0, 0, 0], [1, 0, 0], [0, 1, 0]]])
        >>> texel_points(v, torch.tensor([[0, 1, 2]]), torch.tensor([0]),
        ...              torch.tensor([[0.5, 0.25, 0.25]]))
        tensor([[[0.2500, 0.2500, 0.0000]]])
    """
    batch, num_verts = vertices.shape[0], vertices.shape[1]
    count = texel_faces.shape[0]
    # One sparse product for the whole batch, P = S V with S (M, N) holding each texel's
    # three barycentric weights: much faster than gathering corners, forward and backward.
    rows = torch.arange(count, device=vertices.device).repeat_interleave(3)
    weights = torch.sparse_coo_tensor(
        torch.stack([rows, faces[texel_faces].reshape(-1)]),
        texel_bary.reshape(-1).to(vertices.dtype),
        (count, num_verts),
        check_invariants=False,
    ).coalesce()
    stacked = vertices.permute(1, 0, 2).reshape(num_verts, batch * 3)
    points = torch.sparse.mm(weights, stacked)
    return points.view(count, batch, 3).permute(1, 0, 2).contiguous()


@dataclass(frozen=True)
class _Texels:
    """The atlas's valid texels on a mesh: where the maps are sampled.

    Attributes:
        faces: ``(F, 3)`` int64 faces of the mesh.
        flat: ``(M,)`` the index ``row * R + column`` of each valid texel in the
            flattened ``R x R`` map.
        texel_faces: ``(M,)`` the face of each.
        bary: ``(M, 3)`` its barycentric coordinates on that face, in the atlas's
            precision until :func:`_working_precision` brings them to the computation's.
        resolution: the texture side ``R``.
    """

    faces: torch.Tensor
    flat: torch.Tensor
    texel_faces: torch.Tensor
    bary: torch.Tensor
    resolution: int

    def points(self, vertices: torch.Tensor) -> torch.Tensor:
        """The texels' 3D points ``(B, M, 3)`` on ``vertices (B, N, 3)`` (:func:`texel_points`)."""
        return texel_points(vertices, self.faces, self.texel_faces, self.bary)


@dataclass(frozen=True)
class _View:
    """The checked inputs of one call: ``B`` images of posed meshes seen by ``B`` cameras.

    Attributes:
        images: ``(B, C, H, W)``.
        vertices: ``(B, N, 3)`` posed vertices, the images' dtype.
        camera: the ``B`` cameras, the images' dtype.
        person_mask: ``None`` or ``(B, 1, H, W)``, the mask of the person.
    """

    images: torch.Tensor
    vertices: torch.Tensor
    camera: Camera
    person_mask: torch.Tensor | None = None


@dataclass(frozen=True)
class _VisibilityOptions:
    """The visibility tests' options, checked (see :func:`extract_texture_maps`)."""

    depth_tolerance: float
    min_cos_angle: float | None
    erode: int


def _check_camera(camera: Camera, batch: int, image_size: tuple[int, int], dtype) -> None:
    camera.check_image(image_size, "camera")
    if camera.batch_size != batch:
        raise ShapeError(f"camera: expected a batch of {batch} cameras, got {camera.batch_size}")
    if camera.dtype != dtype:
        raise TypeError(f"camera: expected dtype {dtype} (the vertices'), got {camera.dtype}")


def _facing_cosine(
    camera: Camera, cam_vertices: torch.Tensor, cam_texels: torch.Tensor, texels: _Texels
) -> torch.Tensor:
    """Cosine between each texel's outward face normal and the direction to the camera.

    The line of sight runs along ``+z`` of the camera frame (orthographic) or from the
    camera centre to the texel (perspective).
    """
    corners = texels.faces[texels.texel_faces].reshape(-1)
    tri = cam_vertices[:, corners].reshape(*cam_texels.shape[:2], 3, 3)
    normal = torch.linalg.cross(tri[..., 1, :] - tri[..., 0, :], tri[..., 2, :] - tri[..., 0, :])
    normal = F.normalize(normal, dim=-1)
    if not camera.perspective:
        return -normal[..., 2]
    return -(normal * F.normalize(cam_texels, dim=-1)).sum(-1)


def _sample(images: torch.Tensor, grid: torch.Tensor) -> torch.Tensor:
    """Bilinear samples ``(B, C, M)`` of ``images`` at normalised positions ``(B, M, 2)``."""
    out = F.grid_sample(
        images, grid[:, None], mode="bilinear", padding_mode="zeros", align_corners=False
    )
    return out[:, :, 0]


def _nearest(mask: torch.Tensor, pixels: torch.Tensor) -> torch.Tensor:
    """Values of ``mask (B, H, W)`` at the nearest pixel of each position ``(B, M, 2)``."""
    height, width = mask.shape[-2:]
    x = torch.floor(pixels[..., 0] + 0.5).long().clamp(0, width - 1)
    y = torch.floor(pixels[..., 1] + 0.5).long().clamp(0, height - 1)
    return torch.gather(mask.reshape(mask.shape[0], -1), 1, y * width + x)


def _empty_texture(images: torch.Tensor, resolution: int) -> torch.Tensor:
    """Empty maps ``(0, C, R, R)`` of an empty batch (still on the graph)."""
    channels = images.shape[1]
    return (images[:, :, :1, :1] * 0).expand(0, channels, resolution, resolution)


def _as_float32(view: _View, texels: _Texels) -> tuple[_View, _Texels]:
    """The view and texels of a half-precision call, in float32 (the maps are computed there).

    Barycentric coordinates stored in half precision themselves (a mapper cast with
    ``.half()``) are renormalised, so that every texel lies on its face's plane again.
    """
    bary = texels.bary.float()
    if texels.bary.dtype in HALF_DTYPES:
        bary = bary / bary.sum(-1, keepdim=True)
    view = replace(view, images=view.images.float(), vertices=view.vertices.float(),
                   camera=view.camera.to(dtype=torch.float32))
    return view, replace(texels, bary=bary)


@contextlib.contextmanager
def _working_precision(
    view: _View, texels: _Texels, checked: bool
) -> Iterator[tuple[_View, _Texels, bool]]:
    """The precision a call is computed in, for the maps and the sample path alike.

    Yields ``(view, texels, check_resolved)``: the view and the texels in the
    computation's dtype, and whether the block is to run
    :func:`~kornia_tpose.texture._resolution.check_resolved` (the value checks are on).
    The caller casts its results back to ``view.images.dtype`` (a no-op but for half
    precision).

    * float16 and bfloat16 inputs are computed in float32 (:func:`_as_float32`). They
      passed the value checks in their own precision; in float32 a float16 rotation is
      off by more than float32's tolerance, so the value checks are off in the block.
      The projection is checked in float32, where it is computed (``check_resolved``).
    * Other dtypes are computed in their own, the barycentric coordinates (which come
      in the atlas's precision: rounded to half precision, their rows would no longer
      sum to 1 and the texels would leave their faces' planes) brought to it. When
      ``checked`` (the camera passed its value checks in its own precision and was then
      cast, under ``torch.autocast``, see :func:`_check_inputs`) the value checks are
      off in the block too, as for half-precision inputs.
    """
    check_resolved = value_checks_enabled()
    dtype = view.images.dtype
    half = dtype in HALF_DTYPES
    with already_checked() if half or checked else contextlib.nullcontext():
        if half:
            view, texels = _as_float32(view, texels)
        else:
            texels = replace(texels, bary=texels.bary.to(dtype))
        yield view, texels, check_resolved


def _texture(view: _View, texels: _Texels, points: torch.Tensor) -> torch.Tensor:
    """The texture maps ``A (B, C, R, R)``: the images sampled at the texel ``points``' projections.

    Differentiable w.r.t. the images, the points and the camera; zero on the texels
    outside the atlas.
    """
    images, flat, resolution = view.images, texels.flat, texels.resolution
    batch, channels = images.shape[:2]
    colours = _sample(images, view.camera.project(points))
    # Scattered as (B * C, R * R) rows: index_copy and its backward (a gather) along the
    # last axis of a 2D tensor are several times faster than along that of a 3D one.
    # Written in place into an empty map whose texels outside the atlas are zeroed.
    outside = torch.ones(resolution * resolution, dtype=torch.bool, device=flat.device)
    outside[flat] = False
    texture = images.new_empty(batch * channels, resolution * resolution)
    texture.index_fill_(1, outside.nonzero().squeeze(1), 0.0)
    texture.index_copy_(1, flat, colours.reshape(batch * channels, flat.shape[0]))
    return texture.reshape(batch, channels, resolution, resolution)


def _visibility(
    view: _View,
    texels: _Texels,
    points: torch.Tensor,
    options: _VisibilityOptions,
    check_resolved: bool,
) -> torch.Tensor:
    """The visibility ``V (B, 1, R, R)``: the tests of :func:`extract_texture_maps` (detached).

    ``points`` are the texels' 3D points; ``check_resolved`` runs
    :func:`~kornia_tpose.texture._resolution.check_resolved` on the projection.
    """
    images, vertices, camera, person_mask = (
        view.images, view.vertices, view.camera, view.person_mask)
    faces, min_cos_angle, erode = texels.faces, options.min_cos_angle, options.erode
    batch, _, height, width = images.shape
    image_size = (height, width)
    with torch.no_grad():
        perspective = camera.perspective
        texel_screen = camera.to_screen(points, image_size)
        mesh_screen = camera.to_screen(vertices, image_size)
        # The meshes' bounding boxes (a contiguous N axis reduces several times faster).
        coords = vertices.detach().transpose(1, 2).contiguous()
        diagonal = (coords.amax(-1) - coords.amin(-1)).norm(dim=-1)
        tolerance = options.depth_tolerance * diagonal
        visible = inside_image(texel_screen, image_size)
        if perspective:
            visible &= texel_screen[..., 2] > 0
        if check_resolved:
            _resolution.check_resolved(camera, mesh_screen, diagonal, visible.any(1),
                                       image_size)
        visible &= ~texel_occlusion(
            texel_screen, mesh_screen, faces, tolerance, image_size, perspective, active=visible
        )
        if min_cos_angle is not None:
            cam_vertices = camera.camera_frame(vertices)
            cam_texels = camera.camera_frame(points)
            cosine = _facing_cosine(camera, cam_vertices, cam_texels, texels)
            visible &= cosine >= min_cos_angle
        if erode > 0:
            silhouette = rasterize(mesh_screen, faces, image_size, perspective=perspective).mask
            kernel = torch.ones(2 * erode + 1, 2 * erode + 1, dtype=images.dtype,
                                device=images.device)
            core = kornia.morphology.erosion(silhouette[:, None].to(images.dtype), kernel)[:, 0]
            visible &= _nearest(core, texel_screen) > 0.5
        if person_mask is not None:
            visible &= _nearest(person_mask[:, 0].to(images.dtype), texel_screen) > 0.5
        resolution = texels.resolution
        visibility = images.new_zeros(batch, resolution * resolution)
        visibility.index_copy_(1, texels.flat, visible.to(images.dtype))
    return visibility.reshape(batch, 1, resolution, resolution)


def _extract(
    view: _View, texels: _Texels, options: _VisibilityOptions, checked: bool
) -> TextureMaps:
    """The maps of a checked view, in its working precision (:func:`_working_precision`).

    ``checked`` as for :func:`_working_precision`.
    """
    images, resolution = view.images, texels.resolution
    if images.shape[0] == 0:  # no image: empty maps of the right shape (still on the graph)
        return TextureMaps(_empty_texture(images, resolution),
                           images.new_zeros(0, 1, resolution, resolution))
    with _working_precision(view, texels, checked) as (view, texels, check_resolved):
        points = texels.points(view.vertices)
        texture = _texture(view, texels, points)
        visibility = _visibility(view, texels, points, options, check_resolved)
    return TextureMaps(texture.to(images.dtype), visibility.to(images.dtype))


def _sampled(view: _View, texels: _Texels, checked: bool) -> torch.Tensor:
    """The texture maps alone (see :meth:`TextureMapper.sample`), as :func:`_extract`'s."""
    images = view.images
    if images.shape[0] == 0:
        return _empty_texture(images, texels.resolution)
    with _working_precision(view, texels, checked) as (view, texels, _):
        return _texture(view, texels, texels.points(view.vertices)).to(images.dtype)


def _check_options(depth_tolerance: float, min_cos_angle: float | None, erode: int) -> None:
    if (isinstance(depth_tolerance, bool) or not isinstance(depth_tolerance, Real)
            or not math.isfinite(depth_tolerance) or not depth_tolerance >= 0):
        raise ValueError(
            f"depth_tolerance: expected a float >= 0 (finite), got {depth_tolerance!r}"
        )
    if min_cos_angle is not None and (
        isinstance(min_cos_angle, bool) or not isinstance(min_cos_angle, Real)
        or not -1.0 <= min_cos_angle <= 1.0
    ):
        raise ValueError(
            f"min_cos_angle: expected None or a float in [-1, 1], got {min_cos_angle!r}"
        )
    if not isinstance(erode, int) or isinstance(erode, bool) or erode < 0:
        raise ValueError(f"erode: expected an int >= 0 (pixels), got {erode!r}")


def _present_masks(person_mask: torch.Tensor, present: torch.Tensor | None,
                   batch: int) -> torch.Tensor:
    """The person masks checked, frames without one (``present`` False) all person."""
    if present is not None:
        check_tensor(present, "person_mask_present")
        if present.dtype != torch.bool:
            raise TypeError(f"person_mask_present: expected a bool tensor, got {present.dtype}")
        check_shape(present, ["B"], "person_mask_present", {"B": batch})
        check_same_device({"person_mask": person_mask, "person_mask_present": present})
    if person_mask.dtype != torch.bool:
        counted = person_mask if present is None else person_mask[present]
        check_range(counted, "person_mask" if present is None else
                    "person_mask (of the frames person_mask_present marks)", 0.0, 1.0)
    if present is None:
        return person_mask
    return torch.where(present[:, None, None, None], person_mask,
                       torch.ones((), dtype=person_mask.dtype, device=person_mask.device))


def _check_inputs(
    images: torch.Tensor,
    vertices: torch.Tensor,
    faces: torch.Tensor,
    camera: object,
    person_mask: torch.Tensor | None,
    precision: own_precision,
    own_faces: bool = False,
    person_mask_present: torch.Tensor | None = None,
) -> tuple[_View, bool]:
    """The checked inputs as a :class:`_View`, and ``checked``.

    ``own_faces``: ``faces`` are a :class:`TextureMapper`'s (checked when it was built),
    so vertices too few for them are the vertices' error (another mesh), named so.

    Under ``torch.autocast`` (``precision.active``) the view's images and camera are
    in the vertices' dtype, the camera's values checked in its own precision
    first (a bfloat16 rotation is one only within bfloat16's tolerance); ``checked``
    says that the camera was cast so (and is not to be checked again).
    """
    check_tensor(images, "images")
    if images.ndim != 4:
        raise ShapeError(f"images: expected shape (B, C, H, W), got {tuple(images.shape)}")
    check_channels_first(images, "images")
    check_floating(images, "images")
    images = precision.cast(images)
    dims = check_shape(images, ["B", "C", "H", "W"], "images")
    check_floating(vertices, "vertices", images.dtype)
    check_shape(vertices, ["B", "N", 3], "vertices", dims)
    # Value check: NaN vertices pass the occlusion test for almost every texel.
    check_finite(vertices, "vertices")
    try:
        check_faces(faces, dims["N"], "faces")
    except ValueError:
        if not own_faces:
            raise
        needed = int(faces.amax()) + 1
        raise ValueError(
            f"vertices: expected the mapper's mesh, at least {needed} vertices (its faces "
            f"index up to {needed - 1}), got shape {tuple(vertices.shape)}: vertices of "
            "another mesh?") from None
    if person_mask is not None:
        check_tensor(person_mask, "person_mask")
        if person_mask.ndim == 3:  # (B, H, W), as PoseBatch.mask holds it
            check_shape(person_mask, ["B", "H", "W"], "person_mask", dims)
            person_mask = person_mask[:, None]
        else:
            check_shape(person_mask, ["B", 1, "H", "W"], "person_mask", dims)
        person_mask = _present_masks(person_mask, person_mask_present, dims["B"])
    elif person_mask_present is not None:
        raise ValueError("person_mask_present: given without person_mask; pass the masks "
                         "(any values where a frame has none) or neither")
    camera = as_camera(camera)
    cast_camera = precision.active and camera.dtype != images.dtype
    if cast_camera:  # checked in its own precision, not again in the new one
        camera.check_values("camera")
        with already_checked():
            camera = camera.to(dtype=images.dtype)
    _check_camera(camera, dims["B"], (dims["H"], dims["W"]), images.dtype)
    if not cast_camera:
        camera.check_values("camera")
    check_same_device(
        {"images": images, "vertices": vertices, "faces": faces, "camera": camera,
         "person_mask": person_mask}
    )
    return _View(images, vertices, camera, person_mask), cast_camera


def _check_atlas(atlas: object) -> None:
    """Raise ``TypeError`` unless ``atlas`` is a :class:`~kornia_tpose.texture.atlas.UVAtlas`."""
    if not isinstance(atlas, UVAtlas):
        raise TypeError(f"atlas: expected a UVAtlas, got {type(atlas).__name__}")


def extract_texture_maps(
    images: torch.Tensor,
    vertices: torch.Tensor,
    faces: torch.Tensor,
    camera: CameraLike,
    atlas: UVAtlas,
    *,
    depth_tolerance: float = 1e-4,
    min_cos_angle: float | None = None,
    erode: int = 0,
    person_mask: torch.Tensor | None = None,
    person_mask_present: torch.Tensor | None = None,
) -> TextureMaps:
    """Sample each image at the projections of the texels of a posed mesh.

    For every valid texel of ``atlas`` the 3D point is the barycentric
    interpolation of the posed ``vertices``; the camera projects it to pixels, where
    the image is sampled bilinearly (``A``). A texel is visible (``V = 1``) when all
    of these hold:

    * it projects inside the image (``0 <= u <= W - 1``, ``0 <= v <= H - 1``, so that
      no bilinear tap falls in the zero padding) and, for a perspective camera, in
      front of it;
    * its line of sight is free: no face of the mesh covers its projected position
      at a depth nearer than its own by more than ``depth_tolerance * d``, ``d`` the
      diagonal of the posed mesh's bounding box. This is ray casting, evaluated
      exactly at the texel's position (not at pixel centres; see
      :mod:`kornia_tpose.texture.visibility`), so it does not depend on the image
      resolution. On a closed mesh (SMPL, the synthetic body) it hides the texels of
      faces turned away from the camera, whose line of sight crosses the body; for a
      mesh with holes pass ``min_cos_angle=0.0`` so that the inside of the surface,
      seen through a hole, does not count;
    * ``min_cos_angle`` (optional): the cosine between its face's outward normal and
      the direction to the camera is at least this (grazing texels sample the
      background);
    * ``erode`` (optional): its nearest pixel is at least ``erode`` pixels inside the
      mesh's rasterized silhouette (mask eroded with a ``(2 erode + 1)^2`` square);
    * ``person_mask`` (optional): its nearest pixel is inside the mask (``> 0.5``), so
      that texels hidden by other people or objects (paper §3.6) are dropped. A frame
      that has no mask (``person_mask_present`` False there, as
      :class:`~kornia_tpose.training.data.dataset.PoseBatch`'s ``has_mask`` says) is
      not masked: with a mask of zeros it would lose every texel.

    Args:
        images: ``(B, C, H, W)`` floating point: colours in ``[0, 1]`` for the
            texture losses (their weights are set for that range, which
            :class:`~kornia_tpose.training.data.dataset.PoseSample` checks), or any
            other per-pixel quantity to map onto the surface (features, coordinates).
        vertices: ``(B, N, 3)`` posed vertices, same dtype.
        faces: ``(F, 3)`` int64, counter-clockwise seen from outside.
        camera: ``B`` cameras: a
            :class:`~kornia_tpose.geometry.camera.WeakPerspectiveCamera`, a kornia
            ``PinholeCamera`` of the images' size or any
            :class:`~kornia_tpose.geometry.camera_model.Camera`.
        atlas: the :class:`~kornia_tpose.texture.atlas.UVAtlas` of the mesh's UV layout.
        depth_tolerance: depth slack as a fraction of the mesh's bounding-box diagonal
            (the default, 1e-4, is 0.2 mm on a person: it only absorbs rounding, since
            the test is exact at the texel's position).
        min_cos_angle: reject texels facing the camera less than this; ``None`` keeps all.
        erode: silhouette erosion in pixels; ``0`` for none.
        person_mask: optional ``(B, 1, H, W)`` (or ``(B, H, W)``) mask of the person:
            bool, or numbers in ``[0, 1]`` (a soft mask counts where it is ``> 0.5``).
        person_mask_present: optional ``(B,)`` bool, which frames have a person mask
            (the others' masks are not read); ``None``: all that ``person_mask`` holds.

    Returns:
        :class:`TextureMaps` with ``texture (B, C, R, R)`` and ``visibility (B, 1, R, R)``.

    An empty batch (``B = 0``) gives empty maps ``(0, C, R, R)`` and ``(0, 1, R, R)``.

    float16 and bfloat16 inputs are computed in float32 and the maps cast back to
    their dtype (gradients flow to the half-precision inputs): the result is that of
    the same values in float32, rounded. In half precision itself the depths of the
    texels and of their own faces differ by more than the depth tolerance, and about
    a third of the visible texels of a sphere came out hidden.

    Under ``torch.autocast`` the vertices' dtype is the working dtype: the images and
    the camera (a network's float16 or bfloat16 outputs) are cast to it, the maps are
    computed with autocast off, exactly as outside autocast for those cast inputs,
    and come out in the vertices' dtype (float32 vertices from a float32 body: float32
    maps; half-precision vertices: computed in float32 as above, in their dtype).
    Gradients flow back through the casts (see :mod:`kornia_tpose.core.precision`).
    Outside autocast the images, vertices and camera must share one dtype.

    Raises:
        ShapeError: on mismatched shapes (batch, atlas vs faces, ...) and on images
            laid out channels-last ``(B, H, W, C)``.
        ValueError: on faces that are not those of the atlas's layout (when it was
            built with them: the same faces in the same order with the same corner
            order, :meth:`~kornia_tpose.texture.atlas.UVAtlas.check_faces`), face
            indices out of range of the vertices, a ``depth_tolerance`` that is not a
            finite number ``>= 0``, a ``min_cos_angle`` out of ``[-1, 1]``, an
            ``erode`` that is not an int ``>= 0``, a ``person_mask_present`` without
            ``person_mask``, or tensors on different devices.
        TypeError: on wrong dtypes (``person_mask_present`` not bool included), camera
            types or an ``atlas`` that is no
            :class:`~kornia_tpose.texture.atlas.UVAtlas`.
        ValueCheckError: on person masks with values outside ``[0, 1]`` (NaN, 0/255),
            non-finite vertices or camera parameters, a non-positive weak-perspective
            scale, a camera rotation that is not one, or a weak-perspective scale or a
            perspective focal length so small (or a mesh so far from a perspective
            camera) that the dtype cannot resolve the projected mesh (fewer than
            :data:`MIN_SPAN_SPACINGS` floating-point spacings across it, or, for a
            perspective camera, its size spanning fewer than as many spacings of its
            depths: with float32 and a body in the middle of the image,
            scales below about 0.005; the visibility would be rounding noise) (value
            checks, see :mod:`kornia_tpose.core.check`).

    An image of no channel (``C = 0``) gives empty texture maps ``(B, 0, R, R)`` and
    the visibility of the mesh.

    Convention:
        Sampling uses ``grid_sample(..., mode="bilinear", padding_mode="zeros",
        align_corners=False)`` on normalised coordinates ``x = (u + 0.5) * 2 / W - 1``:
        pixel centres are at integer OpenCV coordinates ``(u, v)``, so the result
        equals ``cv2.remap(image, u, v, INTER_LINEAR, BORDER_CONSTANT, 0)``. For the
        weak-perspective camera the view direction is ``+z`` of the camera frame;
        face normals are outward for counter-clockwise faces.

    Example:
        >>> import numpy as np
        >>> from kornia_tpose.geometry import WeakPerspectiveCamera
        >>> uv = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
        >>> atlas = UVAtlas.from_arrays(uv, np.array([[0, 1, 2]]), 8)
        >>> verts = torch.tensor([[[-0.5, 0.5, 0.0], [0.5, 0.5, 0.0], [-0.5, -0.5, 0.0]]])
        >>> cam = WeakPerspectiveCamera.from_vector(torch.tensor([[1.0, 0.0, 0.0]]))
        >>> maps = extract_texture_maps(torch.rand(1, 3, 32, 32), verts,
        ...                             torch.tensor([[0, 1, 2]]), cam, atlas)
        >>> maps.texture.shape, int(maps.visibility.sum())
        (torch.Size([1, 3, 8, 8]), 36)
    """
    with own_precision(vertices) as precision:
        view, checked = _check_inputs(images, vertices, faces, camera, person_mask, precision,
                                      person_mask_present=person_mask_present)
        _check_options(depth_tolerance, min_cos_angle, erode)
        _check_atlas(atlas)
        atlas.check_faces(faces)
        flat, texel_faces, texel_bary = atlas.texels()
        device = view.images.device
        texels = _Texels(faces, flat.to(device), texel_faces.to(device),
                         texel_bary.to(device), atlas.resolution)
        options = _VisibilityOptions(float(depth_tolerance), min_cos_angle, erode)
        return _extract(view, texels, options, checked)


class TextureMapper(nn.Module):
    """Texture-map extraction for one mesh topology; see :func:`extract_texture_maps`.

    Holds the faces, the atlas's valid texels (as buffers, so ``.to(device)`` moves
    them) and the visibility options.

    Args:
        faces: ``(F, 3)`` integer (held as int64) faces of the mesh: those of the
            atlas's layout, in its order and corner order (refused otherwise, see
            :meth:`~kornia_tpose.texture.atlas.UVAtlas.check_faces`).
        atlas: the :class:`~kornia_tpose.texture.atlas.UVAtlas` of its UV layout.
        depth_tolerance: see :func:`extract_texture_maps`.
        min_cos_angle: see :func:`extract_texture_maps`.
        erode: see :func:`extract_texture_maps`.

    Raises:
        TypeError: when ``atlas`` is no :class:`~kornia_tpose.texture.atlas.UVAtlas`
            or ``faces`` are not integer indices (float indices are not rounded).
        ShapeError: when ``faces`` is not ``(F, 3)`` or has another face count than
            the atlas's layout.
        ValueError: when ``faces`` are not those of the atlas's layout (when it was
            built with them), ``depth_tolerance`` is not a finite number ``>= 0``,
            ``min_cos_angle`` is not ``None`` or in ``[-1, 1]``, or ``erode`` is not
            an int ``>= 0``.
    """

    def __init__(
        self,
        faces: torch.Tensor,
        atlas: UVAtlas,
        *,
        depth_tolerance: float = 1e-4,
        min_cos_angle: float | None = None,
        erode: int = 0,
    ) -> None:
        super().__init__()
        _check_atlas(atlas)
        # Indices of any integer dtype (the check of UVAtlas.from_arrays): float ones are
        # refused, not truncated to other vertices. A tensor stays on its device.
        if isinstance(faces, torch.Tensor):
            if faces.is_floating_point() or faces.is_complex() or faces.dtype == torch.bool:
                raise TypeError("faces: expected integer indices (an integer dtype), got "
                                f"a tensor of {faces.dtype}")
            faces = faces.to(torch.int64)
        else:
            faces = _index_tensor(faces, "faces")
        atlas.check_faces(faces)
        _check_options(depth_tolerance, min_cos_angle, erode)
        flat, texel_faces, texel_bary = atlas.texels()
        self.register_buffer("faces", faces, persistent=False)
        self.register_buffer("texel_index", flat, persistent=False)
        self.register_buffer("texel_faces", texel_faces, persistent=False)
        self.register_buffer("texel_bary", texel_bary, persistent=False)
        self.resolution = atlas.resolution
        self.depth_tolerance = float(depth_tolerance)
        self.min_cos_angle = min_cos_angle
        self.erode = erode

    def extra_repr(self) -> str:
        """The settings shown by ``print(mapper)``: maps ``R x R``, faces, valid texels."""
        return settings_repr(
            resolution=self.resolution, faces=tuple(self.faces.shape),
            texels=self.texel_index.numel(), depth_tolerance=self.depth_tolerance,
            min_cos_angle=self.min_cos_angle, erode=self.erode,
        )

    @classmethod
    def from_obj(
        cls,
        path: str | Path,
        resolution: int,
        *,
        depth_tolerance: float = 1e-4,
        min_cos_angle: float | None = None,
        erode: int = 0,
    ) -> TextureMapper:
        """A mapper for the mesh and UV layout of an ``.obj`` file (faces from the file).

        Args:
            path: the ``.obj`` file, read by
                :func:`~kornia_tpose.texture.obj.load_uv_obj`.
            resolution: the texture side ``R``, a positive int.
            depth_tolerance: see :func:`extract_texture_maps`.
            min_cos_angle: see :func:`extract_texture_maps`.
            erode: see :func:`extract_texture_maps`.

        Returns:
            The :class:`TextureMapper`, on the CPU.

        Raises:
            OBJFileError: (a ``ValueError``) when the file cannot be read as a UV
                layout (see :func:`~kornia_tpose.texture.obj.load_uv_obj`).
            OSError: when the file cannot be read.
            ValueError: on a ``resolution`` that is no positive int and on bad
                options (as :meth:`from_layout`).
        """
        return cls.from_layout(load_uv_obj(path), resolution, depth_tolerance=depth_tolerance,
                               min_cos_angle=min_cos_angle, erode=erode)

    @classmethod
    def from_layout(
        cls,
        layout: UVLayout,
        resolution: int,
        *,
        faces: torch.Tensor | None = None,
        depth_tolerance: float = 1e-4,
        min_cos_angle: float | None = None,
        erode: int = 0,
    ) -> TextureMapper:
        """A mapper for a mesh with the UV layout ``layout``, texture maps ``R x R``.

        The atlas is :meth:`UVAtlas.from_layout
        <kornia_tpose.texture.atlas.UVAtlas.from_layout>`'s.

        Args:
            layout: the :class:`~kornia_tpose.texture.obj.UVLayout` (as
                :func:`~kornia_tpose.texture.obj.load_uv_obj` reads it, or the second
                value of :func:`~kornia_tpose.training.bodies.load_body`).
            resolution: the texture side ``R``, a positive int.
            faces: ``(F, 3)`` int64 faces of the mesh the mapper is used with (a body's
                ``faces``): refused unless they are the layout's, in its order and
                corner order; by default the layout's own.
            depth_tolerance: see :func:`extract_texture_maps`.
            min_cos_angle: see :func:`extract_texture_maps`.
            erode: see :func:`extract_texture_maps`.

        Returns:
            The :class:`TextureMapper`, on the CPU.

        Raises:
            TypeError: on a ``layout`` that is not a ``UVLayout`` and on ``faces``
                that are not integer indices.
            ShapeError: on ``faces`` of another number of faces than the layout.
            ValueError: on ``faces`` that are not the layout's
                (:meth:`~kornia_tpose.texture.atlas.UVAtlas.check_faces`), on a
                ``resolution`` that is no positive int and on bad options.

        Example:
            >>> import numpy as np
            >>> from kornia_tpose.texture.obj import UVLayout
            >>> layout = UVLayout(uv=np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]),
            ...                   uv_faces=np.array([[0, 1, 2]]), faces=np.array([[0, 1, 2]]),
            ...                   vertices=np.zeros((3, 3)))
            >>> mapper = TextureMapper.from_layout(layout, 8, min_cos_angle=0.2)
            >>> mapper.resolution, mapper.faces.tolist()
            (8, [[0, 1, 2]])
            >>> flipped = torch.tensor([[0, 2, 1]])
            >>> TextureMapper.from_layout(layout, 8, faces=flipped)  # doctest: +ELLIPSIS
            Traceback (most recent call last):
                ...
            ValueError: faces: expected ... (the same vertices in the opposite winding)
        """
        atlas = UVAtlas.from_layout(layout, resolution)
        mesh_faces = torch.from_numpy(layout.faces) if faces is None else faces
        return cls(mesh_faces, atlas, depth_tolerance=depth_tolerance,
                   min_cos_angle=min_cos_angle, erode=erode)

    def _texels(self) -> _Texels:
        """The faces and the atlas's valid texels, as held in the buffers."""
        return _Texels(self.faces, self.texel_index, self.texel_faces, self.texel_bary,
                       self.resolution)

    def forward(
        self,
        images: torch.Tensor,
        vertices: torch.Tensor,
        camera: CameraLike,
        person_mask: torch.Tensor | None = None,
        *,
        person_mask_present: torch.Tensor | None = None,
    ) -> TextureMaps:
        """Texture maps of ``images (B, C, H, W)`` for ``vertices (B, N, 3)`` seen by ``camera``.

        See :func:`extract_texture_maps` (``person_mask_present`` too), under
        ``torch.autocast`` too.

        Args:
            images: ``(B, C, H, W)`` floating point.
            vertices: ``(B, N, 3)`` posed vertices of the mapper's mesh, same dtype.
            camera: ``B`` cameras, as for :func:`extract_texture_maps`.
            person_mask: optional ``(B, 1, H, W)`` (or ``(B, H, W)``) person mask, bool
                or in ``[0, 1]``.
            person_mask_present: optional ``(B,)`` bool, which frames have a person mask.

        Returns:
            :class:`TextureMaps` with ``texture (B, C, R, R)`` and
            ``visibility (B, 1, R, R)``.

        Raises:
            ShapeError: on mismatched shapes and on images laid out channels-last.
            TypeError: on wrong dtypes (``person_mask_present`` not bool included) or
                camera types.
            ValueError: on vertices too few for the mapper's faces (another mesh), a
                ``person_mask_present`` without ``person_mask``, or tensors on
                different devices.
            ValueCheckError: on person masks outside ``[0, 1]``, non-finite vertices,
                invalid camera parameters or a projected mesh too small to resolve
                (value checks, as :func:`extract_texture_maps`).
        """
        with own_precision(vertices) as precision:
            view, checked = _check_inputs(images, vertices, self.faces, camera, person_mask,
                                          precision, own_faces=True,
                                          person_mask_present=person_mask_present)
            options = _VisibilityOptions(self.depth_tolerance, self.min_cos_angle, self.erode)
            return _extract(view, self._texels(), options, checked)

    def sample(
        self, images: torch.Tensor, vertices: torch.Tensor, camera: CameraLike
    ) -> torch.Tensor:
        """The texture maps alone: the differentiable half of :meth:`forward`.

        ``images (B, C, H, W)`` sampled at the projections of the texels of
        ``vertices (B, N, 3)``, exactly as :meth:`forward` samples them (texel points
        by barycentric interpolation, the camera's normalised projection, bilinear
        ``grid_sample(align_corners=False)`` with zero padding, zero off the atlas),
        without the visibility test: no rasterization, no occlusion, so it costs a
        fraction of :meth:`forward`. Use it when a visibility computed earlier is
        reused (as :func:`~kornia_tpose.training.fitting.fit.fit_frames` does between its
        visibility refreshes).

        Args:
            images: ``(B, C, H, W)`` floating point.
            vertices: ``(B, N, 3)`` posed vertices, same dtype.
            camera: ``B`` cameras, as for :meth:`forward`.

        Returns:
            ``(B, C, R, R)``, equal to ``forward(images, vertices, camera).texture``;
            differentiable w.r.t. the images, vertices and camera (in the vertices'
            dtype under ``torch.autocast``, as :func:`extract_texture_maps`).

        Raises:
            ShapeError: on mismatched shapes and on images laid out channels-last.
            TypeError: on wrong dtypes or camera types.
            ValueError: on vertices too few for the mapper's faces (another mesh) or
                tensors on different devices.
            ValueCheckError: on non-finite vertices or invalid camera parameters
                (value checks, as :meth:`forward`).

        Example:
            >>> import numpy as np
            >>> from kornia_tpose.geometry import WeakPerspectiveCamera
            >>> uv = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
            >>> faces = torch.tensor([[0, 1, 2]])
            >>> mapper = TextureMapper(faces, UVAtlas.from_arrays(uv, faces.numpy(), 8))
            >>> verts = torch.tensor([[[-0.5, 0.5, 0.0], [0.5, 0.5, 0.0], [-0.5, -0.5, 0.0]]])
            >>> cam = WeakPerspectiveCamera.from_vector(torch.tensor([[1.0, 0.0, 0.0]]))
            >>> images = torch.rand(1, 3, 32, 32)
            >>> torch.equal(mapper.sample(images, verts, cam), mapper(images, verts, cam).texture)
            True
        """
        with own_precision(vertices) as precision:
            view, checked = _check_inputs(images, vertices, self.faces, camera, None, precision,
                                          own_faces=True)
            return _sampled(view, self._texels(), checked)
