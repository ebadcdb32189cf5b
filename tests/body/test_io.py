"""Loading SMPL files: the official-style pickle, the npz, safety and errors."""

from __future__ import annotations

import importlib.util
import pickle
import pickletools

import numpy as np
import pytest
import torch
from scipy import sparse

from kornia_tpose.body.io import (
    REQUIRED_KEYS,
    SMPLFileError,
    UnsafePickleError,
    convert_pkl_to_npz,
    load_smpl_arrays,
)
from kornia_tpose.body.smpl import SMPL
from kornia_tpose.body.synthetic import synthetic_smpl_arrays
from kornia_tpose.cli import main


def _dense(x):
    return x.toarray() if sparse.issparse(x) else np.asarray(x)


def test_chumpy_is_not_installed():
    assert importlib.util.find_spec("chumpy") is None


@pytest.mark.parametrize("fmt", ["pkl", "npz"])
def test_loads_the_arrays_that_were_written(fmt, model_files):
    arrays = load_smpl_arrays(getattr(model_files, fmt))
    original = synthetic_smpl_arrays()
    for key in REQUIRED_KEYS:
        assert np.array_equal(_dense(arrays[key]), _dense(original[key])), key
    if fmt == "pkl":
        assert sparse.issparse(arrays["J_regressor"])
        assert arrays["bs_style"] == "lbs"


def test_pickle_has_the_official_python2_layout(model_files):
    ops = list(pickletools.genops(model_files.pkl.read_bytes()))
    globals_ = {arg for op, arg, _ in ops if op.name == "GLOBAL"}
    assert {"chumpy.ch Ch", "scipy.sparse.csc csc_matrix", "numpy.core.multiarray _reconstruct",
            "numpy ndarray", "numpy dtype", "__builtin__ set"} <= globals_
    names = {op.name for op, _, _ in ops}
    assert ops[0][0].name == "PROTO" and ops[0][1] == 2
    assert "BINUNICODE" not in names and "SHORT_BINBYTES" not in names  # Python 2 strings
    assert "NEWOBJ" in names


def test_plain_pickle_with_a_chumpy_stand_in_reads_the_same_arrays(model_files, fake_chumpy):
    with open(model_files.pkl, "rb") as handle:
        data = pickle.load(handle, encoding="latin1")
    assert isinstance(data["shapedirs"], fake_chumpy.Ch)
    original = synthetic_smpl_arrays()
    for key in REQUIRED_KEYS:
        assert np.array_equal(_dense(np.asarray(data[key]) if key != "J_regressor"
                                     else data[key]), _dense(original[key])), key


def test_genders_seeds_and_shape_components(tmp_path):
    neutral, male, female = (synthetic_smpl_arrays(g) for g in ("neutral", "male", "female"))
    for a, b in ((neutral, male), (neutral, female), (male, female)):
        assert a["v_template"].shape == b["v_template"].shape
        assert not np.allclose(a["v_template"], b["v_template"])
    again = synthetic_smpl_arrays("neutral")
    assert np.array_equal(neutral["posedirs"], again["posedirs"])
    other = synthetic_smpl_arrays("neutral", seed=1)
    assert not np.allclose(other["shapedirs"], neutral["shapedirs"])
    wide = synthetic_smpl_arrays("neutral", num_betas=16)
    assert np.array_equal(wide["shapedirs"][..., :10], neutral["shapedirs"])
    for key in ("shapedirs", "posedirs", "weights", "v_template"):
        value = neutral[key]
        assert np.array_equal(value, value.astype(np.float32).astype(np.float64)), key
        tiny = value[value != 0]
        assert np.abs(tiny).min() >= 1e-9, key  # no float32 denormals


def _write_pickle(path, obj_bytes):
    path.write_bytes(obj_bytes)
    return path


class _System:
    def __init__(self, command):
        self.command = command

    def __reduce__(self):
        import os

        return (os.system, (self.command,))


class _Eval:
    def __reduce__(self):
        return (eval, (f"__import__('pathlib').Path({str(self.target)!r}).touch()",))


@pytest.mark.parametrize("protocol", [0, 2, 4])
def test_pickle_with_code_is_refused_and_not_run(protocol, tmp_path):
    marker = tmp_path / "pwned"
    payload = {"v_template": np.zeros((3, 3)), "x": _System(f"touch {marker}")}
    path = _write_pickle(tmp_path / "evil.pkl", pickle.dumps(payload, protocol=protocol))
    with pytest.raises(UnsafePickleError, match=r"refusing to load (posix|os)\.system"):
        load_smpl_arrays(path)
    with pytest.raises(UnsafePickleError):
        SMPL.from_file(path)
    assert not marker.exists()


def test_eval_payload_inside_a_chumpy_state_is_refused(tmp_path, fake_chumpy):
    marker = tmp_path / "pwned"
    evil = _Eval()
    evil.target = marker
    ch = fake_chumpy.Ch()
    ch.x = evil
    path = _write_pickle(tmp_path / "evil.pkl", pickle.dumps({"shapedirs": ch}, protocol=2))
    with pytest.raises(UnsafePickleError, match=r"(__builtin__|builtins)\.eval"):
        load_smpl_arrays(path)
    assert not marker.exists()


