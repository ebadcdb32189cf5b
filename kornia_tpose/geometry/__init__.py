"""Rotations, the weak-perspective camera, the camera protocol and rigid transforms."""

from kornia_tpose.geometry.camera import (
    VectorConvention,
    WeakPerspectiveCamera,
    check_image_size,
    normalized_to_pixels,
    pixels_to_normalized,
    weak_perspective_project,
)
from kornia_tpose.geometry.camera_model import (
    Camera,
    CameraLike,
    PinholeAdapter,
    as_camera,
    check_camera_batch,
    screen_vertices_for,
)
from kornia_tpose.geometry.rotations import (
    Rot6dLayout,
    axis_angle_to_rotmat,
    convert_rot6d_layout,
    rot6d_to_rotmat,
    rotmat_to_axis_angle,
    rotmat_to_rot6d,
)
from kornia_tpose.geometry.transforms import (
    invert_extrinsics,
    relative_extrinsics,
    to_view,
    transform_points,
)

__all__ = [
    "Camera",
    "CameraLike",
    "PinholeAdapter",
    "Rot6dLayout",
    "VectorConvention",
    "WeakPerspectiveCamera",
    "as_camera",
    "axis_angle_to_rotmat",
    "check_camera_batch",
    "check_image_size",
    "convert_rot6d_layout",
    "invert_extrinsics",
    "normalized_to_pixels",
    "pixels_to_normalized",
    "relative_extrinsics",
    "rot6d_to_rotmat",
    "rotmat_to_axis_angle",
    "rotmat_to_rot6d",
    "screen_vertices_for",
    "to_view",
    "transform_points",
    "weak_perspective_project",
]
