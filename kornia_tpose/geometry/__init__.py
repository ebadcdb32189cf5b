"""Rotations, the weak-perspective camera and rigid transforms."""

from kornia_tpose.geometry.rotations import (
    Rot6dLayout,
    axis_angle_to_rotmat,
    convert_rot6d_layout,
    rot6d_to_rotmat,
    rotmat_to_axis_angle,
    rotmat_to_rot6d,
)

__all__ = [
    "Rot6dLayout",
    "axis_angle_to_rotmat",
    "convert_rot6d_layout",
    "rot6d_to_rotmat",
    "rotmat_to_axis_angle",
    "rotmat_to_rot6d",
]
