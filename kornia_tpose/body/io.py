"""Reading SMPL model files, ``.pkl`` (official) and ``.npz`` (converted), and converting them.

The official ``.pkl`` files (SMPL, SMPLify downloads) are Python-2 pickles, read with
``encoding="latin1"``, whose arrays may be ``chumpy.ch.Ch`` objects and whose
``J_regressor`` is a ``scipy.sparse`` matrix. A pickle can run arbitrary code when
loaded, so :func:`load_smpl_arrays` uses a **restricted unpickler**: it admits only
numpy array and dtype reconstruction, scipy's CSC/CSR matrices, ``chumpy.ch.Ch``
(replaced by a stand-in that yields the array it holds, so chumpy need not be
installed) and the few builtins those need (``set``, ``object``, ``copy_reg``'s
reconstructor). Any other class or function raises :class:`UnsafePickleError`,
naming it, before anything is called.

Writing files in the official layout (the project's synthetic models, hostile-file
tests) is :mod:`kornia_tpose.body.official_pkl`.
"""

from __future__ import annotations

import contextlib
import copyreg
import importlib
import io
import math
import os
import pickle
import zipfile
from collections.abc import Mapping
from os import PathLike
from pathlib import Path

import numpy as np
from scipy import sparse

from kornia_tpose.core.files import atomic_write

__all__ = [
    "SMPLFileError",
    "UnsafePickleError",
    "REQUIRED_KEYS",
    "WEIGHT_SUM_TOLERANCE",
    "REGRESSOR_SUM_TOLERANCE",
    "WEIGHT_NEGATIVE_SLACK",
    "SMPL_GENDERS",
    "find_smpl_file",
    "load_smpl_arrays",
    "validate_smpl_arrays",
    "convert_pkl_to_npz",
]

#: The arrays an SMPL model file must hold.
REQUIRED_KEYS = ("v_template", "shapedirs", "posedirs", "J_regressor", "weights", "f",
                 "kintree_table")


class SMPLFileError(ValueError):
    """A file is not a readable SMPL model (wrong format, missing or misshapen arrays)."""


class UnsafePickleError(pickle.UnpicklingError):
    """A pickle references a class or function that an SMPL model file never needs."""


class _ChumpyArray:
    """Stand-in for ``chumpy.ch.Ch``: keeps the pickled state, yields its array ``x``."""

    def __setstate__(self, state: object) -> None:
        self.state = state

    def array(self) -> np.ndarray:
        state = self.state if isinstance(self.state, dict) else {}
        if "x" not in state:
            raise SMPLFileError("a chumpy object in the file holds no array ('x' missing)")
        return _plain(state["x"])


def _numpy_reconstruct() -> object:
    for module in ("numpy._core.multiarray", "numpy.core.multiarray"):
        try:
            return importlib.import_module(module)._reconstruct
        except (ImportError, AttributeError):
            continue
    raise ImportError("numpy: cannot find multiarray._reconstruct")


def _numpy_scalar() -> object:
    for module in ("numpy._core.multiarray", "numpy.core.multiarray"):
        try:
            return importlib.import_module(module).scalar
        except (ImportError, AttributeError):
            continue
    raise ImportError("numpy: cannot find multiarray.scalar")


def _frombuffer(buffer: object, dtype: object, shape: object, order: object) -> np.ndarray:
    """``numpy._core.numeric._frombuffer``, what protocol-5 pickles of arrays call.

    The same reconstruction (an array of a plain dtype over the pickled bytes) with
    its arguments checked first: numeric or bool dtypes only (no object arrays),
    an in-band buffer, a shape of non-negative ints and the order ``"C"`` or ``"F"``.
    The result is a writable copy.
    """
    if not isinstance(dtype, np.dtype) or dtype.hasobject:
        raise SMPLFileError(f"a protocol-5 array: expected a plain numpy dtype, got {dtype!r}")
    if not isinstance(buffer, (bytes, bytearray, memoryview, pickle.PickleBuffer)):
        raise SMPLFileError(f"a protocol-5 array: expected an in-band byte buffer, got "
                            f"{type(buffer).__name__}")
    if not isinstance(shape, tuple) or not all(
            isinstance(n, int) and not isinstance(n, bool) and n >= 0 for n in shape):
        raise SMPLFileError(f"a protocol-5 array: expected a shape of ints >= 0, got {shape!r}")
    if order not in ("C", "F"):
        raise SMPLFileError(f"a protocol-5 array: expected order 'C' or 'F', got {order!r}")
    flat = np.frombuffer(buffer, dtype=dtype)
    if flat.size != math.prod(shape):
        raise SMPLFileError(f"a protocol-5 array: {flat.size} values do not fill shape {shape}")
    return flat.reshape(shape, order=order).copy(order="K")


