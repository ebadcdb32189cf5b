"""Explicit pose inputs: axis-angle, rotation matrices or 6D, never guessed from the shape."""

from __future__ import annotations

from typing import Literal

import torch

from kornia_tpose.core.check import (
    ShapeError,
    check_choice,
    check_finite,
    check_floating,
    check_rotation,
    check_shape,
)
from kornia_tpose.geometry.rotations import Rot6dLayout, axis_angle_to_rotmat, rot6d_to_rotmat

__all__ = [
    "PoseType",
    "POSE_TYPES",
    "check_model_input",
    "pad_betas",
    "pose_to_rotmat",
    "prepare_body_inputs",
]

PoseType = Literal["axis_angle", "rotmat", "rot6d"]
POSE_TYPES = ("axis_angle", "rotmat", "rot6d")
_TRAILING = {"axis_angle": [3], "rotmat": [3, 3], "rot6d": [6]}


def pose_to_rotmat(
    pose: torch.Tensor,
    pose_type: PoseType,
    num_joints: int,
    name: str = "pose",
    rot6d_layout: Rot6dLayout = "interleaved",
) -> torch.Tensor:
    """Convert a pose of ``num_joints`` rotations to rotation matrices ``(B, J, 3, 3)``.

    Args:
        pose: ``(B, J, 3)`` axis-angle, ``(B, J, 3, 3)`` rotation matrices or
            ``(B, J, 6)`` 6D rotations, as named by ``pose_type``. A flat
            ``(B, J * 3)`` / ``(B, J * 6)`` / ``(B, J * 9)`` tensor is accepted too.
        pose_type: ``"axis_angle"``, ``"rotmat"`` or ``"rot6d"``.
        num_joints: the number of rotations ``J`` expected.
        name: the argument's name in error messages.
        rot6d_layout: the 6D layout (see :mod:`kornia_tpose.geometry.rotations`).

    Raises:
        ValueCheckError: with ``pose_type="rotmat"``, on matrices that are not
            rotations (``R^T R = I`` and ``det R = 1`` within 1e-3; the message gives
            the largest deviation); on non-finite values (value checks, see
            :mod:`kornia_tpose.core.check`).
    """
    check_choice(pose_type, POSE_TYPES, "pose_type")
    check_floating(pose, name)
    trailing = _TRAILING[pose_type]
    width = {"axis_angle": 3, "rotmat": 9, "rot6d": 6}[pose_type]
    if pose.dim() == 2 and pose.shape[1] == num_joints * width:
        pose = pose.reshape(pose.shape[0], num_joints, *trailing)
    check_shape(pose, ["B", num_joints, *trailing], f"{name} (pose_type={pose_type!r})")
    if pose_type == "axis_angle":
        check_finite(pose, f"{name} (pose_type='axis_angle')")
        return axis_angle_to_rotmat(pose)
    if pose_type == "rot6d":
        check_finite(pose, f"{name} (pose_type='rot6d')")
        return rot6d_to_rotmat(pose, layout=rot6d_layout)
    # Value check: a zero or scaled matrix is not a rotation (skinning would shear).
    check_rotation(pose, f"{name} (pose_type='rotmat')")
    return pose


def check_model_input(x: torch.Tensor, name: str, reference: torch.Tensor) -> None:
    """Raise unless ``x`` is floating point with ``reference``'s dtype and device.

    Body models take inputs in their own dtype and on their own device (no silent
    casts); ``reference`` is one of the model's buffers.
    """
    check_floating(x, name)
    if x.dtype != reference.dtype:
        raise TypeError(
            f"{name}: expected dtype {reference.dtype} (the model's; convert the model with "
            f".to(dtype) or the input), got {x.dtype}"
        )
    if x.device != reference.device:
        raise ValueError(
            f"{name}: expected a tensor on {reference.device} (the model's), got one on "
            f"{x.device}"
        )


def prepare_body_inputs(
    reference: torch.Tensor,
    *,
    pose: torch.Tensor,
    betas: torch.Tensor | None,
    transl: torch.Tensor | None,
    pose_type: PoseType,
    rot6d_layout: Rot6dLayout,
    num_joints: int,
    num_betas: int,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
    """Check a body model's forward inputs and bring them to one form.

    Args:
        reference: a buffer of the model (its dtype and device are the inputs').
        pose: the pose in the form named by ``pose_type`` (see :func:`pose_to_rotmat`).
        betas: ``(B, K)`` with ``K <= num_betas``, or ``None`` for the mean shape.
        transl: ``(B, 3)`` or ``None``.
        pose_type: ``"axis_angle"``, ``"rotmat"`` or ``"rot6d"``.
        rot6d_layout: the 6D layout for ``pose_type="rot6d"``.
        num_joints: the model's number of joints ``J``.
        num_betas: the model's number of shape coefficients.

    Returns:
        ``rotmats (B, J, 3, 3)``, ``betas (B, K)`` (``K = num_betas`` zeros when
        ``betas`` is ``None``; not padded otherwise) and ``transl``.
    """
    check_model_input(pose, "pose", reference)
    rotmats = pose_to_rotmat(pose, pose_type, num_joints, "pose", rot6d_layout)
    batch = rotmats.shape[0]
    dims = {"B": batch}
    if betas is None:
        betas = rotmats.new_zeros(batch, num_betas)
    else:
        check_model_input(betas, "betas", reference)
        check_shape(betas, ["B", "K"], "betas", dims)
        if dims["K"] > num_betas:
            raise ShapeError(
                f"betas: expected shape (B={batch}, K<={num_betas}), got {tuple(betas.shape)}"
            )
    if transl is not None:
        check_model_input(transl, "transl", reference)
        check_shape(transl, ["B", 3], "transl", dims)
    return rotmats, betas, transl


def pad_betas(betas: torch.Tensor, num_betas: int) -> torch.Tensor:
    """Zero-pad ``(B, K)`` shape coefficients to ``(B, num_betas)``."""
    missing = num_betas - betas.shape[1]
    if missing <= 0:
        return betas
    return torch.cat([betas, betas.new_zeros(betas.shape[0], missing)], dim=1)
