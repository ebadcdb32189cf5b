"""Degenerate model arrays that are well-typed and well-shaped but unusable.

A model with no shape component (``shapedirs`` of shape ``(N, 3, 0)``) used to convert
and then refuse to load (``num_betas: expected 1..0``); a boolean or empty face array
used to pass. All are refused by the one validation, naming the array.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import sparse

from kornia_tpose.body import official_pkl
from kornia_tpose.body.io import (
    SMPLFileError,
    convert_pkl_to_npz,
    load_smpl_arrays,
    validate_smpl_arrays,
)
from kornia_tpose.body.synthetic import synthetic_smpl_arrays


def _arrays(**override):
    arrays = synthetic_smpl_arrays()
    arrays["J_regressor"] = sparse.csc_matrix(arrays["J_regressor"])
    arrays.update(override)
    return arrays


def _no_betas():
    return _arrays(shapedirs=np.zeros((synthetic_smpl_arrays()["v_template"].shape[0], 3, 0)))


def _bool_faces():
    f = np.asarray(synthetic_smpl_arrays()["f"])
    return _arrays(f=f.astype(bool))


def _no_faces():
    return _arrays(f=np.zeros((0, 3), np.uint32))


CASES = [(_no_betas, r"shapedirs: expected \(N, 3, K\) with K >= 1.*got \(\d+, 3, 0\)"),
         (_bool_faces, r"f: expected an integer array, got dtype bool"),
         (_no_faces, r"f: expected \(F, 3\) with F >= 1.*got \(0, 3\)")]


@pytest.mark.parametrize("make,message", CASES)
def test_validation_refuses_degenerate_arrays(make, message):
    with pytest.raises(SMPLFileError, match=message):
        validate_smpl_arrays(make(), "model.pkl")


@pytest.mark.parametrize("make,message", CASES)
def test_loading_and_converting_refuse_them(tmp_path, make, message):
    src = tmp_path / "model.pkl"
    src.write_bytes(official_pkl._pickle_dict(make()))  # as a foreign writer would
    with pytest.raises(SMPLFileError, match=message):
        load_smpl_arrays(src)
    dst = tmp_path / "model.npz"
    with pytest.raises(SMPLFileError, match=message):
        convert_pkl_to_npz(src, dst)
    assert not dst.exists()
    with pytest.raises(SMPLFileError, match=message):
        official_pkl.write_official_pkl(tmp_path / "written.pkl", make())


def test_one_beta_and_integer_faces_still_load(tmp_path):
    arrays = synthetic_smpl_arrays(num_betas=1)
    src = tmp_path / "one.pkl"
    official_pkl.write_official_pkl(src, arrays)
    loaded = load_smpl_arrays(src)
    assert loaded["shapedirs"].shape[2] == 1
    assert np.array_equal(loaded["f"], np.asarray(arrays["f"]))
