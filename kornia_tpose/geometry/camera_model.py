"""One camera protocol: what the renderer, the texture maps and the losses need of a camera.

The library takes two kinds of camera: its own
:class:`~kornia_tpose.geometry.camera.WeakPerspectiveCamera` (TexturePose's, Eq. 1)
and kornia's perspective ``PinholeCamera``. Rather than asking which one it was
given, every layer asks the camera itself through :class:`Camera`, the protocol
below:

* :meth:`Camera.camera_frame`: points in the camera frame (OpenCV: x right, y down,
  z forward);
* :meth:`Camera.to_screen`: the rasterizer's screen vertices ``(u, v, depth)``, with
  :attr:`Camera.perspective` saying whether the projection is perspective (rays
  through the camera centre) or orthographic (rays along the camera's ``+z``);
* :meth:`Camera.project`: normalised image coordinates (``-1``/``+1`` the image
  edges, the convention of keypoints and of ``grid_sample(align_corners=False)``),
  and :meth:`Camera.project_pixels` the same points in OpenCV pixels;
* :meth:`Camera.check_image`, :meth:`Camera.check_values`, :meth:`Camera.to` and the
  batch size, dtype and device.

:func:`as_camera` turns any supported camera into the protocol: a
``WeakPerspectiveCamera`` is one already, a kornia ``PinholeCamera`` is wrapped in
:class:`PinholeAdapter`, and any other object that implements the protocol is taken
as it is (so a camera model of one's own plugs in without changes to the library).
Anything else is refused with a ``TypeError`` that says what was expected.

Example:
    >>> import torch
    >>> from kornia_tpose.geometry import WeakPerspectiveCamera, as_camera
    >>> weak = WeakPerspectiveCamera(torch.tensor([1.0]), torch.zeros(1, 2))
    >>> pinhole = as_camera(weak.to_pinhole(448.0, (224, 224)))
    >>> pinhole.perspective, pinhole.project(torch.zeros(1, 1, 3))
    (True, tensor([[[0., 0.]]]))
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import torch
from kornia.geometry.camera import PinholeCamera
from kornia.geometry.linalg import transform_points

from kornia_tpose.core.check import (
    ShapeError,
    ValueCheckError,
    check_finite,
    check_floating,
    check_rotation,
    check_shape,
    check_tensor,
    value_checks_enabled,
)
from kornia_tpose.geometry.camera import WeakPerspectiveCamera, check_image_size

__all__ = [
    "Camera",
    "CameraLike",
    "PinholeAdapter",
    "as_camera",
    "check_camera_batch",
    "screen_vertices_for",
]


@runtime_checkable
class Camera(Protocol):
    """What the library needs of a batch of ``B`` cameras.

    Implemented by :class:`~kornia_tpose.geometry.camera.WeakPerspectiveCamera` and by
    :class:`PinholeAdapter` (kornia's ``PinholeCamera``); :func:`as_camera` gives it
    for any supported camera. Points are ``(B, N, 3)`` world points, one set per
    camera, in the camera's dtype and on its device.

    Convention:
        The camera frame is OpenCV's (x right, y down, z forward, the units of the
        points); pixels are OpenCV's (the centre of the top-left pixel is
        ``(0, 0)``); normalised image coordinates have ``-1`` and ``+1`` at the image
        edges, ``u = (x + 1) W / 2 - 0.5`` (see :doc:`/conventions`).
    """

    @property
    def perspective(self) -> bool:
        """Whether the screen projection is perspective.

        ``True``: the line of sight of a point runs through the camera centre (the
        origin of the camera frame), points in front have a positive depth and the
        rasterizer interpolates perspective-correctly. ``False``: orthographic, the
        line of sight runs along ``+z`` of the camera frame.
        """
        ...

    @property
    def batch_size(self) -> int:
        """The number of cameras ``B``."""
        ...

    @property
    def dtype(self) -> torch.dtype:
        """The floating dtype of the parameters (points must have it)."""
        ...

    @property
    def device(self) -> torch.device:
        """The device of the parameters."""
        ...

    def camera_frame(self, points: torch.Tensor) -> torch.Tensor:
        """World points ``(B, N, 3)`` in the camera frame ``(B, N, 3)``.

        Args:
            points: ``(B, N, 3)`` world points, one set per camera, of the cameras'
                dtype and device.

        Returns:
            ``(B, N, 3)`` the points in the camera frame (OpenCV).
        """
        ...

    def to_screen(self, points: torch.Tensor, image_size: Sequence[int]) -> torch.Tensor:
        """Screen vertices ``(B, N, 3) = (u, v, depth)`` for an image ``(H, W)``.

        ``(u, v)`` are OpenCV pixels, the depth the camera-frame z (see
        :attr:`perspective`).

        Args:
            points: ``(B, N, 3)`` world points, one set per camera, of the cameras'
                dtype and device.
            image_size: ``(H, W)`` of the image the pixels are in.

        Returns:
            ``(B, N, 3)`` screen vertices ``(u, v, depth)``.
        """
        ...

    def project(self, points: torch.Tensor) -> torch.Tensor:
        """Normalised image coordinates ``(B, N, 2)``, differentiable.

        Args:
            points: ``(B, N, 3)`` world points, one set per camera, of the cameras'
                dtype and device.

        Returns:
            ``(B, N, 2)`` normalised image coordinates ``(x, y)`` (``-1``/``+1`` the
            image edges).
        """
        ...

    def project_pixels(
        self, points: torch.Tensor, image_size: Sequence[int] | None = None
    ) -> torch.Tensor:
        """OpenCV pixel coordinates ``(B, N, 2)``, differentiable.

        ``image_size`` ``(H, W)`` is the image the pixels are in: a camera that has its
        own (a pinhole camera) checks it against it when given, one that has none (the
        weak-perspective camera) requires it.

        Args:
            points: ``(B, N, 3)`` world points, one set per camera, of the cameras'
                dtype and device.
            image_size: ``(H, W)`` of the image the pixels are in, or ``None``.

        Returns:
            ``(B, N, 2)`` OpenCV pixels ``(u, v)``.
        """
        ...

    def check_image(self, image_size: Sequence[int], name: str = "camera") -> None:
        """Raise unless the cameras see images of size ``(H, W)``.

        Args:
            image_size: ``(H, W)`` in pixels.
            name: the camera argument's name, for the message.

        Raises:
            ValueError: when ``image_size`` is not two positive ints (the library's
                cameras).
            ShapeError: when a camera's own image has another size
                (:class:`PinholeAdapter`).
        """
        ...

    def check_values(self, name: str = "camera") -> None:
        """Value checks of the parameters (finite, positive focal or scale, rotations).

        Skipped when the value checks are off (see :mod:`kornia_tpose.core.check`).

        Args:
            name: the camera argument's name, used in the messages.

        Raises:
            ValueCheckError: naming ``name`` and the parameter (the library's cameras).
        """
        ...

    def to(
        self, device: torch.device | str | None = None, dtype: torch.dtype | None = None
    ) -> Camera:
        """The cameras on ``device`` and/or with floating ``dtype``.

        Args:
            device: the device to move the parameters to; ``None`` keeps theirs.
            dtype: the floating-point dtype to cast them to; ``None`` keeps theirs.

        Returns:
            A new camera of the same kind.
        """
        ...


#: What the public functions take as a camera, a :class:`Camera` or a kornia
#: ``PinholeCamera`` (see :func:`as_camera`).
CameraLike = Camera | PinholeCamera


@dataclass(frozen=True, eq=False)
class PinholeAdapter:
    """A kornia ``PinholeCamera`` seen through the :class:`Camera` protocol.

    Convention:
        kornia's extrinsics are world-to-camera, ``X_cam = R X + T``
        (``camera_frame``). ``to_screen`` gives ``(u, v) = pinhole.project(X)`` read
        as OpenCV pixels (the principal point ``(cx, cy)`` in the same convention)
        and the depth ``X_cam[2]``. ``project`` gives the normalised coordinates of
        those pixels in the camera's own image, ``x = (u + 0.5) * 2 / W - 1`` and
        ``y = (v + 0.5) * 2 / H - 1`` with ``(H, W) = (pinhole.height,
        pinhole.width)`` of each camera: the coordinates keypoints are given in.

    Attributes:
        pinhole: the kornia camera, ``(B, 4, 4)`` floating intrinsics and extrinsics
            of one dtype.

    Raises:
        ShapeError: on intrinsics or extrinsics that are not ``(B, 4, 4)``.
        TypeError: on non-floating or mixed dtypes.

    Example:
        >>> import torch
        >>> from kornia.geometry.camera import PinholeCamera
        >>> k = torch.tensor([[[100.0, 0, 49.5, 0], [0, 100, 49.5, 0], [0, 0, 1, 0],
        ...                    [0, 0, 0, 1]]])
        >>> e = torch.eye(4)[None]
        >>> cam = PinholeAdapter(PinholeCamera(k, e, torch.tensor([100.0]),
        ...                                    torch.tensor([100.0])))
        >>> point = torch.tensor([[[0.5, 0.0, 1.0]]])
        >>> cam.to_screen(point, (100, 100)), cam.project(point)
        (tensor([[[99.5000, 49.5000,  1.0000]]]), tensor([[[1., 0.]]]))
    """

    pinhole: PinholeCamera

    def __post_init__(self) -> None:
        intrinsics = check_tensor(self.pinhole.intrinsics, "camera.intrinsics")
        check_floating(intrinsics, "camera.intrinsics")
        dims = check_shape(intrinsics, ["B", 4, 4], "camera.intrinsics")
        check_floating(self.pinhole.extrinsics, "camera.extrinsics", intrinsics.dtype)
        check_shape(self.pinhole.extrinsics, ["B", 4, 4], "camera.extrinsics", dims)

    @property
    def perspective(self) -> bool:
        """``True``: the screen projection is perspective."""
        return True

    @property
    def batch_size(self) -> int:
        """The number of cameras ``B``."""
        return self.pinhole.batch_size

    @property
    def dtype(self) -> torch.dtype:
        """The dtype of the intrinsics."""
        return self.pinhole.intrinsics.dtype

    @property
    def device(self) -> torch.device:
        """The device of the intrinsics."""
        return self.pinhole.intrinsics.device

    def __len__(self) -> int:
        return self.batch_size

    def _check_points(self, points: torch.Tensor) -> None:
        # The error types of WeakPerspectiveCamera's: ShapeError for the batch,
        # TypeError for the dtype, ValueError for the device.
        check_floating(points, "points")
        check_shape(points, ["B", "N", 3], "points")
        if self.batch_size != points.shape[0]:
            raise ShapeError(
                f"camera: expected a PinholeCamera of batch {points.shape[0]} (one per set "
                f"of points), got batch {self.batch_size}"
            )
        if self.dtype != points.dtype:
            raise TypeError(
                f"camera: expected intrinsics of dtype {points.dtype} (that of the points; "
                f"convert the camera with .to(dtype) or the points), got {self.dtype}"
            )
        if self.device != points.device:
            raise ValueError(
                f"camera: expected intrinsics on {points.device} (the device of the "
                f"points), got {self.device}"
            )

    def camera_frame(self, points: torch.Tensor) -> torch.Tensor:
        """``X_cam = R X + T`` of points ``(B, N, 3)``, the extrinsics applied.

        Args:
            points: ``(B, N, 3)`` world points, one set per camera, of the cameras'
                dtype and device.

        Returns:
            ``(B, N, 3)`` camera-frame points.

        Raises:
            TypeError: when ``points`` is not floating point, or not of the
                intrinsics' dtype.
            ShapeError: when ``points`` is not ``(B, N, 3)`` with ``B`` the number of
                cameras.
            ValueError: when ``points`` is on another device than the intrinsics.
        """
        self._check_points(points)
        return transform_points(self.pinhole.extrinsics, points)

    def to_screen(self, points: torch.Tensor, image_size: Sequence[int]) -> torch.Tensor:
        """``(u, v, depth)``: kornia's pixel projection and the camera-frame z.

        ``image_size`` is checked; the pixels are those of the camera's intrinsics.

        Args:
            points: ``(B, N, 3)`` world points, one set per camera, of the cameras'
                dtype and device.
            image_size: ``(H, W)``, checked to be two positive ints only (not compared
                with the cameras' own sizes; :meth:`check_image` does that).

        Returns:
            ``(B, N, 3)`` screen vertices ``(u, v, depth)``.

        Raises:
            ValueError: when ``image_size`` is not two positive ints, or ``points`` is
                on another device than the intrinsics.
            TypeError: when ``points`` is not floating point, or not of the
                intrinsics' dtype.
            ShapeError: when ``points`` is not ``(B, N, 3)`` with ``B`` the number of
                cameras.
        """
        check_image_size(image_size)
        depth = self.camera_frame(points)[..., 2:]
        return torch.cat([self.pinhole.project(points), depth], dim=-1)

    def project_pixels(
        self, points: torch.Tensor, image_size: Sequence[int] | None = None
    ) -> torch.Tensor:
        """OpenCV pixel coordinates ``(B, N, 2)``: ``pinhole.project(points)``.

        The pixels are those of the cameras' own images (their intrinsics, height and
        width); ``image_size``, when given, is checked against them.

        Args:
            points: ``(B, N, 3)`` world points, one set per camera.
            image_size: ``(H, W)``, optional: the size of every camera's image.

        Returns:
            ``(B, N, 2)`` pixels ``(u, v)``.

        Raises:
            ValueError: on an ``image_size`` that is not two positive ints; when
                ``points`` is on another device than the intrinsics.
            ShapeError: naming ``image_size``, when a camera's height and width are
                not ``image_size``; when ``points`` is not ``(B, N, 3)`` with ``B``
                the number of cameras.
            TypeError: when ``points`` is not floating point, or not of the
                intrinsics' dtype.
        """
        if image_size is not None:
            other = self._other_sizes(image_size)
            if other is not None:
                raise ShapeError(
                    f"image_size: expected the size of the cameras' images (the pixels are "
                    f"theirs), heights {other[0]} and widths {other[1]}, got "
                    f"{tuple(image_size)}"
                )
        self._check_points(points)
        return self.pinhole.project(points)

    def project(self, points: torch.Tensor) -> torch.Tensor:
        """Normalised image coordinates ``(B, N, 2)`` in each camera's own image.

        See the class's ``Convention``; equal to
        :func:`~kornia_tpose.geometry.camera.pixels_to_normalized` of
        :meth:`project_pixels` with the camera's ``(height, width)``.

        Args:
            points: ``(B, N, 3)`` world points, one set per camera, of the cameras'
                dtype and device.

        Returns:
            ``(B, N, 2)`` normalised image coordinates ``(x, y)``.

        Raises:
            TypeError: when ``points`` is not floating point, or not of the
                intrinsics' dtype.
            ShapeError: when ``points`` is not ``(B, N, 3)`` with ``B`` the number of
                cameras.
            ValueError: when ``points`` is on another device than the intrinsics.
        """
        pixels = self.project_pixels(points)
        size = torch.stack([self.pinhole.width, self.pinhole.height], dim=-1)
        half = size.to(device=pixels.device, dtype=pixels.dtype)[:, None, :] / 2
        return (pixels + 0.5) / half - 1

    def check_image(self, image_size: Sequence[int], name: str = "camera") -> None:
        """Raise unless every camera has the height and width of ``image_size``.

        Args:
            image_size: ``(H, W)`` in pixels.
            name: the camera argument's name, used in the message.

        Raises:
            ValueError: when ``image_size`` is not two positive ints.
            ShapeError: naming ``name``, the expected and the cameras' sizes.
        """
        other = self._other_sizes(image_size, f"image_size (for {name})")
        if other is not None:
            height, width = image_size
            raise ShapeError(
                f"{name}: expected a PinholeCamera of height {height} and width {width} "
                f"(the images'), got heights {other[0]} and widths {other[1]}"
            )

    def _other_sizes(
        self, image_size: Sequence[int], name: str = "image_size"
    ) -> tuple[list, list] | None:
        """The cameras' heights and widths when one differs from ``image_size``, else ``None``.

        Raises:
            ValueError: on an ``image_size`` that is not two positive ints.
        """
        height, width = check_image_size(image_size, name)
        heights, widths = self.pinhole.height.tolist(), self.pinhole.width.tolist()
        if any(h != height for h in heights) or any(w != width for w in widths):
            return heights, widths
        return None

    def check_values(self, name: str = "camera") -> None:
        """Value checks: finite intrinsics and extrinsics, positive focals, rotations.

        The focal lengths ``fx, fy`` must be positive and the extrinsics' ``3 x 3``
        block a rotation. Skipped when the value checks are off (see
        :mod:`kornia_tpose.core.check`).

        Args:
            name: the camera argument's name, used in the messages.

        Raises:
            ValueCheckError: naming ``name`` and the parameter.
        """
        if not value_checks_enabled():
            return
        intrinsics, extrinsics = self.pinhole.intrinsics, self.pinhole.extrinsics
        check_finite(intrinsics, f"{name}.intrinsics")
        check_finite(extrinsics, f"{name}.extrinsics")
        focal = torch.stack([intrinsics[:, 0, 0], intrinsics[:, 1, 1]], -1)
        if bool((focal <= 0).any()):
            raise ValueCheckError(
                f"{name}.intrinsics: expected positive focal lengths fx, fy, got "
                f"{focal.tolist()}"
            )
        check_rotation(extrinsics[:, :3, :3], f"{name}.extrinsics[:, :3, :3]")

    def to(
        self, device: torch.device | str | None = None, dtype: torch.dtype | None = None
    ) -> PinholeAdapter:
        """The cameras on ``device`` and/or with floating ``dtype`` (a new kornia camera).

        Args:
            device: the device to move the intrinsics, extrinsics, heights and widths
                to; ``None`` keeps theirs.
            dtype: the floating-point dtype to cast them to; ``None`` keeps theirs.

        Returns:
            A new :class:`PinholeAdapter`.

        Raises:
            TypeError: when ``dtype`` is not a floating-point dtype.
        """
        if dtype is not None and not dtype.is_floating_point:
            raise TypeError(f"dtype: expected a floating-point dtype, got {dtype}")
        p = self.pinhole

        def move(x: torch.Tensor) -> torch.Tensor:
            return x.to(device=device, dtype=dtype)

        return PinholeAdapter(
            PinholeCamera(move(p.intrinsics), move(p.extrinsics), move(p.height), move(p.width))
        )


def as_camera(camera: object, name: str = "camera") -> Camera:
    """Any supported camera as a :class:`Camera`.

    A kornia ``PinholeCamera`` is wrapped in a :class:`PinholeAdapter`; a
    :class:`~kornia_tpose.geometry.camera.WeakPerspectiveCamera`, a
    :class:`PinholeAdapter` or any other object implementing :class:`Camera` comes
    back as it is. This is the one place where the library asks what kind of camera
    it was given.

    Args:
        camera: the camera.
        name: the argument's name, for the error message.

    Raises:
        TypeError: when ``camera`` is none of these.

    Example:
        >>> import torch
        >>> from kornia_tpose.geometry import WeakPerspectiveCamera
        >>> cam = WeakPerspectiveCamera(torch.ones(2), torch.zeros(2, 2))
        >>> as_camera(cam) is cam, as_camera(cam.to_pinhole(500.0, (224, 224))).perspective
        (True, True)
    """
    if isinstance(camera, (WeakPerspectiveCamera, PinholeAdapter)):
        return camera  # the library's own: no structural check (a hundred times faster)
    if isinstance(camera, PinholeCamera):
        return PinholeAdapter(camera)
    if isinstance(camera, Camera):
        return camera
    hint = ""
    if isinstance(camera, torch.Tensor) and camera.ndim == 2 and camera.shape[-1] == 3:
        # the regressors' (and RegressorOutput's) camera vector [s, tx, ty]
        hint = (": a (B, 3) camera vector [s, tx, ty], such as RegressorOutput.camera, "
                "becomes cameras by WeakPerspectiveCamera.from_vector(vector)")
    raise TypeError(
        f"{name}: expected a kornia_tpose.geometry.WeakPerspectiveCamera, a kornia "
        "PinholeCamera or an object implementing kornia_tpose.geometry.Camera, got "
        f"{type(camera).__name__}{'' if not hint else f' of shape {tuple(camera.shape)}'}"
        + hint
    )


def check_camera_batch(camera: Camera, batch: int, of: str, name: str = "camera") -> None:
    """Check that ``camera`` holds one camera per sample of the argument ``of``.

    The layers call it before they hand points to the camera, so that a batch
    mismatch names the arguments the caller passed (``camera`` and, say,
    ``vertices``) rather than the camera's internal ``points``.

    Args:
        camera: a :class:`Camera` (see :func:`as_camera`).
        batch: the batch size of the argument ``of``.
        of: the name of that argument, for the message.
        name: the camera argument's name, for the message.

    Raises:
        ShapeError: when ``camera.batch_size != batch``.

    Example:
        >>> import torch
        >>> from kornia_tpose.geometry import WeakPerspectiveCamera
        >>> cam = WeakPerspectiveCamera(torch.ones(2), torch.zeros(2, 2))
        >>> check_camera_batch(cam, 3, "vertices")  # doctest: +ELLIPSIS
        Traceback (most recent call last):
            ...
        kornia_tpose.core.check.ShapeError: camera: expected one camera per ... of 2 cameras
    """
    if camera.batch_size != batch:
        raise ShapeError(
            f"{name}: expected one camera per sample of {of} ({batch}), got a batch of "
            f"{camera.batch_size} cameras"
        )


def screen_vertices_for(
    vertices: torch.Tensor, camera: CameraLike, image_size: tuple[int, int]
) -> tuple[torch.Tensor, bool]:
    """Screen-space vertices ``(u, v, depth)`` of a mesh seen by a camera.

    ``(as_camera(camera).to_screen(vertices, image_size), as_camera(camera).perspective)``.

    Convention:
        A :class:`~kornia_tpose.geometry.WeakPerspectiveCamera` gives
        :meth:`~kornia_tpose.geometry.WeakPerspectiveCamera.to_screen` (OpenCV pixels,
        depth ``(R X)_z``) and orthographic rasterization. A kornia ``PinholeCamera``
        gives ``(u, v) = pinhole.project(X)`` read as OpenCV pixels (the principal
        point ``(cx, cy)`` in the same convention) and depth the camera-frame z of
        ``extrinsics @ X``; rasterization is then perspective.

    Args:
        vertices: ``(B, N, 3)`` world (body-frame) vertices, one mesh per camera.
        camera: a :class:`Camera` of batch ``B`` or a kornia ``PinholeCamera``.
        image_size: ``(H, W)``.

    Returns:
        ``(screen_vertices (B, N, 3), perspective)``.
    """
    check_floating(vertices, "vertices")
    check_shape(vertices, ["B", "N", 3], "vertices")
    cam = as_camera(camera)
    check_camera_batch(cam, vertices.shape[0], "vertices")
    cam.check_image(image_size, "camera")
    return cam.to_screen(vertices, image_size), cam.perspective
