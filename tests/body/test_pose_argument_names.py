"""identity_pose and pose_to_rotmat name the caller's arguments, not internal ones."""

from __future__ import annotations

import re

import pytest
import torch

from kornia_tpose.body.pose import identity_pose, pose_to_rotmat


@pytest.mark.parametrize("pose_type", ["rot6d", "rotmat", "axis_angle"])
@pytest.mark.parametrize("dtype", [torch.int64, torch.bool, torch.complex64, "float32"])
def test_identity_pose_names_a_bad_dtype(pose_type, dtype):
    # was: "rotmat: expected a floating-point tensor" (an internal argument) for rot6d,
    # and an integer "pose" silently for the others
    with pytest.raises(TypeError, match=re.escape(
            f"dtype: expected a floating-point torch.dtype, got {dtype!r}")):
        identity_pose(1, 2, pose_type, dtype=dtype)


def test_identity_pose_names_a_bad_layout():
    with pytest.raises(ValueError, match=re.escape(
            "rot6d_layout: expected one of ['interleaved', 'columns'], got 'rows'")):
        identity_pose(1, 2, "rot6d", "rows")
    identity_pose(1, 2, "rotmat", "rows")  # unused without rot6d (as documented)
    expected = torch.tensor([1.0, 0.0, 0.0, 0.0, 1.0, 0.0]).expand(1, 2, 6)
    assert torch.equal(identity_pose(1, 2, "rot6d", "columns", dtype=torch.float64),
                       expected.double())


def test_pose_to_rotmat_names_a_bad_layout():
    with pytest.raises(ValueError, match=r"^rot6d_layout: expected one of"):
        pose_to_rotmat(torch.zeros(1, 2, 6), "rot6d", 2, rot6d_layout="rows")
