"""Body-layer behaviours the rest of the suite left open, each against an independent reference.

Found by planting bugs (``benchmarks/mutation.py``): every
test here fails on one of them and passes on the real code.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from kornia_tpose.body.joints import H36M17_JOINT_NAMES, SMPL_JOINT_NAMES, h36m_regressor_from_smpl
from kornia_tpose.body.lbs import tree_levels
from kornia_tpose.body.smpl import SMPL
from kornia_tpose.body.synthetic import synthetic_smpl_arrays
from kornia_tpose.geometry.rotations import axis_angle_to_rotmat

SMPL_PARENTS = (-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19, 20, 21)


def _loop_depth(parents, j):
    """The number of edges from joint ``j`` up to the root, walking the tree."""
    depth = 0
    while parents[j] >= 0:
        j = parents[j]
        depth += 1
    return depth


def _expand(index, size):
    return list(range(size))[index] if isinstance(index, slice) else list(index)


@pytest.mark.parametrize("parents", [
    SMPL_PARENTS,
    (-1, 0, 1, 0, 2, 3, 1, 4),  # not sorted by depth
    (-1, 0, 0, 1, 1, 2, 2, 3),  # a binary tree
    "random",
])
def test_tree_levels_groups_the_joints_by_depth(parents):
    if parents == "random":
        rng = np.random.default_rng(3)
        parents = (-1,) + tuple(int(rng.integers(0, i)) for i in range(1, 30))
    j = len(parents)
    depth = [_loop_depth(parents, i) for i in range(j)]
    by_depth = [[i for i in range(j) if depth[i] == d] for d in range(max(depth) + 1)]
    levels, permutation = tree_levels(tuple(parents))
    assert len(levels) == max(depth)
    for d, level in enumerate(levels, start=1):
        joints = _expand(level.joints, j)
        assert joints == by_depth[d]
        # each joint's parent, found at its position in the level above
        above = by_depth[d - 1]
        positions = _expand(level.parent_positions, len(above))
        assert [above[p] for p in positions] == [parents[i] for i in joints]
    level_order = [i for level in by_depth for i in level]
    if level_order == list(range(j)):
        assert permutation is None
    else:  # the permutation takes values in level order back to joint order
        assert [level_order[k] for k in permutation] == list(range(j))


def _smplx_lbs_reference(arrays, rotmats, betas, transl):
    """smplx's own ``lbs`` (independent code) on the same arrays, plus ``transl``."""
    from smplx.lbs import lbs as smplx_lbs

    f64 = torch.float64
    n = arrays["v_template"].shape[0]
    regressor = arrays["J_regressor"]
    regressor = regressor.toarray() if hasattr(regressor, "toarray") else regressor
    posedirs = torch.as_tensor(arrays["posedirs"], dtype=f64).reshape(3 * n, -1).t()
    parents = torch.as_tensor(arrays["kintree_table"][0].astype(np.int64))
    parents[0] = -1
    vertices, joints = smplx_lbs(
        betas, rotmats.reshape(rotmats.shape[0], -1, 3, 3),
        torch.as_tensor(arrays["v_template"], dtype=f64),
        torch.as_tensor(arrays["shapedirs"], dtype=f64), posedirs,
        torch.as_tensor(regressor, dtype=f64), parents,
        torch.as_tensor(arrays["weights"], dtype=f64), pose2rot=False)
    return vertices + transl[:, None], joints + transl[:, None]


def _float64_arrays(seed=0):
    """The synthetic arrays with float64 values no float32 holds, weights not summing to
    one (``v = sum_j w_j A_j v`` uses them as given)."""
    arrays = synthetic_smpl_arrays()
    rng = np.random.default_rng(seed)
    n = arrays["v_template"].shape[0]
    arrays["v_template"] = arrays["v_template"] + rng.uniform(-1e-3, 1e-3, size=(n, 3))
    arrays["weights"] = arrays["weights"] * rng.uniform(0.6, 1.4, size=(n, 1))
    return arrays


def test_float64_smpl_keeps_its_arrays_exactly_and_matches_smplx_lbs():
    pytest.importorskip("smplx")
    arrays = _float64_arrays()
    model = SMPL.from_arrays(arrays, dtype=torch.float64)
    assert torch.equal(model.v_template, torch.as_tensor(arrays["v_template"]))
    assert torch.equal(model.lbs_weights, torch.as_tensor(arrays["weights"]))
    g = torch.Generator().manual_seed(0)
    pose = 0.4 * torch.randn(3, 24, 3, generator=g, dtype=torch.float64)
    pose[:, 0] = torch.tensor([0.3, -1.2, 0.5], dtype=torch.float64)  # a global orientation
    betas = torch.randn(3, 10, generator=g, dtype=torch.float64)
    transl = torch.randn(3, 3, generator=g, dtype=torch.float64)
    out = model(pose=pose, betas=betas, transl=transl)
    vertices, joints = _smplx_lbs_reference(arrays, axis_angle_to_rotmat(pose), betas, transl)
    torch.testing.assert_close(out.vertices, vertices, atol=1e-10, rtol=0)
    torch.testing.assert_close(out.joints, joints, atol=1e-10, rtol=0)


