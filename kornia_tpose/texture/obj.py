"""Loading a mesh's UV layout from a Wavefront ``.obj`` file.

A UV layout pairs each triangle of a mesh with three texture coordinates. Where
the surface is cut open to lie flat (the *seams*) one mesh vertex has several
texture coordinates, so an OBJ file indexes positions (``v``) and texture
coordinates (``vt``) separately: ``f 12/40 13/41 7/39``.

trimesh's loader cannot give both at once: by default it merges and reorders
vertices, and with ``process=False, maintain_order=True`` it keeps the vertex order
but stores one texture coordinate per vertex, losing the seams. The body model's
own vertex order is what every other part of the library indexes, so the ``f``
records are parsed here directly from the text (``v``, ``vt`` and ``f`` only;
normals, groups and materials are ignored).
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from kornia_tpose.core.display import dataclass_repr

__all__ = ["OBJFileError", "UVLayout", "layout_digest", "layout_source", "load_uv_obj"]


@dataclass(frozen=True)
class UVLayout:
    """A triangle mesh's UV layout, in the mesh's own vertex indexing.

    Attributes:
        uv: ``(T, 2)`` float64 texture coordinates ``(u, v)`` in ``[0, 1]``, origin at
            the bottom-left of the texture image, ``v`` up (the OBJ convention).
        uv_faces: ``(F, 3)`` int64: corner ``k`` of face ``f`` has texture coordinate
            ``uv[uv_faces[f, k]]``.
        faces: ``(F, 3)`` int64: corner ``k`` of face ``f`` is vertex ``faces[f, k]``
            of the mesh (0-based, in the file's ``v`` order).
        vertices: ``(N, 3)`` float64 vertex positions as stored in the file (the rest
            pose, usually).
    """

    __repr__ = dataclass_repr

    uv: np.ndarray
    uv_faces: np.ndarray
    faces: np.ndarray
    vertices: np.ndarray

    def digest(self) -> str:
        """A hash of ``uv``, ``uv_faces`` and ``faces`` (what an atlas depends on)."""
        return layout_digest(self.uv, self.uv_faces, self.faces)


def layout_digest(uv: np.ndarray, uv_faces: np.ndarray, faces: np.ndarray | None) -> str:
    """SHA-1 of a UV layout's arrays (float64 / int64 bytes), used as a cache key.

    Args:
        uv: ``(T, 2)`` texture coordinates (hashed as float64).
        uv_faces: ``(F, 3)`` indices into ``uv`` (hashed as int64).
        faces: ``(F, 3)`` mesh faces (hashed as int64), or ``None`` to leave them out.

    Returns:
        The hexadecimal SHA-1 digest.
    """
    h = hashlib.sha1()
    h.update(np.ascontiguousarray(uv, dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(uv_faces, dtype=np.int64).tobytes())
    if faces is not None:
        h.update(np.ascontiguousarray(faces, dtype=np.int64).tobytes())
    return h.hexdigest()


#: The file each UV layout was last read from, by :func:`layout_digest`: an atlas built
#: from a layout's arrays (:meth:`UVAtlas.from_arrays
#: <kornia_tpose.texture.atlas.UVAtlas.from_arrays>`) names that file in its errors.
_SOURCES: dict[str, str] = {}
_MAX_SOURCES = 64


def layout_source(digest: str) -> str | None:
    """The ``.obj`` file a layout of this digest was last read from by :func:`load_uv_obj`.

    ``None`` when no file of that layout was read in this process.

    Args:
        digest: a digest of :func:`layout_digest`.

    Returns:
        The file's path as a string, or ``None``.
    """
    return _SOURCES.get(digest)


class OBJFileError(ValueError):
    """An ``.obj`` file cannot be read as a UV layout; the message gives ``file:line``."""


def _index(token: str, count: int, kind: str, path: Path, lineno: int) -> int:
    """Turn a 1-based (or negative, relative) OBJ index into a 0-based one."""
    try:
        i = int(token)
    except ValueError:
        raise OBJFileError(
            f"path: {path}:{lineno}: expected an integer {kind} index, got {token!r}"
        ) from None
    j = i - 1 if i > 0 else count + i
    if i == 0 or not 0 <= j < count:
        raise OBJFileError(
            f"path: {path}:{lineno}: {kind} index {i} out of range (only {count} defined so far)"
        )
    return j


def _numbers(parts: list[str], least: int, most: int, what: str, path: Path,
             lineno: int) -> list[float]:
    """The numbers of a ``v`` / ``vt`` record: ``least`` to ``most`` finite floats."""
    values = parts[1:]
    if not least <= len(values) <= most:
        count = f"{least}" if least == most else f"{least} to {most}"
        raise OBJFileError(
            f"path: {path}:{lineno}: a '{parts[0]}' record needs {count} numbers ({what}), "
            f"got {len(values)}: {' '.join(parts)!r}"
        )
    out = []
    for token in values:
        try:
            value = float(token)
        except ValueError:
            raise OBJFileError(
                f"path: {path}:{lineno}: '{parts[0]}' expected numbers ({what}), got "
                f"{token!r}"
            ) from None
        if not math.isfinite(value):
            raise OBJFileError(
                f"path: {path}:{lineno}: '{parts[0]}' expected finite numbers ({what}), got "
                f"{token!r}"
            )
        out.append(value)
    return out


#: Slack on the ``[0, 1]`` range of texture coordinates (rounding in exporters).
_UV_SLACK = 1e-6


def load_uv_obj(path: str | Path) -> UVLayout:
    r"""Read the vertices, texture coordinates and faces of an ``.obj`` file.

    Polygons with more than three corners are split into a triangle fan
    ``(0, k, k + 1)``, the usual reading of OBJ polygons.

    Args:
        path: the ``.obj`` file. Every face corner must have a texture coordinate
            (``v/vt`` or ``v/vt/vn``).

    Returns:
        The :class:`UVLayout`, indices 0-based, in the file's vertex order. The file
        is remembered by the layout's digest (:func:`layout_source`), so that an atlas
        built from these arrays names it in its errors.

    Raises:
        OBJFileError: (a ``ValueError``) with ``file:line`` in the message, when a
            ``v`` record does not hold 3 (4, 6 or 7) finite numbers, a ``vt`` record
            2 (or 3) finite numbers in ``[0, 1]``, a face fewer than 3 corners or a
            corner without a texture coordinate, an index is not an integer or out of
            range, a line starts with something that is no OBJ statement (binary
            data), or the file has no faces.
        OSError: when the file cannot be read.

    Convention:
        ``uv`` is returned as written in the file: origin at the bottom-left of the
        texture image, ``v`` up. Face corners keep the file's order, so the winding
        (counter-clockwise seen from outside for SMPL) is preserved.

    Example:
        >>> import tempfile, os
        >>> text = "v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 0 1\nf 1/1 2/2 3/3\n"
        >>> with tempfile.TemporaryDirectory() as d:
        ...     p = os.path.join(d, "tri.obj")
        ...     _ = open(p, "w").write(text)
        ...     layout = load_uv_obj(p)
        >>> layout.faces.tolist(), layout.uv_faces.tolist()
        ([[0, 1, 2]], [[0, 1, 2]])
    """
    path = Path(path)
    vertices: list[list[float]] = []
    uv: list[list[float]] = []
    faces: list[list[int]] = []
    uv_faces: list[list[int]] = []
    with open(path, encoding="utf-8", errors="replace") as handle:
        for lineno, line in enumerate(handle, start=1):
            parts = line.split("#", 1)[0].split()
            if not parts:
                continue
            key = parts[0]
            if not (key.isascii() and key.isidentifier()):
                raise OBJFileError(
                    f"path: {path}:{lineno}: expected an OBJ statement (v, vt, f, vn, g, "
                    f"usemtl, ...), got {key!r}: not an OBJ text file?"
                )
            if key == "v":
                # x y z, an optional w, or x y z r g b (vertex colours)
                coords = _numbers(parts, 3, 7, "x y z [w] or x y z r g b", path, lineno)
                if len(coords) == 5:
                    raise OBJFileError(
                        f"path: {path}:{lineno}: a 'v' record needs 3, 4, 6 or 7 numbers, "
                        f"got 5: {' '.join(parts)!r}"
                    )
                vertices.append(coords[:3])
            elif key == "vt":
                coords = _numbers(parts, 2, 3, "u v [w]", path, lineno)[:2]
                if not all(-_UV_SLACK <= c <= 1 + _UV_SLACK for c in coords):
                    raise OBJFileError(
                        f"path: {path}:{lineno}: 'vt' expected texture coordinates in [0, 1] "
                        f"(one atlas, no tiling), got {coords}"
                    )
                uv.append([min(max(c, 0.0), 1.0) for c in coords])
            elif key == "f":
                corners = parts[1:]
                if len(corners) < 3:
                    raise OBJFileError(
                        f"path: {path}:{lineno}: a face needs at least 3 corners, got "
                        f"{len(corners)}"
                    )
                vi, ti = [], []
                for corner in corners:
                    fields = corner.split("/")
                    if len(fields) < 2 or fields[1] == "":
                        raise OBJFileError(
                            f"path: {path}:{lineno}: face corner {corner!r} has no texture "
                            "coordinate (expected v/vt or v/vt/vn)"
                        )
                    vi.append(_index(fields[0], len(vertices), "vertex", path, lineno))
                    ti.append(_index(fields[1], len(uv), "texture coordinate", path, lineno))
                for k in range(1, len(corners) - 1):
                    faces.append([vi[0], vi[k], vi[k + 1]])
                    uv_faces.append([ti[0], ti[k], ti[k + 1]])
    if not faces:
        raise OBJFileError(f"path: {path}: expected at least one face ('f' record), found none")
    layout = UVLayout(
        uv=np.asarray(uv, dtype=np.float64).reshape(-1, 2),
        uv_faces=np.asarray(uv_faces, dtype=np.int64),
        faces=np.asarray(faces, dtype=np.int64),
        vertices=np.asarray(vertices, dtype=np.float64).reshape(-1, 3),
    )
    digest = layout.digest()
    _SOURCES.pop(digest, None)  # the latest file last, the oldest dropped first
    _SOURCES[digest] = str(path)
    while len(_SOURCES) > _MAX_SOURCES:
        del _SOURCES[next(iter(_SOURCES))]
    return layout
