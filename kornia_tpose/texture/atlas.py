"""The UV texel atlas: which surface point each texel of a texture map shows.

For a texture resolution ``R``, the atlas stores, for every texel of an ``R x R``
texture map, the mesh face whose UV triangle contains the texel centre and the
texel's barycentric coordinates in that triangle. Barycentric coordinates are
invariant under the affine map between a face's UV triangle and its 3D triangle,
so the texel's 3D point on any posed mesh is ``sum_k bary[k] * V[faces[f, k]]``.

The atlas is built by rasterizing the UV triangles in texture space with the
library's rasterizer (:func:`kornia_tpose.render.rasterize.rasterize`); seams are
handled by rasterizing texture-coordinate triangles (``uv_faces``), whose corners
map to mesh vertices through ``faces``, so a vertex on a seam appears in several
UV charts. It depends only on the layout and ``R``: it is cached in memory (keyed on
a hash of the layout and ``R``) and can be saved to / loaded from an ``.npz`` file.
"""

from __future__ import annotations

import os
import zipfile
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch

from kornia_tpose.core.check import (
    ShapeError,
    check_faces,
    check_finite,
    check_shape,
    is_index,
)
from kornia_tpose.core.display import dataclass_repr
from kornia_tpose.texture.obj import UVLayout, layout_digest, layout_source, load_uv_obj

__all__ = ["UVAtlas", "uv_to_texel", "clear_atlas_cache"]

_CACHE: dict[tuple[str, int], UVAtlas] = {}


def _as_array(values: object, name: str) -> np.ndarray:
    if isinstance(values, torch.Tensor):
        return values.detach().cpu().numpy()
    try:
        return np.asarray(values)
    except (TypeError, ValueError) as error:
        raise TypeError(f"{name}: expected an array, got {type(values).__name__}") from error


def _index_tensor(values: object, name: str) -> torch.Tensor:
    """``values`` as an int64 tensor, refusing non-integer dtypes (no silent truncation)."""
    array = _as_array(values, name)
    if array.dtype.kind not in "iu" and not (array.size == 0 and array.dtype.kind == "f"):
        raise TypeError(
            f"{name}: expected integer indices (an integer dtype), got an array of "
            f"{array.dtype}"
        )
    return torch.as_tensor(array.astype(np.int64))


def _real_array(values: object, name: str) -> np.ndarray:
    """``values`` as float64, refusing what is not real numbers (strings, complex, bool)."""
    array = _as_array(values, name)
    if array.dtype.kind not in "iuf":
        raise TypeError(f"{name}: expected real numbers, got an array of {array.dtype}")
    return array.astype(np.float64)


def _face_mismatch(given: np.ndarray, layout: np.ndarray, name: str) -> str:
    """Why the ``(F, 3)`` faces ``given`` are not the layout's (same count): the first one."""
    differ = np.flatnonzero((given != layout).any(axis=1))
    i = int(differ[0])
    g, expected = given[i].tolist(), layout[i].tolist()
    rotated = ((given == np.roll(layout, -1, axis=1)).all(axis=1)
               | (given == np.roll(layout, -2, axis=1)).all(axis=1))
    if rotated[i]:
        why = ("the same triangle with its corners rotated, so each corner's texture "
               "coordinate would go to another vertex"
               + ("; every differing face is so rotated" if rotated[differ].all() else "")
               + ": write the .obj's faces with the model's corner order")
    elif sorted(g) == sorted(expected):
        why = "the same vertices in the opposite winding"
    else:
        def canonical(face: np.ndarray) -> tuple[int, ...]:
            k = int(np.argmin(face))
            return tuple(int(v) for v in np.roll(face, -k))

        where = {canonical(f): k for k, f in enumerate(layout)}
        j = where.get(canonical(given[i]))
        why = (f"the layout has that triangle as its face {j}: the faces are in another "
               "order; write the .obj's faces in the model's order" if j is not None
               else "a triangle the layout does not have")
    return (f"faces: expected the faces of {name}, in the same order with the same corner "
            f"order (the atlas weighs their corners); {len(differ)} of {len(given)} faces "
            f"differ, the first is face {i}: {g} given, {expected} in the layout ({why})")