def test_an_extra_regressor_of_a_float64_model_regresses_in_float64():
    model = SMPL.from_arrays(_float64_arrays(), dtype=torch.float64)
    rng = np.random.default_rng(2)
    regressor = rng.uniform(size=(5, model.num_vertices))
    regressor /= regressor.sum(1, keepdims=True)
    model.add_joint_regressor("extra", regressor)
    pose = 0.3 * torch.randn(2, 24, 3, generator=torch.Generator().manual_seed(1),
                             dtype=torch.float64)
    vertices = model(pose=pose).vertices
    expected = np.einsum("kn,bnc->bkc", regressor, vertices.numpy())
    np.testing.assert_allclose(model.regress_joints(vertices, "extra").numpy(), expected,
                               rtol=0, atol=1e-12)


def test_vertex_joints_refuse_the_index_one_past_the_mesh():
    arrays = synthetic_smpl_arrays()
    n = arrays["v_template"].shape[0]
    with pytest.raises(ValueError, match=r"vertex_joints: the vertex of 'nose' must be an index"):
        SMPL.from_arrays(arrays, vertex_joints={"nose": n})
    model = SMPL.from_arrays(arrays, vertex_joints={"nose": n - 1})  # the last vertex is one
    out = model(pose=torch.zeros(1, 24, 3))
    torch.testing.assert_close(out.joints[:, 24], out.vertices[:, n - 1], atol=0, rtol=0)


def test_h36m_regressor_from_smpl_rows_are_the_documented_joint_means():
    """spine = spine1/spine2, thorax = spine3/neck, neck_nose = neck/head, head = head; every
    other H36M joint is the SMPL joint of its name (the function's docstring)."""
    rng = np.random.default_rng(1)
    j_regressor = rng.uniform(size=(24, 50))
    smpl = {name: j_regressor[i] for i, name in enumerate(SMPL_JOINT_NAMES)}
    means = {"spine": ("spine1", "spine2"), "thorax": ("spine3", "neck"),
             "neck_nose": ("neck", "head")}
    got = h36m_regressor_from_smpl(j_regressor)
    assert got.shape == (17, 50) and got.dtype == np.float64
    for k, name in enumerate(H36M17_JOINT_NAMES):
        parts = means.get(name, (name,))
        expected = sum(smpl[p] for p in parts) / len(parts)
        np.testing.assert_allclose(got[k], expected, rtol=0, atol=1e-15, err_msg=name)
    np.testing.assert_array_equal(h36m_regressor_from_smpl(torch.as_tensor(j_regressor)), got)


# ---- Anny -----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def anny64(anny_cache):
    """The Anny body in float64 (from the session's converted cache)."""
    from kornia_tpose.body.anny import anny_body

    return anny_body(dtype=torch.float64, folder=anny_cache)


@pytest.mark.anny
def test_anny_h36m17_rows_follow_their_documented_definitions(anny64):
    """kornia_tpose.body.anny.joints: H36M's pelvis is the mid-hip point, its thorax SMPL's
    neck, its spine the midpoint of pelvis and thorax, its neck_nose Anny's COCO nose and
    its head the highest rest vertex; each written out here from the other regressors."""
    from kornia_tpose.body.anny.joints import COCO17_NAMES, H36M17_NAMES
    from kornia_tpose.body.anny.tree import ANNY_JOINT_NAMES

    smpl = anny64.regressor_smpl24
    joint = {name: smpl[i] for i, name in enumerate(ANNY_JOINT_NAMES)}
    mid_hip = 0.5 * (joint["left_hip"] + joint["right_hip"])
    top = torch.zeros(anny64.num_vertices, dtype=torch.float64)
    top[int(torch.argmax(anny64.v_template[:, 1]))] = 1.0
    expected = {
        "pelvis": mid_hip,
        "thorax": joint["neck"],
        "spine": 0.5 * (mid_hip + joint["neck"]),
        "neck_nose": anny64.regressor_coco17[COCO17_NAMES.index("nose")],
        "head": top,
    }
    h36m = anny64.regressor_h36m17
    for k, name in enumerate(H36M17_NAMES):
        want = expected.get(name, joint.get(name))
        assert want is not None, name
        torch.testing.assert_close(h36m[k], want, atol=1e-12, rtol=0, msg=name)
