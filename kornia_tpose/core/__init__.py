"""Shared argument checks."""

from kornia_tpose.core.check import (
    ShapeError,
    check_choice,
    check_floating,
    check_same_device,
    check_shape,
    check_tensor,
)

__all__ = [
    "ShapeError",
    "check_choice",
    "check_floating",
    "check_same_device",
    "check_shape",
    "check_tensor",
]
