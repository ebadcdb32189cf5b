"""Joint index maps and extra regressors."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from kornia_tpose.body.joints import (
    H36M17_JOINT_NAMES,
    H36M_TO_LSP14,
    LSP14_JOINT_NAMES,
    SMPL_TO_LSP14,
    h36m_regressor_from_smpl,
    h36m_to_lsp14,
    load_joint_regressor,
)
from kornia_tpose.body.smpl import SMPL_JOINT_NAMES
from kornia_tpose.body.synthetic import synthetic_smpl

# What each LSP joint is called in the other sets (written out by hand).
_LSP_AS_H36M = {"neck": "thorax", "head_top": "head"}
_LSP_AS_SMPL = {"neck": "neck", "head_top": "head"}


def test_h36m_to_lsp14_is_spins_map_and_names_agree():
    assert H36M_TO_LSP14 == (6, 5, 4, 1, 2, 3, 16, 15, 14, 11, 12, 13, 8, 10)
    for lsp, h36m in zip(LSP14_JOINT_NAMES, H36M_TO_LSP14):
        assert H36M17_JOINT_NAMES[h36m] == _LSP_AS_H36M.get(lsp, lsp)
    for lsp, smpl in zip(LSP14_JOINT_NAMES, SMPL_TO_LSP14):
        assert SMPL_JOINT_NAMES[smpl] == _LSP_AS_SMPL.get(lsp, lsp)


def test_h36m_to_lsp14_selects_rows():
    joints = torch.arange(2 * 17 * 3, dtype=torch.float32).reshape(2, 17, 3)
    out = h36m_to_lsp14(joints)
    for i, k in enumerate(H36M_TO_LSP14):
        assert torch.equal(out[:, i], joints[:, k])
    with pytest.raises(ValueError, match="joints"):
        h36m_to_lsp14(torch.zeros(2, 14, 3))


def test_synthetic_h36m_regressor_puts_joints_where_named(model_files):
    model = synthetic_smpl()
    model.add_joint_regressor("h36m17", model_files.h36m_regressor)
    out = model(pose=torch.zeros(1, 24, 3))
    h36m = model.regress_joints(out.vertices, "h36m17")[0]
    smpl = dict(zip(SMPL_JOINT_NAMES, out.joints[0]))
    for name in ("left_knee", "right_wrist", "left_shoulder", "pelvis"):
        assert torch.allclose(h36m[H36M17_JOINT_NAMES.index(name)], smpl[name], atol=1e-5)
    lsp = h36m_to_lsp14(h36m)
    assert lsp[LSP14_JOINT_NAMES.index("right_ankle"), 0] < 0  # the body's right is -x
    assert lsp[LSP14_JOINT_NAMES.index("head_top"), 1] > lsp[LSP14_JOINT_NAMES.index("neck"), 1]
    regressor = h36m_regressor_from_smpl(model.j_regressor)
    assert regressor.shape == (17, model.num_vertices)
    assert np.allclose(regressor.sum(1), 1, atol=1e-6)


def test_load_joint_regressor_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="does not exist"):
        load_joint_regressor(tmp_path / "none.npy")
    np.save(tmp_path / "three.npy", np.zeros((2, 3, 4)))
    with pytest.raises(ValueError, match=r"\(K, N\)"):
        load_joint_regressor(tmp_path / "three.npy")
    np.save(tmp_path / "small.npy", np.zeros((17, 10)))
    with pytest.raises(ValueError, match=r"\(K, 6890\)"):
        load_joint_regressor(tmp_path / "small.npy", num_vertices=6890)
    np.save(tmp_path / "objects.npy", np.array([object()]), allow_pickle=True)
    with pytest.raises(ValueError, match="not a plain numeric"):
        load_joint_regressor(tmp_path / "objects.npy")
    (tmp_path / "r.txt").write_text("1")
    with pytest.raises(ValueError, match="expected a .npy"):
        load_joint_regressor(tmp_path / "r.txt")


def test_non_finite_regressors_are_refused_from_files_and_arrays(tmp_path):
    # they gave NaN and infinite joints without a word, where model files are checked
    body = synthetic_smpl()
    matrix = np.full((17, body.num_vertices), 1.0 / body.num_vertices)
    matrix[3, 10] = np.nan
    matrix[4, 11] = np.inf
    np.save(tmp_path / "r.npy", matrix)
    with pytest.raises(ValueError, match=r"^path: expected finite weights in .*r\.npy, got 2 "
                                         r"NaN or infinite \(the first at row 3, vertex 10\)"):
        load_joint_regressor(tmp_path / "r.npy")
    with pytest.raises(ValueError, match=r"^path: expected finite weights"):
        body.add_joint_regressor("h36m", tmp_path / "r.npy")
    with pytest.raises(ValueError, match=r"^regressor 'h36m': expected finite weights, got 2 "
                                         r"NaN or infinite \(the first at row 3, vertex 10\)"):
        body.add_joint_regressor("h36m", matrix)
    assert "h36m" not in body.joint_regressor_names


def test_add_joint_regressor_takes_a_tensor_that_requires_grad_and_names_a_bad_name():
    body = synthetic_smpl()
    weights = torch.full((2, body.num_vertices), 1.0 / body.num_vertices, requires_grad=True)
    body.add_joint_regressor("two", weights)
    vertices = torch.randn(1, body.num_vertices, 3)
    torch.testing.assert_close(body.regress_joints(vertices, "two"),
                               (weights.detach() @ vertices[0])[None])
    with pytest.raises(ValueError, match=r"^name: expected a Python identifier, got 3$"):
        body.add_joint_regressor(3, weights.detach())