def _allowed() -> dict[tuple[str, str], object]:
    table: dict[tuple[str, str], object] = {
        ("numpy", "ndarray"): np.ndarray,
        ("numpy", "dtype"): np.dtype,
        ("chumpy.ch", "Ch"): _ChumpyArray,
        ("_codecs", "encode"): __import__("codecs").encode,
    }
    for module in ("numpy.core.multiarray", "numpy._core.multiarray"):
        table[(module, "_reconstruct")] = _numpy_reconstruct()
        table[(module, "scalar")] = _numpy_scalar()
    # protocol 5 (pickle.dump(arrays, f, protocol=5)): arrays over in-band buffers
    for module in ("numpy.core.numeric", "numpy._core.numeric"):
        table[(module, "_frombuffer")] = _frombuffer
    # the sparse formats smplx reads a J_regressor in (matrices and the newer arrays)
    for kind in ("csc", "csr", "coo"):
        for module in (f"scipy.sparse.{kind}", f"scipy.sparse._{kind}", "scipy.sparse"):
            for suffix in ("matrix", "array"):
                name = f"{kind}_{suffix}"
                if hasattr(sparse, name):
                    table[(module, name)] = getattr(sparse, name)
    for module in ("__builtin__", "builtins"):
        table[(module, "set")] = set
        table[(module, "frozenset")] = frozenset
        table[(module, "object")] = object
    for module in ("copy_reg", "copyreg"):
        table[(module, "_reconstructor")] = copyreg._reconstructor
    return table


class _RestrictedUnpickler(pickle.Unpickler):
    """Resolves only the globals an SMPL file needs; refuses everything else."""

    _table: dict[tuple[str, str], object] | None = None

    def find_class(self, module: str, name: str) -> object:  # noqa: D102
        if _RestrictedUnpickler._table is None:
            _RestrictedUnpickler._table = _allowed()
        try:
            return _RestrictedUnpickler._table[(module, name)]
        except KeyError:
            raise UnsafePickleError(
                f"refusing to load {module}.{name}: an SMPL model file holds only numpy "
                "arrays, scipy CSC / CSR / COO sparse matrices or arrays and chumpy arrays; "
                "this pickle references another class or function and was not run"
            ) from None


def _plain(value: object) -> object:
    """Replace chumpy stand-ins by their arrays, recursively."""
    if isinstance(value, _ChumpyArray):
        return value.array()
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    return value


def _load_pkl(path: Path) -> dict[str, object]:
    # Unpickled from memory: a declared length beyond the file's end then reads only
    # what the file holds (a truncation error) instead of allocating the declared size.
    handle = io.BytesIO(path.read_bytes())
    try:
        data = _RestrictedUnpickler(handle, encoding="latin1").load()
    except UnsafePickleError as err:
        raise UnsafePickleError(f"path: {path}: {err}") from None
    except (pickle.UnpicklingError, EOFError, ValueError, TypeError, IndexError, KeyError,
            AttributeError, MemoryError, OverflowError) as err:
        raise SMPLFileError(f"path: {path} is not a readable pickle "
                            f"({type(err).__name__}: {err})") from None
    if not isinstance(data, dict):
        raise SMPLFileError(
            f"path: {path} is not an SMPL model: expected a dict of arrays, got "
            f"{type(data).__name__}"
        )
    return {str(k): v for k, v in _plain(data).items()}


