"""The value checks and their switch (kornia_tpose.core.check, issue 14)."""

import math
import os
import subprocess
import sys

import numpy as np
import pytest
import torch

from kornia_tpose.core import check
from kornia_tpose.core.check import (
    ShapeError,
    ValueCheckError,
    check_channels_first,
    check_finite,
    check_range,
    check_rotation,
    check_shape,
    set_value_checks,
    value_checks,
    value_checks_enabled,
)

NAN = torch.tensor([0.0, math.nan])
ZERO_ROTATION = torch.zeros(3, 3)


def _value_failures():
    failures = 0
    for call in (lambda: check_finite(NAN, "x"), lambda: check_range(NAN, "x", 0, 1),
                 lambda: check_rotation(ZERO_ROTATION, "R")):
        try:
            call()
        except ValueCheckError:
            failures += 1
    return failures


def test_on_by_default_and_error_types():
    assert value_checks_enabled()
    assert _value_failures() == 3
    assert issubclass(ValueCheckError, ValueError) and issubclass(ShapeError, ValueError)


def test_switch_and_context_manager_restore_the_setting():
    try:
        set_value_checks(False)
        assert not value_checks_enabled() and _value_failures() == 0
        with value_checks(True):
            assert _value_failures() == 3
        assert _value_failures() == 0
    finally:
        set_value_checks(True)
    with pytest.raises(RuntimeError), value_checks(False):
        raise RuntimeError("boom")
    assert value_checks_enabled()  # restored after an exception
    with pytest.raises(TypeError, match="enabled: expected a bool"):
        set_value_checks("no")


def test_shape_checks_stay_on_without_value_checks():
    with value_checks(False):
        with pytest.raises(ShapeError):
            check_shape(torch.zeros(2, 3), ["B", 4], "x")
        with pytest.raises(ShapeError, match="channels-last"):
            check_channels_first(torch.zeros(1, 32, 32, 3), "images")


@pytest.mark.parametrize("value, enabled", [("0", False), ("false", False), ("off", False),
                                            ("no", False), ("1", True), ("", True)])
def test_environment_variable(value, enabled):
    code = ("from kornia_tpose.core.check import value_checks_enabled; "
            "print(value_checks_enabled())")
    env = dict(os.environ, KORNIA_TPOSE_VALUE_CHECKS=value)
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         check=True)
    assert out.stdout.strip() == str(enabled)


def test_module_doc_documents_the_switch():
    for words in ("set_value_checks(False)", "value_checks(False)", "KORNIA_TPOSE_VALUE_CHECKS=0"):
        assert words in check.__doc__


def test_check_finite_masks_and_messages():
    x = torch.tensor([[1.0, math.inf], [math.nan, 2.0]])
    with pytest.raises(ValueCheckError, match=r"^x: expected finite values, got 2 NaN or "
                       r"infinite value\(s\) of 4 \(the first at index \(0, 1\)\)"):
        check_finite(x, "x")
    check_finite(x, "x", where=torch.tensor([[True, False], [False, True]]))
    check_finite(torch.tensor([1, 2]), "ints")  # integers are always finite
    check_finite(torch.zeros(0, 3), "empty")


def test_check_range():
    check_range(torch.tensor([0.0, 1.0]), "v", 0.0, 1.0)
    with pytest.raises(ValueCheckError, match=r"^v: expected values in \[0.0, inf\], got "
                       r"values in \[-1.0, 1.0\]"):
        check_range(torch.tensor([-1.0, 1.0]), "v", 0.0, None)
    with pytest.raises(ValueCheckError, match=r"^v: expected finite values"):
        check_range(torch.tensor([math.inf]), "v", 0.0, None)


@pytest.mark.parametrize("dtype", [torch.float16, torch.bfloat16, torch.float32, torch.float64])
def test_check_rotation_accepts_rotations_in_every_dtype(dtype):
    from kornia_tpose.geometry import axis_angle_to_rotmat
    rot = axis_angle_to_rotmat(torch.randn(50, 3, dtype=torch.float64,
                                           generator=torch.Generator().manual_seed(1)))
    check_rotation(rot.to(dtype), "R")
    check_rotation(torch.zeros(0, 3, 3, dtype=dtype), "R")
    with pytest.raises(ValueCheckError, match="largest deviation"):
        check_rotation((1.05 * rot).to(dtype), "R")


def test_already_checked_skips_the_checks_in_its_thread_only():
    import threading

    seen = []
    inside = threading.Event()
    done = threading.Event()

    def other():
        inside.wait()
        seen.append(_value_failures())
        done.set()

    thread = threading.Thread(target=other)
    thread.start()
    with check.already_checked():
        assert not value_checks_enabled() and _value_failures() == 0
        with check.already_checked():
            pass
        assert not value_checks_enabled()  # nested blocks restore the outer state
        inside.set()
        done.wait()
    thread.join()
    assert seen == [3]  # another thread kept its checks meanwhile
    assert value_checks_enabled() and _value_failures() == 3
    with value_checks(False):
        with check.already_checked():
            pass
        assert not value_checks_enabled()  # the switch is not touched


def test_the_one_pass_checks_decide_as_the_full_ones():
    """Finite values whose sum overflows pass; NaN and inf anywhere, or a bound crossed
    by one value, fail; values on the bounds pass."""
    big = torch.full((4,), 3e38)  # finite, but their float32 sum is inf
    check_finite(big, "x")
    check_range(big, "x", 0.0, None)
    for bad in (float("nan"), float("inf"), -float("inf")):
        x = torch.zeros(1000)
        x[617] = bad
        with pytest.raises(ValueCheckError, match=r"index \(617,\)"):
            check_finite(x, "x")
        with pytest.raises(ValueCheckError, match="x:"):
            check_range(x, "x", -1.0, 1.0)
    x = torch.linspace(0.0, 1.0, 11)
    check_range(x, "x", 0.0, 1.0)
    x[3] = 1.0 + 1e-6
    with pytest.raises(ValueCheckError, match=r"\[0.0, 1.0\].*index \(3,\)"):
        check_range(x, "x", 0.0, 1.0)
    check_range(torch.arange(5), "n", 0, 4)  # integers against the bounds only
    with pytest.raises(ValueCheckError, match="n:"):
        check_range(torch.arange(5), "n", 0, 3)


@pytest.mark.parametrize("shape", [(32, 24, 3), (2, 32, 24, 3), (2, 5, 32, 24, 1)])
def test_the_channels_last_hint_is_the_permutation_for_the_tensor(shape):
    """The suggested ``permute`` moves the channels of a tensor of any number of
    dimensions before its two image axes (numpy's ``moveaxis`` as the reference)."""
    import re

    x = torch.rand(*shape)
    with pytest.raises(ShapeError) as info:
        check_channels_first(x, "images")
    hint = re.search(r"pass images\.permute\(([\d, ]+)\)", str(info.value))
    assert hint is not None, str(info.value)
    fixed = x.permute(*(int(d) for d in hint.group(1).split(",")))
    assert np.array_equal(fixed.numpy(), np.moveaxis(x.numpy(), -1, -3))
    check_channels_first(fixed, "images")
