"""Rigid transforms between calibrated views (multi-view with known extrinsics).

Convention:
    Extrinsics are **world-to-camera**: a world point ``X_w`` has camera-frame
    coordinates ``X_c = R X_w + t`` (OpenCV's ``rvec``/``tvec`` and kornia's
    ``PinholeCamera.extrinsics``), with ``R (B, 3, 3)`` acting on column vectors and
    ``t (B, 3)`` in metres. Points are stored as rows ``(B, N, 3)``.
"""

from __future__ import annotations

import torch
from kornia.geometry.linalg import (
    compose_transformations,
    inverse_transformation,
)
from kornia.geometry.linalg import transform_points as kornia_transform_points

from kornia_tpose.core.check import check_floating, check_same_device, check_shape

__all__ = [
    "transform_points",
    "invert_extrinsics",
    "relative_extrinsics",
    "to_view",
]


def _check_rigid(
    rotation: torch.Tensor,
    translation: torch.Tensor,
    names: tuple[str, str],
    dims: dict[str, int],
    dtype: torch.dtype | None = None,
) -> None:
    check_floating(rotation, names[0], dtype)
    check_shape(rotation, ["B", 3, 3], names[0], dims)
    check_floating(translation, names[1], rotation.dtype)
    check_shape(translation, ["B", 3], names[1], dims)
    check_same_device({names[0]: rotation, names[1]: translation})


def _matrix(rotation: torch.Tensor, translation: torch.Tensor) -> torch.Tensor:
    """The ``4 x 4`` matrices ``[R | t; 0 0 0 1]``, ``(B, 4, 4)`` (kornia's form)."""
    matrix = torch.zeros(rotation.shape[0], 4, 4, dtype=rotation.dtype, device=rotation.device)
    matrix[:, :3, :3] = rotation
    matrix[:, :3, 3] = translation
    matrix[:, 3, 3] = 1
    return matrix


def _split(matrix: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """``(R (B, 3, 3), t (B, 3))`` of ``4 x 4`` matrices."""
    return matrix[:, :3, :3], matrix[:, :3, 3]


def transform_points(
    points: torch.Tensor, rotation: torch.Tensor, translation: torch.Tensor
) -> torch.Tensor:
    """Apply the rigid transform ``X' = R X + t`` to ``points (B, N, 3)``.

    Builds the ``4 x 4`` matrix ``[R | t]`` and applies it with kornia's
    ``transform_points``.

    Args:
        points: ``(B, N, 3)``.
        rotation: ``R``, ``(B, 3, 3)``.
        translation: ``t``, ``(B, 3)``.

    Returns:
        The transformed points ``(B, N, 3)``.

    Example:
        >>> import torch
        >>> p = torch.tensor([[[1.0, 0.0, 0.0]]])
        >>> transform_points(p, torch.eye(3)[None], torch.tensor([[0.0, 0.0, 2.0]]))
        tensor([[[1., 0., 2.]]])
    """
    dims: dict[str, int] = {}
    _check_rigid(rotation, translation, ("rotation", "translation"), dims)
    check_floating(points, "points", rotation.dtype)
    check_shape(points, ["B", "N", 3], "points", dims)
    check_same_device({"rotation": rotation, "points": points})
    return kornia_transform_points(_matrix(rotation, translation), points)


def invert_extrinsics(
    rotation: torch.Tensor, translation: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Invert a rigid transform: ``(R, t) -> (R^T, -R^T t)``.

    Turns world-to-camera extrinsics into camera-to-world ones (and back). The
    ``(R, t)`` form of kornia's ``inverse_transformation``, which computes it.

    Args:
        rotation: ``R``, ``(B, 3, 3)``, orthonormal.
        translation: ``t``, ``(B, 3)``.

    Returns:
        ``(R^T, -R^T t)``, shapes ``(B, 3, 3)`` and ``(B, 3)``.
    """
    _check_rigid(rotation, translation, ("rotation", "translation"), {})
    return _split(inverse_transformation(_matrix(rotation, translation)))


def relative_extrinsics(
    rotation_src: torch.Tensor,
    translation_src: torch.Tensor,
    rotation_dst: torch.Tensor,
    translation_dst: torch.Tensor,
) -> tuple[torch.Tensor, torch.Tensor]:
    """The transform from camera ``src``'s frame to camera ``dst``'s frame.

    Convention:
        With world-to-camera extrinsics ``X_src = R_src X_w + t_src`` and
        ``X_dst = R_dst X_w + t_dst``, the result ``(R, t)`` satisfies
        ``X_dst = R X_src + t``: ``R = R_dst R_src^T`` and ``t = t_dst - R t_src``,
        the ``(R, t)`` form of kornia's
        ``compose_transformations(E_dst, inverse_transformation(E_src))``, which
        computes it.

    Args:
        rotation_src: ``R_src``, ``(B, 3, 3)``.
        translation_src: ``t_src``, ``(B, 3)``.
        rotation_dst: ``R_dst``, ``(B, 3, 3)``.
        translation_dst: ``t_dst``, ``(B, 3)``.

    Returns:
        ``(R, t)``, shapes ``(B, 3, 3)`` and ``(B, 3)``.
    """
    dims: dict[str, int] = {}
    _check_rigid(rotation_src, translation_src, ("rotation_src", "translation_src"), dims)
    _check_rigid(
        rotation_dst,
        translation_dst,
        ("rotation_dst", "translation_dst"),
        dims,
        rotation_src.dtype,
    )
    check_same_device({"rotation_src": rotation_src, "rotation_dst": rotation_dst})
    source_to_world = inverse_transformation(_matrix(rotation_src, translation_src))
    return _split(compose_transformations(_matrix(rotation_dst, translation_dst),
                                          source_to_world))


def to_view(
    points: torch.Tensor,
    rotation_src: torch.Tensor,
    translation_src: torch.Tensor,
    rotation_dst: torch.Tensor,
    translation_dst: torch.Tensor,
) -> torch.Tensor:
    """Move points (a mesh) from camera ``src``'s frame into camera ``dst``'s frame.

    For multi-view training with known extrinsics: a mesh predicted in one view's
    camera frame, moved into another calibrated view, can be projected and textured
    there. See :func:`relative_extrinsics` for the convention.

    Args:
        points: ``(B, N, 3)`` in camera ``src``'s frame.
        rotation_src: world-to-camera ``R_src``, ``(B, 3, 3)``.
        translation_src: world-to-camera ``t_src``, ``(B, 3)``.
        rotation_dst: world-to-camera ``R_dst``, ``(B, 3, 3)``.
        translation_dst: world-to-camera ``t_dst``, ``(B, 3)``.

    Returns:
        The points in camera ``dst``'s frame, ``(B, N, 3)``.

    Example:
        >>> import torch
        >>> eye = torch.eye(3)[None]
        >>> p = torch.zeros(1, 1, 3)
        >>> to_view(p, eye, torch.tensor([[0.0, 0.0, 3.0]]), eye, torch.tensor([[1.0, 0.0, 3.0]]))
        tensor([[[1., 0., 0.]]])
    """
    rotation, translation = relative_extrinsics(
        rotation_src, translation_src, rotation_dst, translation_dst
    )
    return transform_points(points, rotation, translation)
