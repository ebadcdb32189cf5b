"""The argument and value checks shared by every module, and two shared rules.

This package holds the checks (:mod:`~kornia_tpose.core.check`), the rule that the
geometry runs in its own dtype under ``torch.autocast``
(:mod:`~kornia_tpose.core.precision`) and the rule that a file is written whole or not
at all (:mod:`~kornia_tpose.core.files`); the speed machinery is in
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
