"""The weak-perspective camera of TexturePose (paper, Eq. 1) and image coordinates.

Convention:
    Points are in the camera frame of OpenCV (x right, y down, z forward, metres)
    once the optional camera rotation ``R`` is applied. The weak-perspective camera
    maps a point ``X`` to **normalised** image coordinates ``x = s * Π(R X) + t``,
    with ``Π(X, Y, Z) = (X, Y)``; ``-1`` is the left (top) image edge and ``+1`` the
    right (bottom) edge. Pixels follow OpenCV: the centre of the top-left pixel is
    ``(u, v) = (0, 0)``, so ``u = (x + 1) * W / 2 - 0.5`` and
    ``v = (y + 1) * H / 2 - 0.5`` (``grid_sample(..., align_corners=False)``).
    SPIN and HMR write ``s * (Π(X) + t)``; their ``t`` is ours divided by ``s``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import torch
from kornia.geometry.camera import PinholeCamera

from kornia_tpose.core.check import (
    ValueCheckError,
    already_checked,
    check_choice,
    check_finite,
    check_floating,
    check_rotation,
    check_same_device,
    check_shape,
    check_tensor,
    is_index,
    value_checks_enabled,
)
from kornia_tpose.core.precision import own_precision

__all__ = [
    "VectorConvention",
    "WeakPerspectiveCamera",
    "weak_perspective_project",
    "pixels_to_normalized",
    "normalized_to_pixels",
    "check_image_size",
    "check_camera_values",
]

#: How a camera vector ``[s, tx, ty]`` reads: ``"paper"`` ``s * X + t``, ``"spin"`` ``s * (X + t)``.
VectorConvention = Literal["paper", "spin"]
_VECTOR_CONVENTIONS = ("paper", "spin")


def check_image_size(image_size: Sequence[int], name: str = "image_size") -> tuple[int, int]:
    """Validate an image size ``(H, W)`` of two positive ints and return it as a tuple.

    Args:
        image_size: ``(H, W)`` in pixels, a sequence of two ints (Python or numpy
            integers; not bools, not a tensor).
        name: the argument's name, used in the message.

    Returns:
        ``(H, W)`` as a tuple of Python ints.

    Raises:
        ValueError: when ``image_size`` is not two positive integers.

    Example:
        >>> check_image_size((224, 320))
        (224, 320)
    """
    if isinstance(image_size, torch.Tensor) or not isinstance(image_size, Sequence):
        raise ValueError(f"{name}: expected a pair of ints (H, W), got {image_size!r}")
    size = tuple(image_size)
    if len(size) != 2 or not all(
        is_index(v) and v > 0 for v in size
    ):
        raise ValueError(f"{name}: expected a pair of positive ints (H, W), got {image_size!r}")
    return int(size[0]), int(size[1])


def check_camera_values(camera: object, name: str = "camera") -> None:
    """Value checks of a camera's parameters (see :mod:`kornia_tpose.core.check`).

    The camera is any camera :func:`~kornia_tpose.geometry.camera_model.as_camera`
    accepts; this is ``as_camera(camera, name).check_values(name)``. A
    :class:`WeakPerspectiveCamera` needs finite positive scales, finite translations
    and rotation matrices; a kornia ``PinholeCamera`` finite intrinsics with positive
    focal lengths and finite extrinsics whose ``3 x 3`` block is a rotation. Skipped
    when the value checks are off.

    Args:
        camera: the camera to check.
        name: the argument's name, used in the messages.

    Raises:
        ValueCheckError: naming ``name`` and the parameter.
        TypeError: when ``camera`` is no supported camera.
    """
    # camera_model builds on this module (image sizes, normalised coordinates), so it is
    # imported here, at call time
    from kornia_tpose.geometry.camera_model import as_camera

    as_camera(camera, name).check_values(name)


def _image_scale(
    image_size: Sequence[int], like: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    height, width = check_image_size(image_size)
    wh = torch.tensor([width, height], dtype=like.dtype, device=like.device)
    return wh, wh / 2


def normalized_to_pixels(xy: torch.Tensor, image_size: Sequence[int]) -> torch.Tensor:
    """Normalised image coordinates ``(..., 2)`` to pixel coordinates ``(..., 2)``.

    Convention:
        ``u = (x + 1) * W / 2 - 0.5``, ``v = (y + 1) * H / 2 - 0.5``: ``x = -1`` is the
        left edge of the image (``u = -0.5``), the centre of the top-left pixel is
        ``(0, 0)`` (OpenCV). This is the convention of
        ``grid_sample(..., align_corners=False)``; kornia's
        ``denormalize_pixel_coordinates`` uses ``align_corners=True``
        (``u = (x + 1) * (W - 1) / 2``, ``-1`` at the first pixel's centre) instead.

    Args:
        xy: normalised coordinates ``(..., 2)`` ordered ``(x, y)``.
        image_size: ``(H, W)`` in pixels.

    Returns:
        Pixel coordinates ``(..., 2)`` ordered ``(u, v)``.

    Example:
        >>> import torch
        >>> normalized_to_pixels(torch.tensor([[-1.0, -1.0], [1.0, 1.0]]), (4, 8))
        tensor([[-0.5000, -0.5000],
                [ 7.5000,  3.5000]])
    """
    check_floating(xy, "xy")
    check_shape(xy, ["*", 2], "xy")
    _, half = _image_scale(image_size, xy)
    return (xy + 1) * half - 0.5


def pixels_to_normalized(uv: torch.Tensor, image_size: Sequence[int]) -> torch.Tensor:
    """Pixel coordinates ``(..., 2)`` to normalised image coordinates ``(..., 2)``.

    The inverse of :func:`normalized_to_pixels`.

    Convention:
        ``x = (u + 0.5) * 2 / W - 1``, ``y = (v + 0.5) * 2 / H - 1``: the centre of the
        top-left pixel ``(0, 0)`` maps to ``(-1 + 1 / W, -1 + 1 / H)``.

    Args:
        uv: pixel coordinates ``(..., 2)`` ordered ``(u, v)`` (OpenCV).
        image_size: ``(H, W)`` in pixels.

    Returns:
        Normalised coordinates ``(..., 2)`` ordered ``(x, y)``.

    Example:
        >>> import torch
        >>> pixels_to_normalized(torch.tensor([[0.0, 0.0]]), (2, 4))
        tensor([[-0.7500, -0.5000]])
    """
    check_floating(uv, "uv")
    check_shape(uv, ["*", 2], "uv")
    _, half = _image_scale(image_size, uv)
    return (uv + 0.5) / half - 1


def _check_camera_args(
    scale: torch.Tensor,
    translation: torch.Tensor,
    rotation: torch.Tensor | None,
    dims: dict[str, int] | None = None,
    rotation_checked: bool = False,
) -> dict[str, int]:
    dims = {} if dims is None else dims
    check_floating(scale, "scale")
    check_shape(scale, ["B"], "scale", dims)
    check_floating(translation, "translation", scale.dtype)
    check_shape(translation, ["B", 2], "translation", dims)
    if rotation is not None:
        check_floating(rotation, "rotation", scale.dtype)
        check_shape(rotation, ["B", 3, 3], "rotation", dims)
    check_same_device({"scale": scale, "translation": translation, "rotation": rotation})
    _check_scale_values(scale, "scale")
    check_finite(translation, "translation")
    if rotation is not None and not rotation_checked:
        check_rotation(rotation, "rotation")
    return dims


def _check_scale_values(scale: torch.Tensor, name: str) -> None:
    """A value check: weak-perspective scales must be finite and positive.

    ``s <= 0`` puts the camera behind the body or collapses the image to one point
    (every texel then "visible", sampling one pixel).
    """
    if not value_checks_enabled() or scale.is_meta:
        return
    check_finite(scale, name)
    bad = ~(scale > 0)
    if bool(bad.any()):
        first = int(bad.nonzero()[0, 0])
        raise ValueCheckError(
            f"{name}: expected positive weak-perspective scales (s > 0), got "
            f"{int(bad.sum())} of {scale.numel()} <= 0 (the first, {float(scale[first])}, "
            f"at index {first})"
        )


def _camera_frame(points: torch.Tensor, rotation: torch.Tensor | None) -> torch.Tensor:
    if rotation is None:
        return points
    return points @ rotation.transpose(-1, -2)


def weak_perspective_project(
    points: torch.Tensor,
    scale: torch.Tensor,
    translation: torch.Tensor,
    rotation: torch.Tensor | None = None,
) -> torch.Tensor:
    """Project points with a weak-perspective camera: ``x = s * Π(R X) + t``.

    Convention:
        The result is in normalised image coordinates (``-1``/``+1`` the image
        edges); ``Π`` drops the camera-frame z (OpenCV frame: x right, y down).
        ``t`` is added after scaling (the paper's Eq. 1); SPIN's ``t`` is ours
        divided by ``s``.

    Args:
        points: 3D points ``(B, N, 3)``.
        scale: ``s``, ``(B,)``.
        translation: ``t``, ``(B, 2)``, in normalised coordinates.
        rotation: optional ``R``, ``(B, 3, 3)``; the identity when ``None``.

    Returns:
        Normalised image coordinates ``(B, N, 2)``, in the points' dtype. Under
        ``torch.autocast`` the camera parameters (a network's float16 or bfloat16
        outputs) are cast to the points' dtype and the projection runs with autocast
        off (see :mod:`kornia_tpose.core.precision`); a rotation is checked in its
        own precision first. Outside autocast all must share one dtype.

    Example:
        >>> import torch
        >>> x = weak_perspective_project(
        ...     torch.tensor([[[0.5, -0.5, 3.0]]]), torch.tensor([2.0]), torch.tensor([[0.1, 0.0]])
        ... )
        >>> x
        tensor([[[ 1.1000, -1.0000]]])
    """
    with own_precision(points) as precision:
        rotation_checked = False
        if precision.active:
            if rotation is not None and rotation.dtype != points.dtype:
                check_floating(rotation, "rotation")
                check_rotation(rotation, "rotation")  # in its own precision
                rotation_checked = True
            scale, translation = precision.cast(scale), precision.cast(translation)
            rotation = precision.cast(rotation)
        dims = _check_camera_args(scale, translation, rotation,
                                  rotation_checked=rotation_checked)
        check_floating(points, "points", scale.dtype)
        check_shape(points, ["B", "N", 3], "points", dims)
        check_same_device({"scale": scale, "points": points})
        if rotation is None:
            return scale[:, None, None] * points[..., :2] + translation[:, None, :]
        # One product: s Π(R X) = X (s R^T)[:, :2 columns].
        matrix = rotation.transpose(1, 2)[..., :2] * scale[:, None, None]
        return torch.bmm(points, matrix).add_(translation[:, None, :])


@dataclass(eq=False)
class WeakPerspectiveCamera:
    """A batch of weak-perspective cameras ``x = s * Π(R X) + t`` (TexturePose, Eq. 1).

    The functional form is :func:`weak_perspective_project`; see its ``Convention``.
    ``camera[i]``, ``camera[a:b]`` and ``camera[mask]`` select cameras along the batch
    (an ``int`` keeps the batch dimension); :meth:`to` moves or casts them. It is a
    :class:`~kornia_tpose.geometry.camera_model.Camera` (orthographic screen
    projection, ``perspective`` is ``False``), usable wherever the library takes a
    camera.

    Attributes:
        scale: ``s``, ``(B,)``, finite and positive.
        translation: ``t``, ``(B, 2)``, in normalised image coordinates, finite.
        rotation: ``R``, ``(B, 3, 3)`` rotation matrices (``R^T R = I``, ``det R = 1``
            within 1e-3), or ``None`` for the identity.

    Raises:
        ValueCheckError: on a non-finite or non-positive scale, a non-finite
            translation or a rotation that is not one (value checks, see
            :mod:`kornia_tpose.core.check`).

    Example:
        >>> import torch
        >>> cam = WeakPerspectiveCamera.from_vector(torch.tensor([[0.9, 0.0, 0.1]]))
        >>> cam.project_pixels(torch.zeros(1, 1, 3), image_size=(224, 224))
        tensor([[[111.5000, 122.7000]]])
    """

    scale: torch.Tensor
    translation: torch.Tensor
    rotation: torch.Tensor | None = None

    def __post_init__(self) -> None:
        _check_camera_args(self.scale, self.translation, self.rotation)

    @property
    def batch_size(self) -> int:
        """The number of cameras ``B``."""
        return self.scale.shape[0]

    def __len__(self) -> int:
        return self.batch_size

    @property
    def device(self) -> torch.device:
        """The device of the parameters."""
        return self.scale.device

    @property
    def dtype(self) -> torch.dtype:
        """The dtype of the parameters."""
        return self.scale.dtype

    def __getitem__(self, index: int | slice | torch.Tensor) -> WeakPerspectiveCamera:
        """Select cameras along the batch; an ``int`` keeps the batch dimension (B = 1)."""
        if isinstance(index, torch.Tensor) and index.dim() == 0 and not (
                index.is_floating_point() or index.is_complex() or index.dtype == torch.bool):
            index = int(index)  # a 0-d integer tensor: as an int
        if not (is_index(index) or isinstance(index, (slice, torch.Tensor))) or (
                isinstance(index, torch.Tensor) and index.dim() != 1):
            raise TypeError(
                "index: expected an int, a slice, or a 1-D tensor of indices or a mask, got "
                + (f"a {index.dim()}-D tensor" if isinstance(index, torch.Tensor) else repr(index))
            )
        if is_index(index):
            index = int(index)  # numpy integers too
            if not -self.batch_size <= index < self.batch_size:
                raise IndexError(
                    f"index: {index} out of range for a batch of {self.batch_size} cameras"
                )
            index = slice(index % self.batch_size, index % self.batch_size + 1)
        rotation = None if self.rotation is None else self.rotation[index]
        return WeakPerspectiveCamera(self.scale[index], self.translation[index], rotation)

    def to(
        self, device: torch.device | str | None = None, dtype: torch.dtype | None = None
    ) -> WeakPerspectiveCamera:
        """Return the cameras on ``device`` and/or with floating ``dtype``.

        Args:
            device: the device to move the parameters to; ``None`` keeps theirs.
            dtype: the floating-point dtype to cast the parameters to; ``None`` keeps
                theirs.

        Returns:
            A new :class:`WeakPerspectiveCamera` (its parameters are checked again).

        Raises:
            TypeError: when ``dtype`` is not a floating-point dtype.
            ValueCheckError: when a cast parameter fails the value checks (a scale
                that overflows float16 to infinity).
        """
        if dtype is not None and not dtype.is_floating_point:
            raise TypeError(f"dtype: expected a floating-point dtype, got {dtype}")

        def move(x: torch.Tensor | None) -> torch.Tensor | None:
            return None if x is None else x.to(device=device, dtype=dtype)

        return WeakPerspectiveCamera(move(self.scale), move(self.translation), move(self.rotation))

    @classmethod
    def from_vector(
        cls,
        cam: torch.Tensor,
        rotation: torch.Tensor | None = None,
        *,
        convention: VectorConvention = "paper",
    ) -> WeakPerspectiveCamera:
        """Build cameras from a camera vector ``(B, 3) = [s, tx, ty]``.

        Convention:
            ``convention="paper"`` (default, what :mod:`kornia_tpose.models` predicts):
            ``tx, ty`` are the paper's ``t``, added after scaling, ``x = s * Π(R X) + t``.
            ``convention="spin"``: the vector of SPIN and HMR checkpoints,
            ``x = s * (Π(R X) + t')``; it converts with ``t = s * t'``.

        Args:
            cam: ``(B, 3)`` floating-point camera vectors ``[s, tx, ty]``, ``s`` finite
                and positive, ``tx, ty`` finite (normalised image coordinates; divided
                by ``s`` with ``convention="spin"``).
            rotation: optional ``(B, 3, 3)`` camera rotations ``R``, of ``cam``'s
                dtype and device; the identity when ``None``.
            convention: ``"paper"`` or ``"spin"``, how ``[s, tx, ty]`` reads.

        Returns:
            The cameras; ``scale`` and (with ``"paper"``) ``translation`` are views
            of ``cam`` (the gradient flows back to it).

        Raises:
            ValueError: when ``convention`` is not ``"paper"`` or ``"spin"``, or
                ``rotation`` is on another device than ``cam``.
            TypeError: when ``cam`` is not a floating-point tensor, or ``rotation``
                not one of ``cam``'s dtype.
            ShapeError: when ``cam`` is not ``(B, 3)`` or ``rotation`` not
                ``(B, 3, 3)``.
            ValueCheckError: on a non-finite or non-positive scale, a non-finite
                translation or a rotation that is not one (value checks).

        Example:
            >>> import torch
            >>> cam = WeakPerspectiveCamera.from_vector(
            ...     torch.tensor([[0.5, 0.2, -0.4]]), convention="spin"
            ... )
            >>> cam.translation
            tensor([[ 0.1000, -0.2000]])
        """
        check_choice(convention, _VECTOR_CONVENTIONS, "convention")
        check_floating(cam, "cam")
        check_shape(cam, ["B", 3], "cam")
        scale, translation = cam[:, 0], cam[:, 1:]
        _check_scale_values(scale, "cam[:, 0] (the scale s)")
        check_finite(translation, "cam[:, 1:] (the translation t)")
        if convention == "spin":
            translation = scale[:, None] * translation
        return cls(scale, translation, rotation)

    def to_vector(self, convention: VectorConvention = "paper") -> torch.Tensor:
        """The camera vector ``(B, 3) = [s, tx, ty]``, the inverse of :meth:`from_vector`.

        With ``convention="spin"`` the translation is divided by the scale, which must
        then be non-zero.

        Args:
            convention: ``"paper"`` (``[s, tx, ty]`` with ``x = s * Π(R X) + t``) or
                ``"spin"`` (``[s, tx / s, ty / s]``, SPIN's and HMR's vector).

        Returns:
            ``(B, 3)`` camera vectors in the cameras' dtype (the rotation is not
            part of it).

        Raises:
            ValueError: when ``convention`` is not ``"paper"`` or ``"spin"``, or a scale
                is zero with ``"spin"`` (only possible with the value checks off).

        Example:
            >>> import torch
            >>> cam = WeakPerspectiveCamera(torch.tensor([0.5]), torch.tensor([[0.1, -0.2]]))
            >>> cam.to_vector("spin")
            tensor([[ 0.5000,  0.2000, -0.4000]])
        """
        check_choice(convention, _VECTOR_CONVENTIONS, "convention")
        translation = self.translation
        if convention == "spin":
            if bool((self.scale == 0).any()):
                raise ValueError("scale: the SPIN camera vector needs non-zero scales")
            translation = translation / self.scale[:, None]
        return torch.cat([self.scale[:, None], translation], dim=-1)

    @property
    def perspective(self) -> bool:
        """``False``: the screen projection is orthographic (rays along ``+z``)."""
        return False

    def camera_frame(self, points: torch.Tensor) -> torch.Tensor:
        """Points ``(B, N, 3)`` in the camera frame: ``R X`` (``X`` when ``R`` is ``None``).

        Convention:
            The OpenCV frame (x right, y down, z forward); the weak-perspective camera
            has no translation along the view axis, so depths are relative to the
            plane ``(R X)_z = 0`` through the world origin.

        Args:
            points: ``(B, N, 3)`` world points, one set per camera, of the cameras'
                dtype (any floating dtype under ``torch.autocast``) and device.

        Returns:
            ``(B, N, 3)`` camera-frame points; ``points`` itself when ``R`` is ``None``.

        Raises:
            TypeError: when ``points`` is not floating point or (outside autocast) not
                of the cameras' dtype.
            ShapeError: when ``points`` is not ``(B, N, 3)`` with ``B`` the number of
                cameras.
            ValueError: when ``points`` is on another device.
        """
        with own_precision(points) as precision:
            camera = self._in_dtype_of(precision)
            camera._check_points(points)
            return _camera_frame(points, camera.rotation)

    def check_image(self, image_size: Sequence[int], name: str = "camera") -> None:
        """Check ``image_size``; a weak-perspective camera sees images of any size.

        Its projection is in normalised image coordinates, which do not depend on the
        image's resolution.

        Args:
            image_size: ``(H, W)`` in pixels.
            name: the camera argument's name, used in the message (which names
                ``image_size`` for ``name``).

        Raises:
            ValueError: when ``image_size`` is not two positive ints.

        Example:
            >>> import torch
            >>> cam = WeakPerspectiveCamera(torch.ones(1), torch.zeros(1, 2))
            >>> cam.check_image((0, 4), "cam")
            Traceback (most recent call last):
            ...
            ValueError: image_size (for cam): expected a pair of positive ints (H, W), got (0, 4)
        """
        check_image_size(image_size, f"image_size (for {name})")

    def check_values(self, name: str = "camera") -> None:
        """Value checks: finite positive scales, finite translations, rotations.

        Skipped when the value checks are off (see :mod:`kornia_tpose.core.check`).

        Args:
            name: the camera argument's name, used in the messages.

        Raises:
            ValueCheckError: naming ``name`` and the parameter (``camera.scale``, ...).
        """
        if not value_checks_enabled():
            return
        _check_scale_values(self.scale, f"{name}.scale")
        check_finite(self.translation, f"{name}.translation")
        if self.rotation is not None:
            check_rotation(self.rotation, f"{name}.rotation")

    def _in_dtype_of(self, precision: own_precision) -> WeakPerspectiveCamera:
        """The cameras in the points' dtype under autocast (``precision.active``).

        They were checked in their own precision when they were made, and are not
        checked again in the new one (a bfloat16 rotation is one only within
        bfloat16's tolerance).
        """
        if not precision.active or precision.dtype == self.dtype:
            return self
        with already_checked():
            return self.to(dtype=precision.dtype)

    def _check_points(self, points: torch.Tensor) -> None:
        check_floating(points, "points", self.dtype)
        check_shape(points, ["B", "N", 3], "points", {"B": self.batch_size})
        check_same_device({"camera": self.scale, "points": points})

    def project(self, points: torch.Tensor) -> torch.Tensor:
        """Project ``points (B, N, 3)`` to normalised image coordinates ``(B, N, 2)``.

        In the points' dtype; under ``torch.autocast`` the cameras are cast to it
        (see :func:`weak_perspective_project`), as in :meth:`camera_frame`,
        :meth:`project_pixels` and :meth:`to_screen`.

        Args:
            points: ``(B, N, 3)`` world points, one set per camera, of the cameras'
                dtype (any floating dtype under ``torch.autocast``) and device.

        Returns:
            ``(B, N, 2)`` normalised image coordinates ``x = s * Π(R X) + t``
            (``-1``/``+1`` the image edges).

        Raises:
            TypeError: when ``points`` is not floating point or (outside autocast) not
                of the cameras' dtype.
            ShapeError: when ``points`` is not ``(B, N, 3)`` with ``B`` the number of
                cameras.
            ValueError: when ``points`` is on another device.
        """
        return weak_perspective_project(points, self.scale, self.translation, self.rotation)

    def project_pixels(
        self, points: torch.Tensor, image_size: Sequence[int] | None = None
    ) -> torch.Tensor:
        """Project ``points (B, N, 3)`` to pixel coordinates ``(B, N, 2)`` (OpenCV centres).

        The :class:`~kornia_tpose.geometry.camera_model.Camera` protocol's signature:
        a weak-perspective camera projects to normalised image coordinates, which are
        pixels only for an image size, so ``image_size`` is required here (a pinhole
        camera has its own).

        Args:
            points: ``(B, N, 3)`` world points, one set per camera.
            image_size: ``(H, W)``; see :func:`normalized_to_pixels`.

        Returns:
            ``(B, N, 2)`` pixels ``(u, v)``.

        Raises:
            ValueError: when ``image_size`` is missing or not two positive ints.
        """
        if image_size is None:
            raise ValueError("image_size: expected the (H, W) of the image the pixels are "
                             "in (a weak-perspective camera projects to normalised "
                             "coordinates, whatever the image size), got None")
        check_image_size(image_size)
        return normalized_to_pixels(self.project(points), image_size)

    def to_screen(self, points: torch.Tensor, image_size: Sequence[int]) -> torch.Tensor:
        """Screen-space vertices for the rasterizer: ``(B, N, 3)`` = ``(u, v, depth)``.

        Convention:
            ``(u, v)`` are OpenCV pixels (as :meth:`project_pixels`); depth is the
            camera-frame z of ``R X`` in the units of ``points`` (metres): larger is
            farther, the camera looks down ``+z``.

        Args:
            points: ``(B, N, 3)`` world points, one set per camera, of the cameras'
                dtype (any floating dtype under ``torch.autocast``) and device.
            image_size: ``(H, W)`` of the image the pixels are in.

        Returns:
            ``(B, N, 3)`` screen vertices ``(u, v, depth)`` in the points' dtype.

        Raises:
            TypeError: when ``points`` is not floating point or (outside autocast) not
                of the cameras' dtype.
            ShapeError: when ``points`` is not ``(B, N, 3)`` with ``B`` the number of
                cameras.
            ValueError: when ``points`` is on another device, or ``image_size`` is not
                two positive ints.
        """
        with own_precision(points) as precision:
            return self._in_dtype_of(precision)._to_screen(points, image_size)

    def _to_screen(self, points: torch.Tensor, image_size: Sequence[int]) -> torch.Tensor:
        """:meth:`to_screen` of points in the cameras' dtype."""
        self._check_points(points)
        # One affine map of X: u = (s x + t_x + 1) W / 2 - 0.5, v likewise, depth = z,
        # with (x, y, z) = R X.
        _, half = _image_scale(image_size, points)
        ones = self.scale.new_ones(self.batch_size, 1)
        gain = torch.cat([self.scale[:, None] * half, ones], dim=1)  # (B, 3)
        offset = torch.cat([(self.translation + 1) * half - 0.5, ones - 1], dim=1)
        if self.rotation is None:
            return points * gain[:, None, :] + offset[:, None, :]
        matrix = self.rotation.transpose(1, 2) * gain[:, None, :]  # R^T diag(gain)
        return torch.bmm(points, matrix).add_(offset[:, None, :])

    def to_pinhole(
        self, focal_length: float | torch.Tensor, image_size: Sequence[int]
    ) -> PinholeCamera:
        """The perspective camera that this weak-perspective camera approximates.

        Convention:
            For a focal length ``f`` (pixels, horizontal) and an image ``(H, W)``, the
            pinhole camera has ``fx = f``, ``fy = f * H / W`` (``fy = f`` for square
            images), its principal point at the image centre in OpenCV pixels
            (``cx = W / 2 - 0.5``, ``cy = H / 2 - 0.5``), the rotation ``R`` and the
            translation ``T = (tx / s, ty / s, 2 f / (s W))``. A point ``X`` whose
            camera-frame depth ``(R X)_z`` is small against ``T_z`` projects to the
            same pixel under both cameras; they agree exactly on the plane
            ``(R X)_z = 0``. (SPIN's ``t`` is ours divided by ``s``, so its
            translation reads ``(tx', ty', 2 f / (s S))``.)

        Args:
            focal_length: ``f`` in pixels, a float or a ``(B,)`` tensor.
            image_size: ``(H, W)`` in pixels.

        Returns:
            A kornia ``PinholeCamera`` with world-to-camera extrinsics ``[R | T]``.

        Raises:
            ValueError: when ``image_size`` is not two positive ints, a focal length is
                not finite and positive, a scale is not positive, or a ``focal_length``
                tensor is on another device than the cameras.
            TypeError: when ``focal_length`` is neither an ``int`` or ``float`` (not a
                bool) nor a floating-point tensor.
            ShapeError: when a ``focal_length`` tensor is not ``(B,)``.
        """
        height, width = check_image_size(image_size)
        if isinstance(focal_length, torch.Tensor):
            check_floating(focal_length, "focal_length")
            check_shape(focal_length, ["B"], "focal_length", {"B": self.batch_size})
            check_same_device({"camera": self.scale, "focal_length": focal_length})
            f = focal_length.to(self.dtype)
        else:
            if not isinstance(focal_length, (int, float)) or isinstance(focal_length, bool):
                raise TypeError(
                    f"focal_length: expected a float or a (B,) tensor, got {focal_length!r}"
                )
            f = torch.full_like(self.scale, float(focal_length))
        if not bool(torch.isfinite(f).all()) or bool((f <= 0).any()):
            raise ValueError(
                f"focal_length: expected finite positive values, got {f.tolist()}"
            )
        if bool((self.scale <= 0).any()):
            raise ValueError("scale: to_pinhole needs positive scales (a camera in front)")
        batch, kw = self.batch_size, {"dtype": self.dtype, "device": self.device}
        intrinsics = torch.eye(4, **kw).repeat(batch, 1, 1)
        intrinsics[:, 0, 0] = f
        intrinsics[:, 1, 1] = f * height / width
        intrinsics[:, 0, 2] = width / 2 - 0.5
        intrinsics[:, 1, 2] = height / 2 - 0.5
        extrinsics = torch.eye(4, **kw).repeat(batch, 1, 1)
        if self.rotation is not None:
            extrinsics[:, :3, :3] = self.rotation
        extrinsics[:, :2, 3] = self.translation / self.scale[:, None]
        extrinsics[:, 2, 3] = 2 * f / (self.scale * width)
        size = torch.ones(batch, **kw)
        return PinholeCamera(intrinsics, extrinsics, size * height, size * width)

    @classmethod
    def from_pinhole(
        cls, pinhole: PinholeCamera, depth: torch.Tensor | None = None
    ) -> WeakPerspectiveCamera:
        """The weak-perspective approximation of a perspective camera at a depth.

        A point ``X`` with camera-frame coordinates ``P = R X + T`` projects to
        ``u = fx * P_x / P_z + cx``; replacing ``P_z`` by a fixed ``depth`` (the
        body's depth) makes the projection affine, which is the weak-perspective
        camera with ``s = 2 fx / (W * depth)``, ``t_x = s T_x + 2 (cx + 0.5) / W - 1``,
        ``t_y = s T_y + 2 (cy + 0.5) / H - 1`` and rotation ``R``. The inverse of
        :meth:`to_pinhole` (with ``depth = T_z``).

        Args:
            pinhole: a kornia ``PinholeCamera`` with ``fy / fx = H / W`` (isotropic in
                normalised coordinates, which every square-pixel square image is).
            depth: ``(B,)`` camera-frame depth at which the two cameras agree; by
                default ``T_z``, the depth of the world origin (the body's root for a
                body centred at the origin).

        Raises:
            ValueError: when ``fy / fx != H / W`` or a depth is not positive.
        """
        intrinsics = check_tensor(pinhole.intrinsics, "pinhole.intrinsics")
        check_floating(intrinsics, "pinhole.intrinsics")
        batch = pinhole.batch_size
        fx, fy, cx, cy = pinhole.fx, pinhole.fy, pinhole.cx, pinhole.cy
        height, width = pinhole.height.to(fx.dtype), pinhole.width.to(fx.dtype)
        tol = 1e3 * torch.finfo(fx.dtype).eps
        if not torch.allclose(fy * width, fx * height, rtol=tol, atol=0):
            raise ValueError(
                "pinhole: expected fy / fx == H / W (isotropic in normalised coordinates), "
                f"got fx={fx.tolist()}, fy={fy.tolist()}, H={height.tolist()}, W={width.tolist()}"
            )
        translation = pinhole.translation_vector[..., 0]
        if depth is None:
            depth = translation[:, 2]
            name = "pinhole.tz"
        else:
            check_floating(depth, "depth")
            check_shape(depth, ["B"], "depth", {"B": batch})
            check_same_device({"pinhole": fx, "depth": depth})
            depth = depth.to(fx.dtype)
            name = "depth"
        if not bool(torch.isfinite(depth).all()) or bool((depth <= 0).any()):
            raise ValueError(f"{name}: expected finite positive depths, got {depth.tolist()}")
        scale = 2 * fx / (width * depth)
        offset = torch.stack([2 * (cx + 0.5) / width - 1, 2 * (cy + 0.5) / height - 1], -1)
        shift = scale[:, None] * translation[:, :2] + offset
        return cls(scale, shift, pinhole.rotation_matrix.clone())
