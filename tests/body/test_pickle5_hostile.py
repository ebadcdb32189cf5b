"""Protocol-5 pickles of plain arrays are safe and load; crafted ones are refused (issue 14)."""

import io
import pickle
import pickletools

import numpy as np
import pytest
import torch

from kornia_tpose.body.io import SMPLFileError, UnsafePickleError, load_smpl_arrays
from kornia_tpose.body.smpl import SMPL
from kornia_tpose.body.synthetic import synthetic_smpl_arrays


def _globals(data: bytes) -> set[str]:
    names, strings = set(), []
    for op, arg, _ in pickletools.genops(data):
        if op.name in ("SHORT_BINUNICODE", "BINUNICODE", "UNICODE"):
            strings.append(arg)
        elif op.name == "STACK_GLOBAL":
            names.add(".".join(strings[-2:]))
        elif op.name == "GLOBAL":
            names.add(arg.replace(" ", "."))
    return names


@pytest.mark.parametrize("sparse", [False, True])
def test_protocol5_pickle_of_arrays_loads(tmp_path, sparse):
    arrays = synthetic_smpl_arrays()
    if not sparse:
        arrays = {k: v.toarray() if hasattr(v, "toarray") else v for k, v in arrays.items()}
    arrays["f_order"] = np.asfortranarray(arrays["f"])  # a Fortran-ordered array too
    path = tmp_path / "model.pkl"
    with open(path, "wb") as handle:
        pickle.dump(arrays, handle, protocol=5)
    assert any(name.endswith("numeric._frombuffer") for name in _globals(path.read_bytes()))
    loaded = load_smpl_arrays(path)
    for key in ("v_template", "shapedirs", "weights", "f"):
        np.testing.assert_array_equal(loaded[key], np.asarray(arrays[key]))
    assert loaded["v_template"].flags.writeable
    reference = SMPL.from_file(tmp_path / "model.pkl")
    out = reference(pose=torch.zeros(1, 24, 3, dtype=reference.v_template.dtype),
                    pose_type="axis_angle")
    assert out.vertices.isfinite().all()


class _Frombuffer:
    """Pickles as a call of numpy's protocol-5 reconstructor with chosen arguments."""

    def __init__(self, *args):
        self.args = args

    def __reduce__(self):
        try:
            from numpy._core.numeric import _frombuffer
        except ImportError:  # numpy < 2
            from numpy.core.numeric import _frombuffer
        return _frombuffer, self.args


@pytest.mark.parametrize("args, message", [
    ((b"\x00" * 16, np.dtype(object), (2,), "C"), "expected a plain numpy dtype"),
    ((b"\x00" * 16, "float64", (2,), "C"), "expected a plain numpy dtype"),
    ((b"\x00" * 16, np.dtype("f8"), (3,), "C"), "do not fill shape"),
    ((b"\x00" * 16, np.dtype("f8"), (-2,), "C"), "expected a shape of ints >= 0"),
    ((b"\x00" * 16, np.dtype("f8"), (2,), "K"), "expected order 'C' or 'F'"),
    (([0.0, 1.0], np.dtype("f8"), (2,), "C"), "expected an in-band byte buffer"),
])
def test_crafted_protocol5_arrays_are_refused(tmp_path, args, message):
    path = tmp_path / "crafted.pkl"
    path.write_bytes(pickle.dumps({"v_template": _Frombuffer(*args)}, protocol=5))
    with pytest.raises(SMPLFileError, match=message):
        load_smpl_arrays(path)


def test_out_of_band_buffers_and_other_globals_stay_refused(tmp_path):
    buffers = []
    data = pickle.dumps({"x": np.zeros(4)}, protocol=5, buffer_callback=buffers.append)
    path = tmp_path / "oob.pkl"
    path.write_bytes(data)
    with pytest.raises(SMPLFileError, match="not a readable pickle"):
        load_smpl_arrays(path)
    path.write_bytes(pickle.dumps({"x": io.BytesIO}, protocol=5))
    with pytest.raises(UnsafePickleError, match="refusing to load _io.BytesIO"):
        load_smpl_arrays(path)


def test_truncated_npz_is_an_smpl_file_error(tmp_path):
    from kornia_tpose.body.synthetic import write_synthetic_model
    paths = write_synthetic_model(tmp_path)
    data = paths.npz.read_bytes()
    for cut in (10, len(data) // 2, len(data) - 10):
        path = tmp_path / f"cut{cut}.npz"
        path.write_bytes(data[:cut])
        with pytest.raises(SMPLFileError, match=r"is not a readable \.npz file"):
            SMPL.from_file(path)