def uv_to_texel(uv: torch.Tensor, resolution: int) -> torch.Tensor:
    """Map UV coordinates to texel coordinates ``(col, row)`` of an ``R x R`` map.

    Args:
        uv: ``(..., 2)`` texture coordinates ``(u, v)``.
        resolution: the texture map's side ``R``.

    Returns:
        ``(..., 2)`` continuous texel coordinates ``(x, y) = (col, row)``; integer
        values are texel centres.

    Raises:
        TypeError: when ``uv`` is not a tensor.
        ShapeError: when the last dimension of ``uv`` is not 2.

    Convention:
        UV origin at the bottom-left of the texture, ``v`` up; texture maps are
        stored with row 0 at the top. Texel ``(row, col)`` has its centre at
        ``u = (col + 0.5) / R``, ``v = 1 - (row + 0.5) / R``, hence
        ``x = u * R - 0.5`` and ``y = (1 - v) * R - 0.5`` (the same pixel-centre
        convention as images, see the conventions page).

    Example:
        >>> uv_to_texel(torch.tensor([[0.125, 0.875]]), 4)
        tensor([[0., 0.]])
    """
    check_shape(uv, ["*", 2], "uv")
    x = uv[..., 0] * resolution - 0.5
    y = (1.0 - uv[..., 1]) * resolution - 0.5
    return torch.stack([x, y], dim=-1)


def clear_atlas_cache() -> None:
    """Empty the in-memory atlas cache."""
    _CACHE.clear()


