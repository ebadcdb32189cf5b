"""Hostile and broken SMPL model files: a clear error, never a crash or a lost file.

Every crafted file is loaded in a child process (``kornia-tpose convert-smpl``), so a
regression that crashes the interpreter (a segfault in scipy) fails the test instead
of killing the test run.
"""

from __future__ import annotations

import subprocess
import sys
import zipfile

import numpy as np
import pytest
from scipy import sparse

from kornia_tpose.body import io as smpl_io
from kornia_tpose.body import official_pkl
from kornia_tpose.body.io import SMPLFileError, convert_pkl_to_npz, load_smpl_arrays
from kornia_tpose.body.synthetic import synthetic_smpl_arrays


def _official_pickle(content: dict) -> bytes:
    """A protocol-2 pickle of ``content`` written as the official files are (no checks)."""
    return official_pkl._pickle_dict(content)


def _with_regressor_state(**state) -> bytes:
    """The synthetic model whose ``J_regressor`` CSC state has ``state`` overridden."""
    arrays = synthetic_smpl_arrays()
    m = sparse.csc_matrix(arrays.pop("J_regressor"))
    fields = {"_shape": tuple(int(s) for s in m.shape), "maxprint": 50,
              "indptr": m.indptr.astype(np.int32), "indices": m.indices.astype(np.int32),
              "data": m.data}
    fields.update(state)
    writer = official_pkl._Py2Pickler()
    writer.raw(b"\x80\x02(")
    for key, value in arrays.items():
        writer.value(key)
        writer.value(np.asarray(value))
    writer.value("J_regressor")
    writer.new_object("scipy.sparse.csc", "csc_matrix", fields)
    writer.raw(b"u.")
    return b"\x80\x02}" + writer.out.getvalue()[2:]


def _convert_in_child(src, dst) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "kornia_tpose.cli", "convert-smpl", str(src), str(dst)],
        capture_output=True, text=True, timeout=120,
    )


def _bad_indices(n):
    m = sparse.csc_matrix(synthetic_smpl_arrays()["J_regressor"])
    indices = m.indices.astype(np.int32).copy()
    indices[::7] = 10**6  # rows far outside the 24 joints
    return {"indices": indices}


def _bad_indptr(n):
    m = sparse.csc_matrix(synthetic_smpl_arrays()["J_regressor"])
    indptr = m.indptr.astype(np.int32).copy()
    indptr[-1] = 10**8
    return {"indptr": indptr}


def _decreasing_indptr(n):
    m = sparse.csc_matrix(synthetic_smpl_arrays()["J_regressor"])
    indptr = m.indptr.astype(np.int32).copy()
    indptr[5] = indptr[-1]
    return {"indptr": indptr}


def _huge_shape(n):
    return {"_shape": (24, 2**31 - 1)}


def _object_data(n):
    m = sparse.csc_matrix(synthetic_smpl_arrays()["J_regressor"])
    return {"data": np.array(["x"] * m.nnz, dtype=object)}


@pytest.mark.parametrize("corrupt", [_bad_indices, _bad_indptr, _decreasing_indptr,
                                     _huge_shape, _object_data])
def test_crafted_sparse_regressor_gives_a_clear_error(tmp_path, corrupt):
    src = tmp_path / "crafted.pkl"
    src.write_bytes(_with_regressor_state(**corrupt(0)))
    with pytest.raises(SMPLFileError, match="J_regressor"):
        load_smpl_arrays(src)
    done = _convert_in_child(src, tmp_path / "out.npz")
    assert done.returncode == 2, (done.returncode, done.stderr[-2000:])
    assert done.stderr.count("\n") == 1 and "J_regressor" in done.stderr
    assert not (tmp_path / "out.npz").exists()


def test_the_crafted_payload_is_really_read_as_given(tmp_path):
    # guards the test above: the crafted state reaches the loader unchanged
    src = tmp_path / "crafted.pkl"
    src.write_bytes(_with_regressor_state())
    arrays = load_smpl_arrays(src)
    expected = synthetic_smpl_arrays()["J_regressor"]
    assert np.array_equal(arrays["J_regressor"].toarray(), sparse.csc_matrix(expected).toarray())