#: Deflate's largest compression ratio: no member of an ``.npz`` can expand beyond it.
_DEFLATE_RATIO = 1032


def _check_npz_sizes(path: Path) -> None:
    """Refuse an ``.npz`` whose members declare more data than the archive can hold.

    Each ``.npy`` header's shape and dtype give the bytes ``np.load`` would allocate;
    they must fit in the member's stored size, which must itself be within deflate's
    ratio of its compressed size.
    """
    try:
        archive = zipfile.ZipFile(path)
    except (zipfile.BadZipFile, OSError) as err:
        raise SMPLFileError(f"path: {path} is not a readable .npz file ({err})") from None
    with archive:
        for info in archive.infolist():
            if info.file_size > _DEFLATE_RATIO * max(info.compress_size, 1) + 1024:
                raise SMPLFileError(
                    f"path: {path}: member {info.filename} declares {info.file_size} bytes "
                    f"from {info.compress_size} compressed ones, more than any deflate "
                    "stream can expand to"
                )
            if not info.filename.endswith(".npy"):
                continue
            try:
                with archive.open(info) as member:
                    version = np.lib.format.read_magic(member)
                    read_header = (np.lib.format.read_array_header_1_0 if version == (1, 0)
                                   else np.lib.format.read_array_header_2_0)
                    shape, _, dtype = read_header(member)
                    header = member.tell()
            except (ValueError, OSError, zipfile.BadZipFile, EOFError) as err:
                raise SMPLFileError(f"path: {path}: member {info.filename} is not a readable "
                                    f".npy array ({err})") from None
            declared = math.prod(shape) * dtype.itemsize
            if header + declared > info.file_size:
                raise SMPLFileError(
                    f"path: {path}: array {info.filename[:-4]!r} declares shape {shape} of "
                    f"{dtype} ({declared} bytes), but its member holds only "
                    f"{info.file_size - header} bytes of data"
                )


