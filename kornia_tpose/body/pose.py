"""Explicit pose inputs: axis-angle, rotation matrices or 6D, never guessed from the shape."""

from __future__ import annotations

from typing import Literal

import torch

from kornia_tpose.core.check import check_choice, check_floating, check_shape
from kornia_tpose.geometry.rotations import Rot6dLayout, axis_angle_to_rotmat, rot6d_to_rotmat

__all__ = ["PoseType", "POSE_TYPES", "pose_to_rotmat"]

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
    """
    check_choice(pose_type, POSE_TYPES, "pose_type")
    check_floating(pose, name)
    trailing = _TRAILING[pose_type]
    width = {"axis_angle": 3, "rotmat": 9, "rot6d": 6}[pose_type]
    if pose.dim() == 2 and pose.shape[1] == num_joints * width:
        pose = pose.reshape(pose.shape[0], num_joints, *trailing)
    check_shape(pose, ["B", num_joints, *trailing], f"{name} (pose_type={pose_type!r})")
    if pose_type == "axis_angle":
        return axis_angle_to_rotmat(pose)
    if pose_type == "rot6d":
        return rot6d_to_rotmat(pose, layout=rot6d_layout)
    return pose