@dataclass
class UVAtlas:
    """Per-texel face index and barycentric coordinates of a UV layout.

    ``face_index[row, col] = f`` means the centre of texel ``(row, col)`` lies in
    the UV triangle of face ``f``; ``-1`` means no surface (outside every chart).
    ``bary[row, col, k]`` is the weight of corner ``k`` of that face (the vertex
    ``faces[f, k]`` of the body model), zero where ``face_index`` is ``-1``.

    Attributes:
        face_index: ``(R, R)`` int64 face per texel, ``-1`` for none.
        bary: ``(R, R, 3)`` float64 barycentric coordinates w.r.t. the face's vertex
            order.
        valid: ``(R, R)`` bool, ``face_index >= 0``.
        resolution: ``R``.
        num_faces: ``F``, the number of faces of the layout (checked against the
            faces the atlas is used with).
        digest: the layout hash the atlas was built from.
        faces: ``(F, 3)`` int64 the layout's mesh faces when it was built with them
            (``None`` otherwise); the faces the atlas is used with must then be these,
            in the same order with the same corner order (:meth:`check_faces`).
        source: the file the layout (or the atlas) was read from, named in the
            errors; ``""`` when unknown.

    Convention:
        Row 0 is the top of the texture (``v`` near 1); see :func:`uv_to_texel`.
    """

    __repr__ = dataclass_repr

    face_index: torch.Tensor
    bary: torch.Tensor
    valid: torch.Tensor
    resolution: int
    num_faces: int
    digest: str = ""
    faces: torch.Tensor | None = None
    source: str = ""

    @classmethod
    def from_arrays(
        cls,
        uv: np.ndarray | torch.Tensor,
        uv_faces: np.ndarray | torch.Tensor,
        resolution: int,
        *,
        faces: np.ndarray | torch.Tensor | None = None,
        cache: bool = True,
        source: str | os.PathLike[str] | None = None,
    ) -> UVAtlas:
        """Build (or fetch from the cache) the atlas of a UV layout.

        Args:
            uv: ``(T, 2)`` finite texture coordinates in ``[0, 1]``, ``v`` up.
            uv_faces: ``(F, 3)`` integer indices into ``uv`` (an integer dtype), face
                order and corner order those of the mesh's ``faces``.
            resolution: the texture side ``R``, an int (Python or numpy; 64 to 512 in
                practice; any ``R >= 1``).
            faces: optional ``(F, 3)`` integer mesh faces of the layout: kept (the
                faces the atlas is used with must then be these, see
                :meth:`check_faces`) and hashed into the cache key.
            cache: look up / store the result in the in-memory cache.
            source: the file the layout comes from, named in the errors; by default
                the ``.obj`` file :func:`~kornia_tpose.texture.obj.load_uv_obj` last
                read this layout from, if any.

        Returns:
            The :class:`UVAtlas` (shared with the cache when ``cache``; do not modify).

        Raises:
            TypeError: on faces or UV faces of a non-integer dtype (float indices are
                not rounded) or UV coordinates that are not real numbers.
            ShapeError: on arrays of the wrong shape.
            ValueError: on a ``resolution`` that is no positive int and on UV faces
                out of range.
            ValueCheckError: on non-finite UV coordinates (a value check, see
                :mod:`kornia_tpose.core.check`).

        Example:
            >>> uv = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
            >>> atlas = UVAtlas.from_arrays(uv, np.array([[0, 1, 2]]), 4)
            >>> atlas.valid.int()
            tensor([[1, 0, 0, 0],
                    [1, 1, 0, 0],
                    [1, 1, 1, 0],
                    [1, 1, 1, 1]], dtype=torch.int32)
        """
        uv_t = torch.as_tensor(_real_array(uv, "uv"))
        uv_faces_t = _index_tensor(uv_faces, "uv_faces")
        check_shape(uv_t, ["T", 2], "uv")
        dims = check_shape(uv_faces_t, ["F", 3], "uv_faces")
        faces_np = None
        if faces is not None:
            faces_t = _index_tensor(faces, "faces")
            check_shape(faces_t, ["F", 3], "faces", dims)
            faces_np = faces_t.numpy()
        if not is_index(resolution) or resolution < 1:
            raise ValueError(f"resolution: expected a positive int, got {resolution!r}")
        resolution = int(resolution)
        # Value check: a NaN texture coordinate drops its faces from the atlas silently.
        check_finite(uv_t, "uv")
        check_faces(uv_faces_t, uv_t.shape[0], "uv_faces")
        digest = layout_digest(uv_t.numpy(), uv_faces_t.numpy(), faces_np)
        key = (digest, resolution)
        source = os.fspath(source) if source is not None else layout_source(digest) or ""
        if cache and key in _CACHE:
            atlas = _CACHE[key]
            # the same arrays read from another file: the tensors shared, that file named
            return atlas if atlas.source == source else replace(atlas, source=source)
        atlas = cls._build(uv_t, uv_faces_t, resolution, digest)
        if faces_np is not None:
            atlas.faces = torch.from_numpy(faces_np.copy())
        atlas.source = source
        if cache:
            _CACHE[key] = atlas
        return atlas

    @classmethod
    def from_layout(cls, layout: UVLayout, resolution: int, *, cache: bool = True) -> UVAtlas:
        """The atlas of a :class:`~kornia_tpose.texture.obj.UVLayout` (built or from the cache).

        :meth:`from_arrays` of the layout's ``uv``, ``uv_faces`` and mesh ``faces``:
        the atlas then refuses faces other than the layout's (:meth:`check_faces`).

        Args:
            layout: the :class:`~kornia_tpose.texture.obj.UVLayout` (as
                :func:`~kornia_tpose.texture.obj.load_uv_obj` reads it, or the second
                value of :func:`~kornia_tpose.training.bodies.load_body`).
            resolution: the texture side ``R``, a positive int.
            cache: look up / store the result in the in-memory cache.

        Returns:
            The :class:`UVAtlas` (shared with the cache when ``cache``; do not modify),
            naming in its errors the ``.obj`` file the layout was read from, if any.

        Raises:
            TypeError: on a ``layout`` that is not a ``UVLayout``; otherwise as
                :meth:`from_arrays`.

        Example:
            >>> layout = UVLayout(uv=np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]),
            ...                   uv_faces=np.array([[0, 1, 2]]), faces=np.array([[0, 1, 2]]),
            ...                   vertices=np.zeros((3, 3)))
            >>> atlas = UVAtlas.from_layout(layout, 4)
            >>> atlas.resolution, int(atlas.valid.sum()), atlas.faces.tolist()
            (4, 10, [[0, 1, 2]])
        """
        if not isinstance(layout, UVLayout):
            raise TypeError(f"layout: expected a UVLayout (kornia_tpose.texture.obj."
                            f"load_uv_obj(path)), got {type(layout).__name__}")
        return cls.from_arrays(layout.uv, layout.uv_faces, resolution, faces=layout.faces,
                               cache=cache)

    @classmethod
    def from_obj(cls, path: str | Path, resolution: int, *, cache: bool = True) -> UVAtlas:
        """Build the atlas of an ``.obj`` file's UV layout.

        The file is read by :func:`~kornia_tpose.texture.obj.load_uv_obj`.

        Args:
            path: the ``.obj`` file; every face corner must have a texture coordinate.
            resolution: the texture side ``R``, a positive int.
            cache: look up / store the result in the in-memory cache.

        Returns:
            The :class:`UVAtlas` (shared with the cache when ``cache``; do not modify),
            naming ``path`` in its errors.

        Raises:
            OBJFileError: (a ``ValueError``) when the file cannot be read as a UV
                layout (see :func:`~kornia_tpose.texture.obj.load_uv_obj`).
            OSError: when the file cannot be read.
            ValueError: on a ``resolution`` that is no positive int.
        """
        layout = load_uv_obj(path)
        return cls.from_arrays(
            layout.uv, layout.uv_faces, resolution, faces=layout.faces, cache=cache,
            source=path,
        )

    @classmethod
    def _build(
        cls, uv: torch.Tensor, uv_faces: torch.Tensor, resolution: int, digest: str
    ) -> UVAtlas:
        from kornia_tpose.render.rasterize import rasterize

        texel = uv_to_texel(uv, resolution)
        screen = torch.cat([texel, torch.zeros_like(texel[:, :1])], dim=-1)[None]
        fragments = rasterize(screen, uv_faces, (resolution, resolution))
        face_index = fragments.pix_to_face[0].clone()
        valid = face_index >= 0
        bary = torch.where(valid[..., None], fragments.bary[0], 0.0).to(torch.float64)
        return cls(face_index, bary, valid, resolution, int(uv_faces.shape[0]), digest)

    def _layout_name(self) -> str:
        return f"the UV layout of {self.source}" if self.source else "the atlas's layout"

    def check_faces(self, faces: torch.Tensor) -> None:
        """Refuse ``faces`` that are not the faces of the atlas's layout.

        The atlas's barycentric coordinates weigh the corners of the layout's faces:
        used with other faces they would put each texel on another triangle (faces in
        another order) or give a corner's weight to another vertex (corners rotated),
        silently. So ``faces`` must have the layout's face count and, when the atlas
        was built with the layout's faces (``faces``), be those faces in the same
        order with the same corner order.

        Args:
            faces: ``(F, 3)`` the mesh faces the atlas is to be used with.

        Raises:
            TypeError: when ``faces`` is not a tensor.
            ShapeError: (:class:`~kornia_tpose.core.check.ShapeError`) when ``faces`` is
                not ``(F, 3)`` or has another face count than the layout.
            ValueError: on other faces, naming the layout's file (``source``),
                how many faces differ and the first one (corners rotated, winding
                reversed, found at another index, or not in the layout).
        """
        check_shape(faces, ["F", 3], "faces")
        if faces.shape[0] != self.num_faces:
            raise ShapeError(
                f"faces: expected ({self.num_faces}, 3) to match {self._layout_name()}, "
                f"got {tuple(faces.shape)}"
            )
        if self.faces is None:
            return
        given = faces.detach().to("cpu", torch.int64)
        if not torch.equal(given, self.faces):
            raise ValueError(_face_mismatch(given.numpy(), self.faces.numpy(),
                                            self._layout_name()))

    def texels(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """The valid texels: flat indices ``(M,)``, faces ``(M,)`` and bary ``(M, 3)``."""
        flat = torch.nonzero(self.valid.reshape(-1), as_tuple=True)[0]
        return flat, self.face_index.reshape(-1)[flat], self.bary.reshape(-1, 3)[flat]

    def save(self, path: str | Path) -> Path:
        """Write the atlas in the ``.npz`` format to ``path``, exactly that path.

        Args:
            path: the file to write (``atlas.npz`` by habit; any other name is kept as
                given, where ``numpy.savez`` would append ``.npz``, so that
                :meth:`load` reads the same path).

        Returns:
            The path written.

        Raises:
            ValueError: on a path that is a folder.
        """
        path = Path(path)
        if path.is_dir():
            raise ValueError(f"path: expected the .npz file to write, got {path}, which is a "
                             "folder")
        arrays = {
            "face_index": self.face_index.cpu().numpy(),
            "bary": self.bary.cpu().numpy(),
            "resolution": np.int64(self.resolution),
            "num_faces": np.int64(self.num_faces),
            "digest": np.str_(self.digest),
        }
        if self.faces is not None:
            arrays["faces"] = self.faces.cpu().numpy()
        with open(path, "wb") as handle:  # a file object: no extension appended
            np.savez_compressed(handle, **arrays)
        return path

    @classmethod
    def load(cls, path: str | Path) -> UVAtlas:
        """Read an atlas written by :meth:`save`.

        Args:
            path: the ``.npz`` file.

        Returns:
            The :class:`UVAtlas`, naming ``path`` in its errors.

        Raises:
            FileNotFoundError: the file does not exist.
            ValueError: naming the file, when it is no readable ``.npz`` (truncated,
                corrupt, another format), holds pickled objects, or lacks an array of
                an atlas or holds one of the wrong shape or kind.
        """
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"path: atlas file {path} does not exist"
                                    + (" (it is a folder)" if path.is_dir() else ""))
        try:
            with np.load(path, allow_pickle=False) as data:
                missing = [k for k in ("face_index", "bary", "resolution", "num_faces",
                                       "digest") if k not in data.files]
                if missing:
                    raise ValueError(f"missing {missing} (found {sorted(data.files)})")
                face_index = _index_tensor(data["face_index"], "face_index")
                bary = torch.as_tensor(_real_array(data["bary"], "bary"))
                resolution = data["resolution"]
                num_faces = data["num_faces"]
                digest = str(data["digest"])
                faces = (_index_tensor(data["faces"], "faces") if "faces" in data.files
                         else None)
                if not (resolution.shape == () and is_index(resolution.item())
                        and resolution > 0 and num_faces.shape == ()
                        and is_index(num_faces.item()) and num_faces >= 0):
                    raise ValueError(f"expected a positive int resolution and an int face "
                                     f"count, got {resolution!r} and {num_faces!r}")
                resolution, num_faces = int(resolution), int(num_faces)
                check_shape(face_index, [resolution, resolution], "face_index")
                check_shape(bary, [resolution, resolution, 3], "bary")
                if faces is not None:
                    check_shape(faces, [num_faces, 3], "faces")
        except (OSError, EOFError, zipfile.BadZipFile, ValueError, TypeError, KeyError) as err:
            raise ValueError(f"path: {path} is not a readable atlas file written by "
                             f"UVAtlas.save ({type(err).__name__}: {err})") from None
        return cls(face_index, bary, face_index >= 0, resolution, num_faces, digest, faces,
                   str(path))