def test_errors_for_broken_files(tmp_path, model_files):
    with pytest.raises(FileNotFoundError, match="does not exist"):
        load_smpl_arrays(tmp_path / "missing.pkl")
    (tmp_path / "model.txt").write_text("hello")
    with pytest.raises(SMPLFileError, match=r"unknown SMPL model format '.txt'"):
        SMPL.from_file(tmp_path / "model.txt")
    (tmp_path / "garbage.pkl").write_bytes(b"\x00\x01 not a pickle")
    with pytest.raises(SMPLFileError, match="not a readable pickle"):
        load_smpl_arrays(tmp_path / "garbage.pkl")
    (tmp_path / "list.pkl").write_bytes(pickle.dumps([1, 2, 3], protocol=2))
    with pytest.raises(SMPLFileError, match="expected a dict of arrays, got list"):
        load_smpl_arrays(tmp_path / "list.pkl")
    arrays = {k: _dense(v) for k, v in synthetic_smpl_arrays().items()}
    partial = {k: v for k, v in arrays.items() if k not in ("posedirs", "weights")}
    np.savez(tmp_path / "partial.npz", **partial)
    with pytest.raises(SMPLFileError, match=r"missing \['posedirs', 'weights'\]"):
        load_smpl_arrays(tmp_path / "partial.npz")
    misshapen = dict(arrays, posedirs=arrays["posedirs"][:, :, :100])
    np.savez(tmp_path / "misshapen.npz", **misshapen)
    with pytest.raises(SMPLFileError, match=r"posedirs: expected \(\d+, 3, 207\).*got"):
        load_smpl_arrays(tmp_path / "misshapen.npz")
    np.savez(tmp_path / "objects.npz", **dict(arrays, f=np.array([object()], dtype=object)))
    with pytest.raises(SMPLFileError, match="pickled objects"):
        load_smpl_arrays(tmp_path / "objects.npz")


def test_convert_pkl_to_npz(tmp_path, model_files):
    out = convert_pkl_to_npz(model_files.pkl, tmp_path / "sub" / "clean.npz")
    with np.load(out, allow_pickle=False) as data:
        assert set(REQUIRED_KEYS) <= set(data.files) and "J" in data.files
        assert "bs_style" not in data.files
        assert np.array_equal(data["J_regressor"], _dense(synthetic_smpl_arrays()["J_regressor"]))
    a = SMPL.from_file(out, dtype=torch.float64)
    b = SMPL.from_file(model_files.pkl, dtype=torch.float64)
    pose = torch.randn(2, 24, 3, dtype=torch.float64)
    assert torch.equal(a(pose=pose).vertices, b(pose=pose).vertices)

    assert main(["convert-smpl", str(model_files.pkl), str(tmp_path / "cli.npz")]) == 0
    assert (tmp_path / "cli.npz").is_file()


def test_obj_has_uvs_with_seams(model_files):
    lines = model_files.obj.read_text().splitlines()
    v = np.array([[float(x) for x in ln.split()[1:]] for ln in lines if ln.startswith("v ")])
    vt = np.array([[float(x) for x in ln.split()[1:]] for ln in lines if ln.startswith("vt ")])
    faces = [ln.split()[1:] for ln in lines if ln.startswith("f ")]
    arrays = synthetic_smpl_arrays()
    assert np.abs(v - arrays["v_template"]).max() < 1e-7
    assert len(vt) > len(v) and vt.min() >= 0 and vt.max() <= 1
    fv = np.array([[int(c.split("/")[0]) - 1 for c in f] for f in faces])
    ft = np.array([[int(c.split("/")[1]) - 1 for c in f] for f in faces])
    assert np.array_equal(fv, arrays["f"].astype(np.int64))
    assert ft.max() == len(vt) - 1
    # a seam: some vertex is used with two different texture coordinates
    pairs = {(a, b) for a, b in zip(fv.ravel(), ft.ravel())}
    assert len(pairs) > len(v)


@pytest.mark.parametrize("kind", ["csc_matrix", "csr_matrix", "coo_matrix", "csc_array",
                                  "csr_array", "coo_array"])
def test_every_sparse_format_smplx_reads_is_read(kind, tmp_path):
    # a J_regressor stored as a COO matrix or as one of scipy's sparse arrays was refused
    # ("holds only ... scipy sparse matrices"), where smplx reads it
    arrays = synthetic_smpl_arrays()
    dense = _dense(arrays["J_regressor"])
    arrays["J_regressor"] = getattr(sparse, kind)(dense)
    path = tmp_path / "model.pkl"
    with open(path, "wb") as handle:
        pickle.dump(arrays, handle, protocol=2)
    loaded = load_smpl_arrays(path)
    assert np.array_equal(_dense(loaded["J_regressor"]), dense)
    SMPL.from_file(path)  # and builds a model
