"""Pose inputs that are not rotations, or not finite, are refused (issue 14)."""

import math

import pytest
import torch

from kornia_tpose.body.pose import pose_to_rotmat
from kornia_tpose.body.synthetic import synthetic_smpl
from kornia_tpose.core.check import ValueCheckError, value_checks
from kornia_tpose.geometry import axis_angle_to_rotmat, rotmat_to_rot6d


@pytest.fixture(scope="module")
def body():
    return synthetic_smpl()


def _rotmats(batch=2, joints=24):
    g = torch.Generator().manual_seed(0)
    return axis_angle_to_rotmat(0.5 * torch.randn(batch, joints, 3, generator=g))


@pytest.mark.parametrize("name, edit, worst", [
    ("zero", lambda r: r.zero_(), "of 1 from R\\^T R = I and 1 from det R = 1"),
    ("scaled", lambda r: r.mul_(1.1), "from R\\^T R = I"),
    ("reflection", lambda r: r[:, 0].neg_(), "from det R = 1"),
    ("sheared", lambda r: r[0, 1].add_(0.05), "from R\\^T R = I"),
])
def test_rotmat_poses_must_be_rotations(body, name, edit, worst):
    pose = _rotmats()
    edit(pose[1, 5])
    with pytest.raises(ValueCheckError, match=r"^pose \(pose_type='rotmat'\): expected rotation "
                       r"matrices \(R\^T R = I and det R = 1 within 0.001\), got a largest "
                       r"deviation") as err:
        body(pose=pose, pose_type="rotmat")
    assert err.match(worst) and "matrix at index (1, 5)" in str(err.value)
    # the flat (B, J * 9) layout is checked the same way
    with pytest.raises(ValueCheckError, match=r"pose_type='rotmat'"):
        pose_to_rotmat(pose.reshape(2, -1), "rotmat", 24)
    with value_checks(False):
        body(pose=pose, pose_type="rotmat")


def test_true_rotations_pass_within_the_tolerance(body):
    pose = _rotmats() + 1e-5
    assert body(pose=pose, pose_type="rotmat").vertices.isfinite().all()


@pytest.mark.parametrize("pose_type, width", [("axis_angle", 3), ("rot6d", 6), ("rotmat", 9)])
@pytest.mark.parametrize("value", [math.nan, math.inf])
def test_non_finite_poses_are_refused(body, pose_type, width, value):
    pose = _rotmats().reshape(2, 24, 9)[..., :width].clone()
    if pose_type == "rotmat":
        pose = pose.reshape(2, 24, 3, 3)
    pose.view(-1)[7] = value
    with pytest.raises(ValueCheckError, match=rf"^pose \(pose_type='{pose_type}'\): expected "
                       "finite values"):
        body(pose=pose, pose_type=pose_type)


@pytest.mark.parametrize("layout", ["interleaved", "columns"])
@pytest.mark.parametrize("name, column_a, column_b", [
    ("zero first", [0.0, 0.0, 0.0], [0.0, 1.0, 0.0]),
    ("zero second", [1.0, 0.0, 0.0], [0.0, 0.0, 0.0]),
    ("parallel", [1.0, 2.0, 3.0], [-2.0, -4.0, -6.0]),
    ("all zero", [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]),
])
def test_rot6d_poses_must_hold_two_independent_vectors(body, layout, name, column_a, column_b):
    # the reproducer's sibling: a zero 6D rotation became the zero matrix, silently
    pose = rotmat_to_rot6d(_rotmats(), layout=layout)
    a, b = torch.tensor(column_a), torch.tensor(column_b)
    pose[1, 5] = torch.stack([a, b], -1).reshape(6) if layout == "interleaved" else \
        torch.cat([a, b])
    with pytest.raises(ValueCheckError, match=r"^pose \(pose_type='rot6d'\): expected two "
                       r"linearly independent 3-vectors per rotation, got 1 of 48 zero or "
                       r"parallel \(the first at index \(1, 5\)\)"):
        body(pose=pose, pose_type="rot6d", rot6d_layout=layout)
    # a 6D rotation a little off (not orthonormal) still orthonormalises to a rotation
    pose[1, 5] = rotmat_to_rot6d(torch.eye(3), layout=layout) + 1e-3
    assert body(pose=pose, pose_type="rot6d", rot6d_layout=layout).vertices.isfinite().all()


@pytest.mark.parametrize("name", ["betas", "transl"])
@pytest.mark.parametrize("value", [math.nan, math.inf])
def test_non_finite_betas_and_translations_are_refused(body, name, value):
    # they would make every vertex NaN or infinite, silently
    bad = torch.zeros(2, 10 if name == "betas" else 3)
    bad[1, 2] = value
    with pytest.raises(ValueCheckError, match=rf"^{name}: expected finite values"):
        body(pose=_rotmats(), pose_type="rotmat", **{name: bad})
    with value_checks(False):
        out = body(pose=_rotmats(), pose_type="rotmat", **{name: bad})
    assert not bool(torch.isfinite(out.vertices[1]).all())
