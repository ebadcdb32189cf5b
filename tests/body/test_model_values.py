"""SMPL model files with well-shaped but wrong values are refused at load and at conversion.

Shapes right, values not what any SMPL model holds: skinning weights not summing to 1
or negative, an all-zero joint regressor, integer blend shapes, a kinematic tree out
of order. Every file is the synthetic model (official layout) with one change, written
without the writer's checks, as a damaged or hand-made file would be.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy import sparse

from kornia_tpose.body import io as smpl_io
from kornia_tpose.body import official_pkl
from kornia_tpose.body.io import SMPLFileError, convert_pkl_to_npz, load_smpl_arrays
from kornia_tpose.body.smpl import SMPL
from kornia_tpose.body.synthetic import synthetic_smpl_arrays


def _pkl(path, arrays):
    """``arrays`` as an official-style pickle (chumpy objects, CSC regressor), unchecked."""
    content = {"bs_style": "lbs", "bs_type": "lrotmin"}
    for key, value in arrays.items():
        content[key] = (official_pkl._ChValue(value) if key in official_pkl._CHUMPY_KEYS
                        and np.asarray(value).dtype.kind == "f" else value)
    path.write_bytes(official_pkl._pickle_dict(content))
    return path


def _npz(path, arrays):
    np.savez(path, **{k: (v.toarray() if sparse.issparse(v) else v) for k, v in arrays.items()})
    return path


def _kintree(row, column, value):
    def change(a):
        kt = np.array(a["kintree_table"], dtype=np.int64)
        kt[row, column] = value
        a["kintree_table"] = kt
    return change


def _set(key, f):
    def change(a):
        a[key] = f(a[key])
    return change


CASES = {
    # name: (change, key and words the error must name)
    "weights_x3": (_set("weights", lambda w: w * 3), r"weights: .*sum to 1.*sums to 3"),
    "weights_negative": (_set("weights", lambda w: -w), r"weights: expected skinning "
                         r"weights >= 0"),
    "regressor_zero": (_set("J_regressor", lambda r: r * 0), r"J_regressor: .*sum to 1.*"
                       r"joint 0, sums to 0"),
    "shapedirs_int": (_set("shapedirs", lambda s: np.round(s * 100).astype(np.int64)),
                      r"shapedirs: expected a numeric array of a floating-point dtype"),
    "parent_99": (_kintree(0, 5, 99), r"kintree_table: row 0 \(the parents\): .*"
                  r"parents\[5\] < 5.*got 99"),
    "parent_after_child": (_kintree(0, 3, 7), r"kintree_table: row 0.*parents\[3\] < 3"),
    "joint_ids_out_of_order": (_kintree(1, 5, 9), r"kintree_table: expected row 1 "
                               r"\(the joint ids\) to be 0\.\.23 in order, got 9 at column 5"),
}


@pytest.mark.parametrize("fmt", ["pkl", "npz"])
@pytest.mark.parametrize("case", sorted(CASES))
def test_bad_values_refused_naming_file_and_key(tmp_path, case, fmt):
    change, message = CASES[case]
    arrays = synthetic_smpl_arrays()
    change(arrays)
    path = (_pkl if fmt == "pkl" else _npz)(tmp_path / f"{case}.{fmt}", arrays)
    with pytest.raises(SMPLFileError, match=message) as info:
        SMPL.from_file(path)
    assert str(path) in str(info.value)


@pytest.mark.parametrize("case", sorted(CASES))
def test_converter_refuses_what_from_file_refuses(tmp_path, case):
    change, message = CASES[case]
    arrays = synthetic_smpl_arrays()
    change(arrays)
    src = _pkl(tmp_path / "bad.pkl", arrays)
    dst = tmp_path / "out.npz"
    with pytest.raises(SMPLFileError, match=message) as info:
        convert_pkl_to_npz(src, dst)
    assert str(src) in str(info.value)
    assert not dst.exists()


def test_synthetic_official_files_and_rounded_copies_load(tmp_path, model_files):
    # what the official files hold passes: float64 chumpy arrays, sparse regressor,
    # kintree_table[0, 0] = 2**32 - 1; and a float32 copy (rows off by rounding)
    assert np.asarray(load_smpl_arrays(model_files.pkl)["kintree_table"])[0, 0] == 2**32 - 1
    SMPL.from_file(model_files.pkl)
    SMPL.from_file(model_files.npz)
    arrays = synthetic_smpl_arrays()
    f32 = {k: (np.asarray(v.toarray() if sparse.issparse(v) else v, dtype=np.float32)
               if k in ("v_template", "shapedirs", "posedirs", "J_regressor", "weights")
               else v) for k, v in arrays.items()}
    model = SMPL.from_file(_npz(tmp_path / "f32.npz", f32))
    out = model(pose=torch.zeros(1, 24, 3))
    assert torch.isfinite(out.vertices).all()


def test_tolerances_are_met_by_the_synthetic_model():
    # the synthetic model is built with rows normalised as the official ones are
    arrays = synthetic_smpl_arrays()
    w = np.asarray(arrays["weights"])
    r = arrays["J_regressor"].toarray()
    assert w.min() >= 0
    assert np.abs(w.sum(1) - 1).max() < smpl_io.WEIGHT_SUM_TOLERANCE
    assert np.abs(r.sum(1) - 1).max() < smpl_io.REGRESSOR_SUM_TOLERANCE