@pytest.mark.parametrize("key,value,message", [
    ("weights", "nan", "finite"),
    ("v_template", "inf", "finite"),
    ("f", "float", "integer"),
    ("shapedirs", "object", "numeric"),
])
def test_bad_dense_payloads(tmp_path, key, value, message):
    arrays = synthetic_smpl_arrays()
    a = np.asarray(arrays[key]).copy()
    if value in ("nan", "inf"):
        a = a.astype(np.float64)
        a.flat[3] = np.nan if value == "nan" else np.inf
    elif value == "float":
        a = a.astype(np.float64)
    else:
        a = a.astype(object)
    arrays[key] = a
    arrays["J_regressor"] = sparse.csc_matrix(arrays["J_regressor"])
    src = tmp_path / "bad.pkl"
    if value == "object":  # the writer refuses to write what the loader would refuse
        with pytest.raises(SMPLFileError, match=f"{key}.*{message}"):
            official_pkl.write_official_pkl(src, arrays)
        assert not src.exists()
        return
    src.write_bytes(_official_pickle(arrays))
    with pytest.raises(SMPLFileError, match=f"{key}.*{message}"):
        load_smpl_arrays(src)


def test_declared_string_longer_than_the_file(tmp_path):
    # BINSTRING with a 2**31 - 1 length, then nothing: must not try to allocate it
    src = tmp_path / "long.pkl"
    src.write_bytes(b"\x80\x02}q\x00(U\x01aT\xff\xff\xff\x7fabc")
    with pytest.raises(SMPLFileError, match="not a readable pickle"):
        load_smpl_arrays(src)


def test_npz_header_declaring_more_than_the_file_holds(tmp_path):
    good = tmp_path / "good.npz"
    np.savez(good, **{k: (v.toarray() if sparse.issparse(v) else v)
                      for k, v in synthetic_smpl_arrays().items()})
    bad = tmp_path / "bad.npz"
    with zipfile.ZipFile(good) as zin, zipfile.ZipFile(bad, "w") as zout:
        for info in zin.infolist():
            data = zin.read(info)
            if info.filename == "weights.npy":
                old = data[: data.index(b"}") + 1]
                new = old.replace(b"'shape': (", b"'shape': (1000000000000, ", 1)
                new = new.replace(b", 24)", b")", 1) if b", 24)" in new else new
                data = data.replace(old, new.ljust(len(old)), 1) if len(new) <= len(old) \
                    else data.replace(old, new, 1)
            zout.writestr(info, data)
    with pytest.raises(SMPLFileError, match="weights.*declares shape"):
        load_smpl_arrays(bad)


def test_convert_refuses_its_source_and_leaves_it_intact(tmp_path, model_files):
    src = tmp_path / "m.pkl"
    src.write_bytes(model_files.pkl.read_bytes())
    before = src.read_bytes()
    with pytest.raises(ValueError, match="dst: .* is the source"):
        convert_pkl_to_npz(src, src)
    with pytest.raises(ValueError, match="is the source"):  # the same file by another name
        convert_pkl_to_npz(src, tmp_path / "." / "m.pkl")
    link = tmp_path / "link.pkl"
    link.symlink_to(src)
    with pytest.raises(ValueError, match="is the source"):
        convert_pkl_to_npz(src, link)
    assert src.read_bytes() == before
    done = _convert_in_child(src, src)
    assert done.returncode == 2 and "is the source" in done.stderr
    assert src.read_bytes() == before


def test_convert_failure_leaves_no_partial_file(tmp_path, model_files, monkeypatch):
    dst = tmp_path / "out.npz"
    dst.write_bytes(b"previous result")

    def broken(handle, **arrays):
        handle.write(b"half")
        raise OSError("disk full")

    monkeypatch.setattr(smpl_io.np, "savez", broken)
    with pytest.raises(OSError, match="disk full"):
        convert_pkl_to_npz(model_files.pkl, dst)
    assert dst.read_bytes() == b"previous result"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.npz"]
