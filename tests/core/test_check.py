import re

import numpy as np
import pytest
import torch

from kornia_tpose.core import (
    ShapeError,
    check_choice,
    check_floating,
    check_same_device,
    check_shape,
    check_tensor,
)


def test_check_shape_binds_named_sizes():
    dims = check_shape(torch.zeros(2, 5, 3), ["B", "N", 3], "vertices")
    assert dims == {"B": 2, "N": 5}
    # The bound sizes carry over to the next check.
    check_shape(torch.zeros(2, 7), ["B", "K"], "betas", dims)
    assert dims == {"B": 2, "N": 5, "K": 7}


def test_check_shape_repeated_name_must_match():
    check_shape(torch.zeros(4, 4), ["N", "N"], "square")
    with pytest.raises(ShapeError, match=re.escape("square: expected shape (N, N), got (4, 3)")):
        check_shape(torch.zeros(4, 3), ["N", "N"], "square")


def test_check_shape_mismatch_with_bound_size_names_expected_value():
    dims = {"B": 2}
    with pytest.raises(ShapeError, match=re.escape("betas: expected shape (B=2, 10), got (3, 10)")):
        check_shape(torch.zeros(3, 10), ["B", 10], "betas", dims)
    # A failed check binds nothing new.
    with pytest.raises(ShapeError):
        check_shape(torch.zeros(2, 3, 9), ["B", "N", 3], "vertices", dims)
    assert dims == {"B": 2}


def test_check_shape_fixed_sizes_and_rank():
    with pytest.raises(ShapeError, match=re.escape("x: expected shape (B, 3), got (2, 4)")):
        check_shape(torch.zeros(2, 4), ["B", 3], "x")
    with pytest.raises(ShapeError, match=re.escape("x: expected shape (B, 3), got (2, 3, 1)")):
        check_shape(torch.zeros(2, 3, 1), ["B", 3], "x")
    with pytest.raises(ShapeError, match=re.escape("x: expected shape (), got (1,)")):
        check_shape(torch.zeros(1), [], "x")
    assert check_shape(torch.tensor(1.0), [], "x") == {}


def test_check_shape_leading_star():
    assert check_shape(torch.zeros(3), ["*", 3], "aa") == {}
    assert check_shape(torch.zeros(2, 4, 5, 3), ["*", 3], "aa") == {}
    assert check_shape(torch.zeros(2, 4, 3, 3), ["*", "J", 3, 3], "rotmats") == {"J": 4}
    with pytest.raises(ShapeError, match=re.escape("aa: expected shape (*, 3), got (2, 4)")):
        check_shape(torch.zeros(2, 4), ["*", 3], "aa")
    with pytest.raises(ShapeError, match=re.escape("r: expected shape (*, 3, 3), got (3,)")):
        check_shape(torch.zeros(3), ["*", 3, 3], "r")


def test_shape_error_is_value_error():
    assert issubclass(ShapeError, ValueError)


def test_check_tensor():
    x = torch.zeros(1)
    assert check_tensor(x, "x") is x
    with pytest.raises(TypeError, match="x: expected a torch.Tensor, got ndarray"):
        check_tensor(np.zeros(1), "x")
    with pytest.raises(TypeError, match="vertices: expected a torch.Tensor, got list"):
        check_shape([1, 2, 3], [3], "vertices")


def test_check_floating():
    check_floating(torch.zeros(1), "x")
    check_floating(torch.zeros(1, dtype=torch.float64), "x", torch.float64)
    with pytest.raises(TypeError, match="x: expected a floating-point tensor, got torch.int64"):
        check_floating(torch.zeros(1, dtype=torch.int64), "x")
    with pytest.raises(TypeError, match="x: expected dtype torch.float64, got torch.float32"):
        check_floating(torch.zeros(1), "x", torch.float64)


def test_check_same_device():
    check_same_device({"a": torch.zeros(1), "b": None, "c": torch.zeros(2)})
    check_same_device({})
    check_same_device({"a": None})
    meta = torch.zeros(1, device="meta")
    with pytest.raises(ValueError, match="b: expected a tensor on cpu \\(the device of a\\)"):
        check_same_device({"a": torch.zeros(1), "b": meta})


def test_check_choice():
    check_choice("rot6d", ["axis_angle", "rot6d"], "pose_type")
    message = "pose_type: expected one of ['a', 'b'], got 'c'"
    with pytest.raises(ValueError, match=re.escape(message)):
        check_choice("c", ["a", "b"], "pose_type")


def test_check_nonnegative_takes_finite_numbers_and_names_the_argument():
    import pytest

    from kornia_tpose.core.check import check_nonnegative

    for ok in (0, 0.0, 2, 1.5):
        check_nonnegative(ok, "x")
    check_nonnegative(3, "n", integer=True)
    for bad in (-1, -0.5, float("nan"), float("inf"), True, "1", None):
        with pytest.raises(ValueError, match=r"^x: expected a finite number >= 0, got"):
            check_nonnegative(bad, "x")
    with pytest.raises(ValueError, match=r"^n: expected an integer, got 2.5"):
        check_nonnegative(2.5, "n", "an integer", integer=True)


def test_numpy_numbers_pass_as_python_ones_and_come_back_as_python_numbers():
    import numpy as np
    import pytest

    from kornia_tpose.core.check import check_nonnegative, check_positive

    for value, integer in ((np.int64(3), True), (np.int32(3), True), (np.float32(1.5), False),
                           (np.float64(0.0), False), (np.int64(2), False)):
        out = check_nonnegative(value, "x", integer=integer)
        assert type(out) is (int if integer else float) and out == value
    assert check_positive(np.float32(0.25), "x") == 0.25
    assert type(check_positive(np.uint8(4), "n", integer=True)) is int
    for bad in (np.bool_(True), np.float64("nan"), np.float32(-1.0), np.array([1.0])):
        with pytest.raises(ValueError, match=r"^x: expected a finite number >= 0, got"):
            check_nonnegative(bad, "x")
    with pytest.raises(ValueError, match=r"^n: expected an integer >= 1, got np.int64\(0\)"):
        check_positive(np.int64(0), "n", "an integer >= 1", integer=True)
    with pytest.raises(ValueError, match=r"^n: expected an integer >= 1, got np.float64\(1.0\)"):
        check_positive(np.float64(1.0), "n", "an integer >= 1", integer=True)
    with pytest.raises(ValueError, match=r"^s: expected a finite number > 0, got 0.0"):
        check_positive(0.0, "s")