def _load_npz(path: Path) -> dict[str, object]:
    _check_npz_sizes(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            return {k: data[k] for k in data.files}
    except ValueError as err:
        raise SMPLFileError(
            f"path: {path} holds pickled objects, which are not loaded ({err}); convert the "
            "original .pkl with kornia_tpose.body.io.convert_pkl_to_npz"
        ) from None
    except (OSError, EOFError, zipfile.BadZipFile) as err:
        raise SMPLFileError(f"path: {path} is not a readable .npz file ({err})") from None


def _shape(value: object) -> tuple[int, ...]:
    return tuple(getattr(value, "shape", np.shape(value)))


def _check_coo(value: object) -> None:
    """A COO matrix's structure, read from a file: what its constructor would check.

    A pickle restores the arrays without the constructor, and scipy's conversions
    index with them unchecked: integer ``row`` / ``col`` of the data's length, within
    the shape.
    """
    rows, cols = np.asarray(value.row), np.asarray(value.col)
    count = np.asarray(value.data).shape
    shape = value.shape
    if rows.dtype.kind not in "iu" or cols.dtype.kind not in "iu":
        raise ValueError(f"row and col must be integers, got {rows.dtype} and {cols.dtype}")
    if rows.ndim != 1 or rows.shape != count or cols.shape != count:
        raise ValueError(f"row, col and data must be of one length, got {rows.shape}, "
                         f"{cols.shape} and {count}")
    if rows.size and (rows.min() < 0 or rows.max() >= shape[0] or cols.min() < 0
                      or cols.max() >= shape[1]):
        raise ValueError(f"indices out of the shape {shape}")


def _check_payload(value: object, name: str, integer: bool) -> None:
    """A model array's own structure: dtype, finite values, valid sparse layout.

    ``integer``: an integer (or bool) array, else a floating one (the official files'
    float64, or float32 after a conversion).
    """
    if sparse.issparse(value):
        if value.format not in ("csc", "csr", "coo"):
            raise SMPLFileError(
                f"{name}: expected a CSC, CSR or COO matrix, got {value.format}"
            )
        try:
            if value.format == "coo":
                _check_coo(value)
            else:
                value.check_format(full_check=True)
        except (ValueError, TypeError, AttributeError, IndexError) as err:
            raise SMPLFileError(f"{name}: the sparse matrix's structure is invalid "
                                f"({err})") from None
        data = np.asarray(value.data)
    else:
        try:
            data = np.asarray(value)
        except (ValueError, TypeError) as err:
            raise SMPLFileError(f"{name}: expected a numeric array, got "
                                f"{type(value).__name__} ({err})") from None
    kinds = "iu" if integer else "f"  # a boolean array holds no indices
    if data.dtype.kind not in kinds:
        expected = ("an integer array" if integer
                    else "a numeric array of a floating-point dtype")
        raise SMPLFileError(f"{name}: expected {expected}, got dtype {data.dtype}")
    if data.dtype.kind == "f" and not np.isfinite(data).all():
        raise SMPLFileError(f"{name}: expected finite values, got "
                            f"{int((~np.isfinite(data)).sum())} NaN or infinite ones")


#: Largest deviation from 1 of a row sum of ``weights`` (each vertex's skinning weights).
WEIGHT_SUM_TOLERANCE = 1e-3
#: Largest deviation from 1 of a row sum of ``J_regressor`` (each joint's regressor).
#: Loose on purpose: SMPL's regressor was learned by non-negative least squares with a
#: term that *encourages* each row to add to one (Loper et al. 2015), not a constraint;
#: an all-zero, scaled or sign-flipped row is still far outside it.
REGRESSOR_SUM_TOLERANCE = 0.05
#: Slack below 0 for a skinning weight (rounding in converters).
WEIGHT_NEGATIVE_SLACK = 1e-6


def _row_sums(value: object) -> np.ndarray:
    return np.asarray(value.sum(axis=1) if sparse.issparse(value)
                      else np.asarray(value).sum(axis=1), dtype=np.float64).ravel()


def _check_values(arrays: Mapping[str, object]) -> list[str]:
    """The value checks of a model of consistent shapes: what every official file meets.

    Skinning weights non-negative with rows summing to 1, joint-regressor rows summing
    to 1 (weighted means of vertices), a kinematic tree whose joint ids are
    ``0..J-1`` in order and whose parents precede their children (SMPL's order).
    """
    from kornia_tpose.body.lbs import tree_levels

    bad = []
    weights = np.asarray(arrays["weights"])
    if weights.size and weights.min() < -WEIGHT_NEGATIVE_SLACK:
        row = int(np.argmax((weights < -WEIGHT_NEGATIVE_SLACK).any(axis=1)))
        bad.append(f"weights: expected skinning weights >= 0, got "
                   f"{int((weights < -WEIGHT_NEGATIVE_SLACK).sum())} negative ones (the "
                   f"first at vertex {row}: {weights[row].min():.6g})")
    for key, tol, what in (("weights", WEIGHT_SUM_TOLERANCE, "vertex"),
                           ("J_regressor", REGRESSOR_SUM_TOLERANCE, "joint")):
        sums = _row_sums(arrays[key])
        off = np.abs(sums - 1.0) > tol
        if off.any():
            row = int(np.argmax(off))
            bad.append(f"{key}: expected every row to sum to 1 (within {tol:g}), got "
                       f"{int(off.sum())} of {sums.size} rows that do not (the first, "
                       f"{what} {row}, sums to {sums[row]:.6g})")
    kintree = np.asarray(arrays["kintree_table"]).astype(np.int64)
    ids = kintree[1]
    if not np.array_equal(ids, np.arange(ids.size)):
        at = int(np.argmax(ids != np.arange(ids.size)))
        bad.append(f"kintree_table: expected row 1 (the joint ids) to be 0..{ids.size - 1} "
                   f"in order, got {ids[at]} at column {at}")
    else:
        parents = (-1, *(int(p) for p in kintree[0, 1:]))
        try:
            tree_levels(parents)
        except ValueError as err:
            bad.append(f"kintree_table: row 0 (the parents): {err}")
    return bad


def validate_smpl_arrays(arrays: Mapping[str, object], source: str = "arrays") -> None:
    """Raise :class:`SMPLFileError` unless ``arrays`` hold a consistent SMPL model.

    The one validation of a model file's arrays: :func:`load_smpl_arrays` (hence
    :meth:`SMPL.from_file <kornia_tpose.body.smpl.SMPL.from_file>`),
    :func:`convert_pkl_to_npz` (``kornia-tpose convert-smpl``) and
    :func:`~kornia_tpose.body.official_pkl.write_official_pkl` all run it.

    Checks that every key of :data:`REQUIRED_KEYS` is present and holds a
    floating-point array (integer, not boolean, ``f`` and ``kintree_table``) of finite
    values, a
    sparse ``J_regressor`` with a valid structure (indices in range, monotone index
    pointers), and that the shapes agree: ``v_template (N, 3)``,
    ``shapedirs (N, 3, K)`` with ``K >= 1``, ``posedirs (N, 3, (J-1)*9)``,
    ``J_regressor (J, N)``, ``weights (N, J)``, ``f (F, 3)`` with ``F >= 1`` and indices
    below ``N``,
    ``kintree_table (2, J)``. Then the values of a usable SMPL model (checked on the
    project's synthetic files in the official layout; the official files cannot be
    downloaded here, hence the loose tolerances): ``weights`` >= 0
    (:data:`WEIGHT_NEGATIVE_SLACK` below for rounding) with rows summing to 1 within
    :data:`WEIGHT_SUM_TOLERANCE`, ``J_regressor`` rows summing to 1 within
    :data:`REGRESSOR_SUM_TOLERANCE` (so none is all zero), and
    ``kintree_table``'s row 1 the joint ids ``0..J-1`` and row 0 parents that precede
    their children (``kintree_table[0, 0]``, the root's, is not read: the official
    files hold ``2**32 - 1`` there).

    Args:
        arrays: the arrays, named as in the official files.
        source: what the arrays come from (the file's path), named in the errors.

    Raises:
        SMPLFileError: naming ``source`` and the key, on the first kind of problem
            found (every problem of that kind listed).
    """
    missing = [k for k in REQUIRED_KEYS if k not in arrays]
    if missing:
        raise SMPLFileError(
            f"{source} is not an SMPL model: missing {missing} (found {sorted(arrays)})"
        )
    for key in REQUIRED_KEYS:
        _check_payload(arrays[key], f"{source}: {key}", integer=key in ("f", "kintree_table"))
    shapes = {k: _shape(arrays[k]) for k in REQUIRED_KEYS}
    vt = shapes["v_template"]
    kt = shapes["kintree_table"]
    bad = []
    if len(vt) != 2 or vt[1] != 3:
        bad.append(f"v_template: expected (N, 3), got {vt}")
    if len(kt) != 2 or kt[0] != 2:
        bad.append(f"kintree_table: expected (2, J), got {kt}")
    if not bad:
        n, j = vt[0], kt[1]
        expected = {
            "shapedirs": (n, 3, "K"),
            "posedirs": (n, 3, (j - 1) * 9),
            "J_regressor": (j, n),
            "weights": (n, j),
            "f": ("F", 3),
        }
        for key, want in expected.items():
            got = shapes[key]
            if len(got) != len(want) or any(
                isinstance(w, int) and w != g for w, g in zip(want, got)
            ):
                bad.append(f"{key}: expected {want} (N={n}, J={j}), got {got}")
    if not bad and shapes["shapedirs"][2] == 0:
        bad.append(f"shapedirs: expected (N, 3, K) with K >= 1 shape components (N={vt[0]}), "
                   f"got {shapes['shapedirs']}: a model with no betas cannot be loaded")
    if not bad and shapes["f"][0] == 0:
        bad.append(f"f: expected (F, 3) with F >= 1 triangles, got {shapes['f']} (no face: "
                   "nothing to render or texture)")
    if not bad:
        faces = np.asarray(arrays["f"])
        if faces.size and (faces.min() < 0 or faces.max() >= vt[0]):
            bad.append(f"f: expected vertex indices in [0, {vt[0]}), got "
                       f"[{faces.min()}, {faces.max()}]")
    if not bad:
        bad = _check_values(arrays)
    if bad:
        raise SMPLFileError(f"{source} is not a consistent SMPL model: " + "; ".join(bad))


def load_smpl_arrays(path: str | PathLike[str]) -> dict[str, object]:
    """Read an SMPL model file into a dict of arrays (``J_regressor`` may stay sparse).

    Args:
        path: an official ``.pkl`` (neutral, male or female; any number of shape
            components) or an ``.npz`` holding the same keys.

    Raises:
        FileNotFoundError: the file does not exist.
        SMPLFileError: unknown extension, unreadable file, missing or misshapen arrays.
        UnsafePickleError: the pickle references anything but model arrays.
    """
    path = Path(path)
    if path.is_dir():
        raise IsADirectoryError(f"path: expected an SMPL model file, got {path}, which is a "
                                "folder")
    if not path.is_file():
        raise FileNotFoundError(f"path: SMPL model file {path} does not exist")
    suffix = path.suffix.lower()
    if suffix == ".pkl":
        arrays = _load_pkl(path)
    elif suffix == ".npz":
        arrays = _load_npz(path)
    else:
        raise SMPLFileError(
            f"path: unknown SMPL model format {suffix!r} for {path} (expected .pkl or .npz)"
        )
    validate_smpl_arrays(arrays, str(path))
    out = {}
    for key, value in arrays.items():
        out[key] = value if sparse.issparse(value) else np.asarray(value)
    return out


#: The genders of the SMPL model files, as smplx names them.
SMPL_GENDERS = ("neutral", "male", "female")


def find_smpl_file(folder: str | PathLike[str], gender: str = "neutral") -> Path:
    """The model file of ``gender`` in a folder laid out as smplx users keep it.

    Convention:
        smplx's layout: ``<models>/smpl/SMPL_{NEUTRAL,MALE,FEMALE}.{pkl,npz}``
        (``smplx.create(<models>, model_type="smpl", gender=...)``). ``folder`` may be
        ``<models>`` or ``<models>/smpl``; a ``.pkl`` is preferred to an ``.npz`` of
        the same name, as smplx's default ``ext="pkl"``.

    Args:
        folder: the models folder or its ``smpl`` sub-folder.
        gender: ``"neutral"``, ``"male"`` or ``"female"`` (any case).

    Raises:
        ValueError: on an unknown gender.
        FileNotFoundError: naming the paths tried and the files the folder holds.
    """
    if not isinstance(gender, str) or gender.lower() not in SMPL_GENDERS:
        raise ValueError(f"gender: expected one of {list(SMPL_GENDERS)}, got {gender!r}")
    folder = Path(folder)
    if not folder.is_dir():
        raise FileNotFoundError(f"folder: {folder} is not a folder (expected the models "
                                "folder holding smpl/SMPL_<GENDER>.pkl, or its smpl/)")
    candidates = [folder / "smpl", folder] if (folder / "smpl").is_dir() else [folder]
    tried = [c / f"SMPL_{gender.upper()}.{ext}" for c in candidates for ext in ("pkl", "npz")]
    for path in tried:
        if path.is_file():
            return path
    found = sorted(p.name for c in candidates for p in c.iterdir() if p.is_file())
    raise FileNotFoundError(
        f"folder: no SMPL model of gender {gender!r} in {folder}: tried "
        f"{[str(p) for p in tried]}; found {found or 'no files'}"
    )


def _check_destination(src: Path, dst: Path, given: str, overwrite: bool) -> None:
    """Refuse a ``dst`` that is not a new ``.npz`` path (or an existing one with ``overwrite``)."""
    if not given:
        raise ValueError("dst: expected the path of the .npz file to write, got ''")
    if dst.resolve() == src.resolve() or (dst.exists() and src.exists()
                                          and os.path.samefile(src, dst)):
        raise ValueError(f"dst: {dst} is the source model file; choose another path")
    if dst.is_dir():
        raise ValueError(f"dst: expected the path of the .npz file to write, got {dst}, "
                         "which is a folder")
    if dst.suffix.lower() != ".npz":
        raise ValueError(f"dst: expected a path ending in .npz, got {dst}")
    if (dst.exists() or dst.is_symlink()) and not overwrite:
        raise ValueError(f"dst: expected a new file, got {dst}, which exists; pass "
                         "--overwrite to replace it")
    for folder in Path(os.path.abspath(dst)).parents:
        if folder.exists():
            if not folder.is_dir():
                raise ValueError(f"dst: expected a path in a folder, got {dst}, but {folder} "
                                 "is a file")
            break


def _check_source(src: Path, given: str) -> None:
    if not given:
        raise ValueError("src: expected the path of an SMPL model file (.pkl), got ''")
    if src.is_dir():
        raise ValueError(f"src: expected an SMPL model file (.pkl), got {src}, which is a "
                         "folder")
    if not src.is_file():
        raise FileNotFoundError(f"src: SMPL model file {src} does not exist")


def convert_pkl_to_npz(src: str | PathLike[str], dst: str | PathLike[str], *,
                       overwrite: bool = True) -> Path:
    """Convert an official ``.pkl`` into a clean ``.npz`` (plain arrays, dense regressor).

    Keeps the required arrays (:data:`REQUIRED_KEYS`) and every other numeric array
    of the file (``J``, ``weights_prior``, ...); drops strings and nested objects.

    The file is written through a temporary file in ``dst``'s folder and renamed, so
    a failure (or an interruption) leaves nothing half-written; it gets the
    permissions of a new file (the umask's). ``dst`` must end in ``.npz`` and must not
    be ``src``.

    Args:
        src: the model file (``.pkl``, or an ``.npz`` to clean).
        dst: the ``.npz`` to write; folders missing on its path are created.
        overwrite: replace an existing ``dst``; with ``False`` it is refused
            (``kornia-tpose convert-smpl`` without ``--overwrite``).

    Returns:
        The path written (``dst``).

    Raises:
        ValueError: ``dst`` is ``src`` (the same file, by any name), a folder, not a
            ``.npz`` path, or exists and ``overwrite`` is ``False``; ``src`` is a folder.
        FileNotFoundError: ``src`` does not exist.
        FileExistsError: ``overwrite`` is ``False`` and ``dst``, missing when the call
            started, exists once the new file is complete (another process wrote it):
            that file is kept, nothing is written.
    """
    given_src, given_dst = os.fspath(src), os.fspath(dst)
    src, dst = Path(src), Path(dst)
    _check_source(src, given_src)
    _check_destination(src, dst, given_dst, overwrite)
    arrays = load_smpl_arrays(src)
    clean = {}
    for key, value in arrays.items():
        if sparse.issparse(value):
            value = value.toarray()
        value = np.asarray(value)
        if key in REQUIRED_KEYS or value.dtype.kind in "biuf":
            clean[key] = value
    validate_smpl_arrays(clean, str(dst))
    created = [f for f in Path(os.path.abspath(dst)).parents if not f.exists()]
    try:
        dst.parent.mkdir(parents=True, exist_ok=True)
        # np.savez would append ".npz" to other names; without overwrite, a dst that
        # appeared since the check above (another run) is kept, not replaced
        with atomic_write(dst, replace=overwrite) as handle:
            np.savez(handle, **clean)
    except BaseException as error:
        for folder in created:  # innermost first; only the empty ones this call made
            with contextlib.suppress(OSError):
                folder.rmdir()
        if isinstance(error, FileExistsError) and not overwrite:
            raise FileExistsError(
                f"dst: expected a new file, got {dst}, which did not exist when "
                "the conversion started but does now (another run wrote it?); it was kept "
                "and nothing was written: pass --overwrite to replace it") from None
        if isinstance(error, OSError):  # name dst, not the temporary file
            raise OSError(f"dst: cannot write {dst} ({error.strerror or error})") from error
        raise
    return dst
