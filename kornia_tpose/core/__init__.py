"""The argument and value checks shared by every module, and the precision rule.

This package holds the checks (:mod:`~kornia_tpose.core.check`) and the rule that the
geometry runs in its own dtype under ``torch.autocast``
(:mod:`~kornia_tpose.core.precision`); the speed machinery is in
:mod:`kornia_tpose.kernels`.
"""

from kornia_tpose.core.check import (
    ShapeError,
    ValueCheckError,
    check_channels_first,
    check_choice,
    check_finite,
    check_floating,
    check_range,
    check_rotation,
    check_same_device,
    check_shape,
    check_tensor,
    set_value_checks,
    value_checks,
    value_checks_enabled,
)

__all__ = [
    "ShapeError",
    "ValueCheckError",
    "check_channels_first",
    "check_choice",
    "check_finite",
    "check_floating",
    "check_range",
    "check_rotation",
    "check_same_device",
    "check_shape",
    "check_tensor",
    "set_value_checks",
    "value_checks",
    "value_checks_enabled",
]
