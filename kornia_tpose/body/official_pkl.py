"""Writing SMPL model files in the official ``.pkl`` layout, without chumpy or Python 2.

The official files are Python-2 protocol-2 pickles in which ``v_template``,
``shapedirs`` and ``weights`` are ``chumpy.ch.Ch`` objects and ``J_regressor`` is a
``scipy.sparse`` CSC matrix. The licensed files cannot be shipped or downloaded, so the
project writes its synthetic models (:mod:`kornia_tpose.body.synthetic`) in exactly that
layout, opcode by opcode, and reads them back with the same restricted unpickler as a
real file (:func:`~kornia_tpose.body.io.load_smpl_arrays`).
"""

from __future__ import annotations

import io
import struct
from collections.abc import Mapping
from os import PathLike
from pathlib import Path

import numpy as np
from scipy import sparse

from kornia_tpose.body.io import validate_smpl_arrays

__all__ = ["official_pkl_bytes", "write_official_pkl"]


class _Py2Pickler:
    """Writes a protocol-2 pickle the way Python 2's cPickle wrote the SMPL files."""

    def __init__(self) -> None:
        self.out = io.BytesIO()

    def raw(self, data: bytes) -> None:
        self.out.write(data)

    def glob(self, module: str, name: str) -> None:
        self.raw(b"c" + f"{module}\n{name}\n".encode("ascii"))

    def string(self, data: bytes) -> None:  # a Python 2 ``str``
        if len(data) < 256:
            self.raw(b"U" + bytes([len(data)]) + data)
        else:
            self.raw(b"T" + struct.pack("<i", len(data)) + data)

    def integer(self, value: int) -> None:
        if 0 <= value < 256:
            self.raw(b"K" + bytes([value]))
        elif 0 <= value < 65536:
            self.raw(b"M" + struct.pack("<H", value))
        else:
            self.raw(b"J" + struct.pack("<i", value))

    def tuple(self, items: tuple) -> None:
        if len(items) > 3:
            self.raw(b"(")
        for item in items:
            self.value(item)
        self.raw({0: b")", 1: b"\x85", 2: b"\x86", 3: b"\x87"}.get(len(items), b"t"))

    def dict(self, items: Mapping) -> None:
        self.raw(b"}")
        if items:
            self.raw(b"(")
            for key, value in items.items():
                self.value(key)
                self.value(value)
            self.raw(b"u")

    def dtype(self, dtype: np.dtype) -> None:
        self.glob("numpy", "dtype")
        self.tuple((dtype.str[1:], 0, 1))
        self.raw(b"R")
        order = "|" if dtype.itemsize == 1 else "<"
        self.tuple((3, order, None, None, None, -1, -1, 0))
        self.raw(b"b")

    def array(self, array: np.ndarray) -> None:
        array = np.ascontiguousarray(array)
        array = array.astype(array.dtype.newbyteorder("<"))
        self.glob("numpy.core.multiarray", "_reconstruct")
        self.glob("numpy", "ndarray")
        self.tuple((0,))
        self.string(b"b")
        self.raw(b"\x87R(")
        self.integer(1)
        self.tuple(tuple(int(s) for s in array.shape))
        self.dtype(array.dtype)
        self.raw(b"\x89")
        self.string(array.tobytes())
        self.raw(b"tb")

    def new_object(self, module: str, name: str, state: Mapping) -> None:
        self.glob(module, name)
        self.raw(b")\x81")
        self.dict(state)
        self.raw(b"b")

    def value(self, value: object) -> None:
        if value is None:
            self.raw(b"N")
        elif isinstance(value, bool):
            self.raw(b"\x88" if value else b"\x89")
        elif isinstance(value, int):
            self.integer(value)
        elif isinstance(value, float):
            self.raw(b"G" + struct.pack(">d", value))
        elif isinstance(value, str):
            self.string(value.encode("latin-1"))
        elif isinstance(value, tuple):
            self.tuple(value)
        elif isinstance(value, dict):
            self.dict(value)
        elif isinstance(value, set):
            self.glob("__builtin__", "set")
            self.raw(b"]" + (b"(" if value else b""))
            for item in value:
                self.value(item)
            self.raw((b"e" if value else b"") + b"\x85R")
        elif isinstance(value, _ChValue):
            state = {"x": value.array, "_dirty_vars": set(), "_itr": None,
                     "_depends_on_deps": {}, "_make_dense": False, "_make_sparse": False}
            self.new_object("chumpy.ch", "Ch", state)
        elif sparse.issparse(value):
            m = sparse.csc_matrix(value)
            state = {"_shape": tuple(int(s) for s in m.shape), "maxprint": 50,
                     "indptr": m.indptr.astype(np.int32), "indices": m.indices.astype(np.int32),
                     "data": m.data}
            self.new_object("scipy.sparse.csc", "csc_matrix", state)
        elif isinstance(value, np.ndarray):
            self.array(value)
        else:
            raise TypeError(f"value: cannot write {type(value).__name__} to an SMPL pickle")


class _ChValue:
    """Marks an array to be written as a ``chumpy.ch.Ch`` object."""

    def __init__(self, array: np.ndarray) -> None:
        self.array = np.asarray(array, dtype=np.float64)


#: The arrays stored as chumpy objects by :func:`write_official_pkl`.
_CHUMPY_KEYS = ("v_template", "shapedirs", "weights")


def write_official_pkl(path: str | PathLike[str], arrays: Mapping[str, object]) -> Path:
    """Write arrays as an official-style SMPL ``.pkl`` (Python-2 protocol-2 pickle).

    ``v_template``, ``shapedirs`` and ``weights`` are stored as ``chumpy.ch.Ch``
    objects (their state holds the array as ``x``), ``J_regressor`` as a
    ``scipy.sparse.csc.csc_matrix``, the rest as numpy arrays, with the ``bs_style``
    and ``bs_type`` strings of the official files. Neither chumpy nor Python 2 is
    needed to write or to read it (see :func:`~kornia_tpose.body.io.load_smpl_arrays`).

    Args:
        path: the file to write (replaced when it exists).
        arrays: the model arrays, named as in the official files (see
            :func:`~kornia_tpose.body.io.validate_smpl_arrays`).

    Returns:
        ``path``, as a :class:`~pathlib.Path`.

    Raises:
        SMPLFileError: when ``arrays`` are not a consistent SMPL model (checked before
            anything is written).
    """
    path = Path(path)
    path.write_bytes(official_pkl_bytes(arrays))
    return path


def official_pkl_bytes(arrays: Mapping[str, object]) -> bytes:
    """The bytes :func:`write_official_pkl` writes (validated the same way).

    Args:
        arrays: the model arrays, named as in the official files.

    Returns:
        The protocol-2 pickle of the official layout.

    Raises:
        SMPLFileError: when ``arrays`` are not a consistent SMPL model.
    """
    validate_smpl_arrays(arrays)
    content: dict[str, object] = {"bs_style": "lbs", "bs_type": "lrotmin"}
    for key, value in arrays.items():
        if key in _CHUMPY_KEYS:
            content[key] = _ChValue(np.asarray(value))
        elif sparse.issparse(value):
            content[key] = value
        else:
            content[key] = np.asarray(value)
    return _pickle_dict(content)


def _pickle_dict(content: Mapping[str, object]) -> bytes:
    """``content`` as a protocol-2 pickle of one dict, unchecked (tests write bad files)."""
    writer = _Py2Pickler()
    writer.raw(b"\x80\x02")
    writer.dict(content)
    writer.raw(b".")
    return writer.out.getvalue()
