"""Render meshes to images: colour (texture map, vertex or face colours), mask, depth, parts."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from numbers import Real

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from kornia_tpose.core.check import (
    ShapeError,
    ValueCheckError,
    check_channels_first,
    check_faces,
    check_finite,
    check_floating,
    check_same_device,
    check_shape,
    check_tensor,
    value_checks_enabled,
)
from kornia_tpose.core.display import dataclass_repr, settings_repr
from kornia_tpose.geometry.camera import check_image_size
from kornia_tpose.geometry.camera_model import Camera, CameraLike
from kornia_tpose.render.fragments import Fragments
from kornia_tpose.render.rasterize import check_mesh_camera, rasterize

__all__ = ["Lighting", "RenderOutput", "render_mesh", "interpolate_face_attributes",
           "MeshRenderer"]


@dataclass
class Lighting:
    """Lambertian shading: ``ambient + diffuse * max(0, n . l)``, multiplying the colour.

    Convention:
        ``direction`` points from the surface **towards** the light, in the camera frame
        (OpenCV: x right, y down, z forward); the default ``(0, 0, -1)`` is a light at
        the camera. ``n`` is the unit outward normal (faces counter-clockwise seen from
        outside): interpolated from area-weighted vertex normals (smooth shading), or
        each face's own normal when ``flat``; surfaces turned away from the light get
        the ambient term only.

    Attributes:
        ambient: the ambient term, a finite number ``>= 0``.
        diffuse: the weight of the directional term, a finite number ``>= 0``.
        direction: ``(3,)`` direction to the light (three finite numbers, not all
            zero), or ``(B, 3)`` one per image (a tensor); normalised internally.
        flat: shade each face with its own normal (faceted) instead of the
            interpolated vertex normals.

    Raises:
        TypeError: on an ambient or diffuse term that is no real number, a direction
            that is neither three numbers nor a real tensor, or a ``flat`` that is no
            bool.
        ValueError: on a negative or non-finite ambient or diffuse term and on a
            direction of three numbers that are all zero or not all finite.
        ShapeError: on a direction tensor that is neither ``(3,)`` nor ``(B, 3)``.
        ValueCheckError: on a direction tensor with a zero or non-finite row (value
            checks, see :mod:`kornia_tpose.core.check`).

    The fields are checked when the lighting is built and again when it is used
    (:func:`render_mesh`), so that a field changed in between is checked too.
    """

    __repr__ = dataclass_repr

    ambient: float = 0.35
    diffuse: float = 0.65
    direction: tuple[float, float, float] | torch.Tensor = (0.0, 0.0, -1.0)
    flat: bool = False

    def __post_init__(self) -> None:
        _check_lighting(self)


def _one_or(batch: int) -> str:
    """The batch sizes a per-image tensor may have: ``"1 or B"``, ``"1"`` when ``B`` is 1."""
    return "1" if batch == 1 else f"1 or {batch}"


def _check_term(value: object, name: str) -> None:
    if isinstance(value, bool) or not isinstance(value, Real):
        raise TypeError(f"{name}: expected a finite number >= 0, got {value!r}")
    if not math.isfinite(value) or value < 0:
        raise ValueError(f"{name}: expected a finite number >= 0, got {value!r}")


def _check_lighting(lighting: object, name: str = "lighting") -> None:
    """Check the fields of a :class:`Lighting` (see its ``Raises``)."""
    if not isinstance(lighting, Lighting):
        raise TypeError(f"{name}: expected a Lighting or None, got {type(lighting).__name__}")
    _check_term(lighting.ambient, f"{name}.ambient")
    _check_term(lighting.diffuse, f"{name}.diffuse")
    if not isinstance(lighting.flat, bool):
        raise TypeError(f"{name}.flat: expected a bool, got {lighting.flat!r}")
    direction, where = lighting.direction, f"{name}.direction"
    if isinstance(direction, np.ndarray):
        direction = torch.from_numpy(direction)
    if isinstance(direction, torch.Tensor):
        if direction.dtype == torch.bool or direction.is_complex():
            raise TypeError(f"{where}: expected a real tensor, got {direction.dtype}")
        check_shape(direction, ["A", 3] if direction.ndim == 2 else [3], where)
        if not value_checks_enabled() or direction.is_meta:
            return  # a meta tensor has no values to check
        check_finite(direction, where)
        zero = (direction == 0).all(-1).reshape(-1)
        if bool(zero.any()):
            raise ValueCheckError(
                f"{where}: expected non-zero directions to the light, got "
                f"{int(zero.sum())} zero direction(s) (the first at index "
                f"{int(zero.nonzero()[0, 0])})"
            )
        return
    if isinstance(direction, (str, bytes)) or not isinstance(direction, Sequence):
        raise TypeError(
            f"{where}: expected three numbers or a (3,) or (B, 3) tensor, got {direction!r}"
        )
    if len(direction) != 3 or not all(
        isinstance(d, Real) and not isinstance(d, bool) for d in direction
    ):
        raise TypeError(
            f"{where}: expected three numbers or a (3,) or (B, 3) tensor, got {direction!r}"
        )
    if not all(math.isfinite(d) for d in direction):
        raise ValueError(f"{where}: expected finite values, got {tuple(direction)!r}")
    if all(d == 0 for d in direction):
        raise ValueError(
            f"{where}: expected a non-zero direction to the light, got {tuple(direction)!r}"
        )


@dataclass
class RenderOutput:
    """What :func:`render_mesh` produces.

    Attributes:
        image: ``(B, C, H, W)`` colours; the background (zeros or the given image) where
            no face covers the pixel.
        mask: ``(B, 1, H, W)`` float, ``1`` where a face covers the pixel centre
            (``fragments.pix_to_face >= 0``), else ``0``.
        depth: ``(B, 1, H, W)`` the rasterizer's depth (camera z, or ``(R X)_z`` for a
            weak-perspective camera) on covered pixels, **0** on the background.
        part_labels: ``(B, H, W)`` int64 part id of the nearest vertex (largest
            barycentric coordinate) of the face at each pixel, ``0`` on the background;
            ``None`` when no vertex labels were given.
        fragments: the rasterizer's output.
    """

    __repr__ = dataclass_repr

    image: torch.Tensor
    mask: torch.Tensor
    depth: torch.Tensor
    part_labels: torch.Tensor | None
    fragments: Fragments


def interpolate_face_attributes(
    fragments: Fragments, face_attributes: torch.Tensor
) -> torch.Tensor:
    """Barycentric interpolation of per-corner attributes at every pixel.

    Args:
        fragments: a rasterization of ``F`` faces.
        face_attributes: ``(B or 1, F, 3, C)`` floating point, the attribute at each
            corner of each face, in the faces' vertex order.

    Returns:
        ``(B, H, W, C)``, zero on the background; differentiable w.r.t. the attributes.

    Raises:
        TypeError: on fragments that are no
            :class:`~kornia_tpose.render.fragments.Fragments` or attributes that are not
            floating point.
        ShapeError: on attributes of another face count than the fragments' (their
            ``num_faces``; for fragments without it, attributes of fewer faces than
            the largest face index the fragments hold) or of another batch.
        ValueError: on attributes on another device than the fragments.

    Example:
        >>> import torch
        >>> from kornia_tpose.render import rasterize
        >>> verts = torch.tensor([[[0.0, 0.0, 1.0], [4.0, 0.0, 1.0], [0.0, 4.0, 1.0]]])
        >>> frags = rasterize(verts, torch.tensor([[0, 1, 2]]), (3, 3))
        >>> colour = torch.eye(3).view(1, 1, 3, 3)  # red, green, blue corners
        >>> interpolate_face_attributes(frags, colour)[0, 0, 2]
        tensor([0.5000, 0.5000, 0.0000])
    """
    if not isinstance(fragments, Fragments):
        raise TypeError(f"fragments: expected a Fragments, got {type(fragments).__name__}")
    check_tensor(face_attributes, "face_attributes")
    check_floating(face_attributes, "face_attributes")
    batch, height, width = fragments.pix_to_face.shape
    dims = check_shape(face_attributes, ["A", "F", 3, "C"], "face_attributes")
    if dims["A"] not in (1, batch):
        raise ValueError(
            f"face_attributes: expected a leading size {_one_or(batch)} (the fragments' "
            f"batch), got {dims['A']}"
        )
    check_same_device({"fragments.pix_to_face": fragments.pix_to_face,
                       "face_attributes": face_attributes})
    if fragments.num_faces is not None:
        if dims["F"] != fragments.num_faces:
            raise ShapeError(
                f"face_attributes: expected shape ({dims['A']}, F={fragments.num_faces}, 3, "
                f"{dims['C']}), one row per face of the rasterization (fragments.num_faces "
                f"= {fragments.num_faces}), got {tuple(face_attributes.shape)}"
            )
    elif fragments.pix_to_face.numel() and not fragments.pix_to_face.is_meta:
        # Fragments built by hand: the face indices must all be rows of the attributes.
        largest = int(fragments.pix_to_face.max())
        if largest >= dims["F"]:
            raise ShapeError(
                f"face_attributes: expected at least {largest + 1} faces (fragments."
                f"pix_to_face holds face index {largest}), got shape "
                f"{tuple(face_attributes.shape)}"
            )
    p2f = fragments.pix_to_face.reshape(batch, height * width)
    covered = p2f >= 0
    index = p2f.clamp(min=0)
    attrs = face_attributes.expand(batch, -1, -1, -1)
    corners = torch.gather(attrs, 1, index[..., None, None].expand(-1, -1, 3, dims["C"]))
    bary = fragments.bary.reshape(batch, height * width, 3).to(face_attributes.dtype)
    values = (bary[..., None] * corners).sum(2) * covered[..., None]
    return values.view(batch, height, width, dims["C"])


def _light_directions(lighting: Lighting, batch: int, like: torch.Tensor) -> torch.Tensor:
    """The unit light directions as ``(1 or B, 3)``, in the dtype and on the device of ``like``."""
    light = torch.as_tensor(lighting.direction, dtype=like.dtype, device=like.device)
    dims = check_shape(light, ["A", 3] if light.ndim == 2 else [3], "lighting.direction")
    if dims.get("A", 1) not in (1, batch):
        raise ValueError(
            f"lighting.direction: expected (3,) or one direction per image "
            f"({_one_or(batch)}, 3), got {tuple(light.shape)}"
        )
    return F.normalize(light, dim=-1).reshape(-1, 3)


def _shading(
    vertices: torch.Tensor, faces: torch.Tensor, camera: Camera, lighting: Lighting, fragments
) -> torch.Tensor:
    points = camera.camera_frame(vertices)
    batch, height, width = fragments.pix_to_face.shape
    light = _light_directions(lighting, batch, points)
    tri = points[:, faces]  # (B, F, 3, 3)
    face_normals = torch.linalg.cross(tri[:, :, 1] - tri[:, :, 0], tri[:, :, 2] - tri[:, :, 0])
    if lighting.flat:
        face_cosine = (F.normalize(face_normals, dim=-1) * light[:, None]).sum(-1).clamp(min=0.0)
        index = fragments.pix_to_face.clamp(min=0).reshape(batch, -1)
        cosine = torch.gather(face_cosine, 1, index).reshape(batch, height, width)
    else:
        vertex_normals = torch.zeros_like(points).index_add_(
            1, faces.reshape(-1), face_normals.repeat_interleave(3, dim=1)
        )
        corner_normals = vertex_normals[:, faces]
        normals = F.normalize(interpolate_face_attributes(fragments, corner_normals), dim=-1)
        cosine = (normals * light[:, None, None]).sum(-1).clamp(min=0.0)
    return (lighting.ambient + lighting.diffuse * cosine)[:, None]


def _check_colours(
    batch: int,
    num_verts: int,
    num_faces: int,
    texture: torch.Tensor | None,
    uv: torch.Tensor | None,
    uv_faces: torch.Tensor | None,
    vertex_colors: torch.Tensor | None,
    face_colors: torch.Tensor | None,
) -> None:
    given = [n for n, v in (("texture", texture), ("vertex_colors", vertex_colors),
                            ("face_colors", face_colors)) if v is not None]
    if len(given) != 1:
        raise ValueError(
            "texture, vertex_colors, face_colors: expected exactly one colour source, "
            f"got {given or 'none'}"
        )
    if texture is not None:
        check_channels_first(texture, "texture")
        check_floating(texture, "texture")
        dims = check_shape(texture, ["T", "C", "R", "S"], "texture")
        if dims["T"] not in (1, batch):
            raise ValueError(f"texture: expected a batch of {_one_or(batch)}, got {dims['T']}")
        if uv is None or uv_faces is None:
            raise ValueError("uv, uv_faces: a texture needs both UV coordinates and UV faces")
        check_floating(uv, "uv")
        check_shape(uv, ["U", 2], "uv")
        check_shape(uv_faces, [num_faces, 3], "uv_faces")
        check_faces(uv_faces, uv.shape[0], "uv_faces")
    if vertex_colors is not None:
        check_floating(vertex_colors, "vertex_colors")
        check_shape(vertex_colors, [batch, num_verts, "C"], "vertex_colors")
    if face_colors is not None:
        check_floating(face_colors, "face_colors")
        check_shape(face_colors, [num_faces, "C"], "face_colors")


def render_mesh(
    vertices: torch.Tensor,
    faces: torch.Tensor,
    camera: CameraLike,
    image_size: tuple[int, int],
    *,
    texture: torch.Tensor | None = None,
    uv: torch.Tensor | None = None,
    uv_faces: torch.Tensor | None = None,
    vertex_colors: torch.Tensor | None = None,
    face_colors: torch.Tensor | None = None,
    vertex_parts: torch.Tensor | None = None,
    lighting: Lighting | None = None,
    background: torch.Tensor | None = None,
) -> RenderOutput:
    """Render meshes seen by cameras: colour image, mask, depth and part labels.

    Rasterizes with :func:`~kornia_tpose.render.rasterize_mesh`'s conventions, then
    colours every covered pixel from exactly one source: a texture map sampled at the
    interpolated UV, per-vertex colours interpolated barycentrically, or flat per-face
    colours. The image is differentiable w.r.t. the colours (texture, vertex or face
    colours), not w.r.t. the vertices.

    Convention:
        UV ``(u, v) in [0, 1]^2`` has its origin at the bottom-left of the texture, ``v``
        up; the texture tensor's row 0 is the top, so the UV point ``(u, v)`` is sampled
        with ``grid_sample(texture, (2u - 1, 1 - 2v), mode="bilinear",
        padding_mode="border", align_corners=False)``: texel (row ``r``, column ``c``)
        has its centre at ``u = (c + 0.5) / R``, ``v = 1 - (r + 0.5) / R``. Depth is 0
        on the background (see :class:`RenderOutput`).

    Args:
        vertices: ``(B, N, 3)`` world vertices, one mesh per camera.
        faces: ``(F, 3)`` ``int64``.
        camera: ``B`` cameras: weak-perspective cameras, a kornia ``PinholeCamera`` of
            the image size or any :class:`~kornia_tpose.geometry.camera_model.Camera`.
        image_size: ``(H, W)``.
        texture: ``(B or 1, C, R, R')`` texture maps (needs ``uv`` and ``uv_faces``).
        uv: ``(T, 2)`` UV coordinates.
        uv_faces: ``(F, 3)`` ``int64`` rows of ``uv`` for each face corner.
        vertex_colors: ``(B, N, C)`` per-vertex colours.
        face_colors: ``(F, C)`` per-face colours.
        vertex_parts: ``(N,)`` int64 part id per vertex (e.g.
            :func:`kornia_tpose.body.parts.part_labels_from_weights`); gives
            ``part_labels``.
        lighting: Lambertian shading; ``None`` (default) renders unshaded colours.
        background: ``(B or 1, C, H, W)`` image behind the mesh; zeros when ``None``.

    Returns:
        :class:`RenderOutput`; an empty batch (``B = 0``) gives empty outputs
        ``(0, C, H, W)``, ``(0, 1, H, W)``, ...

    Raises:
        ShapeError: on mismatched shapes (a batch of vertices other than the cameras'
            included), on a kornia ``PinholeCamera`` whose height and width are not
            ``image_size`` and on a texture or background laid out channels-last.
        TypeError: on a ``lighting`` that is no :class:`Lighting` (and see
            :class:`Lighting` for its fields), on ``vertices``, ``texture``, ``uv``,
            colours or ``background`` that are not floating point, ``vertices`` of
            another dtype than the cameras', ``faces`` or ``uv_faces`` that are not
            ``int64``, floating-point ``vertex_parts`` or a ``camera`` that is no camera.
        ValueError: when not exactly one of ``texture``, ``vertex_colors`` and
            ``face_colors`` is given, a texture comes without ``uv`` or ``uv_faces``,
            ``texture`` or ``background`` has a batch other than 1 or ``B``,
            ``lighting.direction`` has a batch other than 1 or ``B``, a face or UV face
            index is out of range, the tensors are not all on one device, or
            ``image_size`` is not two positive ints.
        ValueCheckError: on non-finite vertices or camera parameters, a
            non-positive weak-perspective scale or a camera rotation that is not one
            (value checks, see :mod:`kornia_tpose.core.check`).

    Example:
        >>> import torch
        >>> from kornia_tpose.geometry import WeakPerspectiveCamera
        >>> verts = torch.tensor([[[-1.0, -1.0, 0.0], [1.0, -1.0, 0.0], [-1.0, 1.0, 0.0]]])
        >>> cam = WeakPerspectiveCamera(torch.tensor([1.0]), torch.zeros(1, 2))
        >>> out = render_mesh(verts, torch.tensor([[0, 1, 2]]), cam, (2, 2),
        ...                   face_colors=torch.tensor([[1.0, 0.5, 0.0]]))
        >>> out.image[0, :, 0, 0], out.mask[0, 0]
        (tensor([1.0000, 0.5000, 0.0000]), tensor([[1., 1.],
                [1., 0.]]))
    """
    camera, image_size = check_mesh_camera(vertices, camera, image_size)
    check_shape(faces, ["F", 3], "faces")
    if lighting is not None:
        _check_lighting(lighting)
    batch, num_verts, num_faces = vertices.shape[0], vertices.shape[1], faces.shape[0]
    _check_colours(batch, num_verts, num_faces, texture, uv, uv_faces, vertex_colors,
                   face_colors)
    check_same_device({"vertices": vertices, "faces": faces, "texture": texture, "uv": uv,
                       "uv_faces": uv_faces, "vertex_colors": vertex_colors,
                       "face_colors": face_colors, "vertex_parts": vertex_parts,
                       "background": background})
    frags = rasterize(camera.to_screen(vertices, image_size), faces, image_size,
                      perspective=camera.perspective)
    height, width = image_size
    covered = (frags.pix_to_face >= 0)[:, None]

    if texture is not None:
        corner_uv = uv[uv_faces][None].to(texture.dtype)  # (1, F, 3, 2)
        pixel_uv = interpolate_face_attributes(frags, corner_uv)
        grid = torch.stack([2 * pixel_uv[..., 0] - 1, 1 - 2 * pixel_uv[..., 1]], -1)
        maps = texture.expand(batch, -1, -1, -1)
        colour = F.grid_sample(maps, grid, mode="bilinear", padding_mode="border",
                               align_corners=False)
    elif vertex_colors is not None:
        colour = interpolate_face_attributes(frags, vertex_colors[:, faces]).permute(0, 3, 1, 2)
    else:
        index = frags.pix_to_face.clamp(min=0)
        colour = face_colors[index].permute(0, 3, 1, 2)
    if lighting is not None:
        colour = colour * _shading(vertices, faces, camera, lighting, frags).to(colour.dtype)
    if background is None:
        background = torch.zeros(1, colour.shape[1], height, width, dtype=colour.dtype,
                                 device=colour.device)
    else:
        check_channels_first(background, "background")
        check_floating(background, "background")
        bdims = check_shape(background, ["A", colour.shape[1], height, width], "background")
        if bdims["A"] not in (1, batch):
            raise ValueError(
                f"background: expected a batch of {_one_or(batch)}, got {bdims['A']}")
    image = torch.where(covered, colour, background.to(colour.dtype))

    labels = None
    if vertex_parts is not None:
        check_shape(vertex_parts, [num_verts], "vertex_parts")
        if vertex_parts.is_floating_point():
            raise TypeError(f"vertex_parts: expected integer part ids, got {vertex_parts.dtype}")
        nearest = frags.bary.argmax(-1, keepdim=True)  # (B, H, W, 1)
        corner_vertex = faces[frags.pix_to_face.clamp(min=0)]  # (B, H, W, 3)
        vertex = torch.gather(corner_vertex, -1, nearest)[..., 0]
        labels = torch.where(covered[:, 0], vertex_parts.long()[vertex], 0)
    depth = torch.where(covered, frags.zbuf[:, None], 0.0)
    return RenderOutput(image=image, mask=covered.to(vertices.dtype), depth=depth,
                        part_labels=labels, fragments=frags)


class MeshRenderer(nn.Module):
    """Module form of :func:`render_mesh`; holds only the image size and the lighting.

    Args:
        image_size: ``(H, W)``, two positive ints.
        lighting: Lambertian shading, or ``None`` for unshaded colours.

    Raises:
        ValueError: on an invalid ``image_size`` (not two positive ints) and on the
            ``lighting`` fields :class:`Lighting` refuses.
        TypeError: on a ``lighting`` that is neither a :class:`Lighting` nor ``None``
            (and see :class:`Lighting` for its fields).
        ShapeError: on a ``lighting.direction`` tensor that is neither ``(3,)`` nor
            ``(B, 3)``.
        ValueCheckError: on a ``lighting.direction`` tensor with a zero or non-finite
            row (value checks).

    Example:
        >>> import torch
        >>> from kornia_tpose.geometry import WeakPerspectiveCamera
        >>> renderer = MeshRenderer((2, 2))
        >>> verts = torch.tensor([[[-1.0, -1.0, 0.0], [1.0, -1.0, 0.0], [-1.0, 1.0, 0.0]]])
        >>> cam = WeakPerspectiveCamera(torch.tensor([1.0]), torch.zeros(1, 2))
        >>> renderer(verts, torch.tensor([[0, 1, 2]]), cam,
        ...          face_colors=torch.ones(1, 3)).mask.sum().item()
        3.0
    """

    def __init__(self, image_size: tuple[int, int], lighting: Lighting | None = None) -> None:
        super().__init__()
        self.image_size = check_image_size(image_size)
        if lighting is not None:
            _check_lighting(lighting)
        self.lighting = lighting

    def extra_repr(self) -> str:
        """The settings shown by ``print(renderer)``."""
        return settings_repr(image_size=self.image_size, lighting=self.lighting)

    def forward(
        self,
        vertices: torch.Tensor,
        faces: torch.Tensor,
        camera: CameraLike,
        *,
        texture: torch.Tensor | None = None,
        uv: torch.Tensor | None = None,
        uv_faces: torch.Tensor | None = None,
        vertex_colors: torch.Tensor | None = None,
        face_colors: torch.Tensor | None = None,
        vertex_parts: torch.Tensor | None = None,
        background: torch.Tensor | None = None,
    ) -> RenderOutput:
        """Render; see :func:`render_mesh` for the arguments and their checks.

        Args:
            vertices: ``(B, N, 3)`` world vertices, one mesh per camera.
            faces: ``(F, 3)`` ``int64``.
            camera: ``B`` cameras (see :func:`render_mesh`).
            texture: ``(B or 1, C, R, R')`` texture maps (needs ``uv`` and ``uv_faces``).
            uv: ``(T, 2)`` UV coordinates.
            uv_faces: ``(F, 3)`` ``int64`` rows of ``uv`` for each face corner.
            vertex_colors: ``(B, N, C)`` per-vertex colours.
            face_colors: ``(F, C)`` per-face colours.
            vertex_parts: ``(N,)`` integer part id per vertex; gives ``part_labels``.
            background: ``(B or 1, C, H, W)`` image behind the mesh; zeros when ``None``.

        Returns:
            :class:`RenderOutput`.

        Raises:
            ShapeError: on mismatched shapes, a camera of another image size or
                batch, or a texture or background laid out channels-last.
            TypeError: on tensors of the wrong dtype or a ``camera`` that is no camera.
            ValueError: on not exactly one colour source, a texture without ``uv`` and
                ``uv_faces``, a batch of texture, background or light directions other
                than 1 or ``B``, indices out of range or tensors on several devices.
            ValueCheckError: on non-finite vertices or invalid camera parameters
                (value checks).
        """
        return render_mesh(
            vertices, faces, camera, self.image_size, texture=texture, uv=uv,
            uv_faces=uv_faces, vertex_colors=vertex_colors, face_colors=face_colors,
            vertex_parts=vertex_parts, lighting=self.lighting, background=background,
        )
