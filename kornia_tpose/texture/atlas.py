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

from dataclasses import dataclass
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
from kornia_tpose.texture.obj import layout_digest, load_uv_obj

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


def uv_to_texel(uv: torch.Tensor, resolution: int) -> torch.Tensor:
    """Map UV coordinates to texel coordinates ``(col, row)`` of an ``R x R`` map.

    Args:
        uv: ``(..., 2)`` texture coordinates ``(u, v)``.
        resolution: the texture map's side ``R``.

    Returns:
        ``(..., 2)`` continuous texel coordinates ``(x, y) = (col, row)``; integer
        values are texel centres.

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

    Convention:
        Row 0 is the top of the texture (``v`` near 1); see :func:`uv_to_texel`.
    """

    face_index: torch.Tensor
    bary: torch.Tensor
    valid: torch.Tensor
    resolution: int
    num_faces: int
    digest: str = ""

    @classmethod
    def from_arrays(
        cls,
        uv: np.ndarray | torch.Tensor,
        uv_faces: np.ndarray | torch.Tensor,
        resolution: int,
        *,
        faces: np.ndarray | torch.Tensor | None = None,
        cache: bool = True,
    ) -> UVAtlas:
        """Build (or fetch from the cache) the atlas of a UV layout.

        Args:
            uv: ``(T, 2)`` finite texture coordinates in ``[0, 1]``, ``v`` up.
            uv_faces: ``(F, 3)`` integer indices into ``uv`` (an integer dtype), face
                order and corner order those of the mesh's ``faces``.
            resolution: the texture side ``R``, an int (Python or numpy; 64 to 512 in
                practice; any ``R >= 1``).
            faces: optional ``(F, 3)`` integer mesh faces; only checked against
                ``uv_faces`` and hashed into the cache key.
            cache: look up / store the result in the in-memory cache.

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
        if cache and key in _CACHE:
            return _CACHE[key]
        atlas = cls._build(uv_t, uv_faces_t, resolution, digest)
        if cache:
            _CACHE[key] = atlas
        return atlas

    @classmethod
    def from_obj(cls, path: str | Path, resolution: int, *, cache: bool = True) -> UVAtlas:
        """Build the atlas of an ``.obj`` file's UV layout.

        The file is read by :func:`~kornia_tpose.texture.obj.load_uv_obj`.
        """
        layout = load_uv_obj(path)
        return cls.from_arrays(
            layout.uv, layout.uv_faces, resolution, faces=layout.faces, cache=cache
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

    def check_faces(self, faces: torch.Tensor) -> None:
        """Refuse ``faces`` without the atlas's face count.

        Raises:
            ShapeError: (:class:`~kornia_tpose.core.check.ShapeError`) on another count.
        """
        check_shape(faces, ["F", 3], "faces")
        if faces.shape[0] != self.num_faces:
            raise ShapeError(
                f"faces: expected ({self.num_faces}, 3) to match the atlas's layout, "
                f"got {tuple(faces.shape)}"
            )

    def texels(self) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """The valid texels: flat indices ``(M,)``, faces ``(M,)`` and bary ``(M, 3)``."""
        flat = torch.nonzero(self.valid.reshape(-1), as_tuple=True)[0]
        return flat, self.face_index.reshape(-1)[flat], self.bary.reshape(-1, 3)[flat]

    def save(self, path: str | Path) -> None:
        """Write the atlas to an ``.npz`` file."""
        np.savez_compressed(
            path,
            face_index=self.face_index.cpu().numpy(),
            bary=self.bary.cpu().numpy(),
            resolution=np.int64(self.resolution),
            num_faces=np.int64(self.num_faces),
            digest=np.str_(self.digest),
        )

    @classmethod
    def load(cls, path: str | Path) -> UVAtlas:
        """Read an atlas written by :meth:`save`."""
        with np.load(path) as data:
            face_index = torch.from_numpy(data["face_index"]).to(torch.int64)
            bary = torch.from_numpy(data["bary"]).to(torch.float64)
            resolution = int(data["resolution"])
            num_faces = int(data["num_faces"])
            digest = str(data["digest"])
        check_shape(face_index, [resolution, resolution], "face_index")
        check_shape(bary, [resolution, resolution, 3], "bary")
        return cls(face_index, bary, face_index >= 0, resolution, num_faces, digest)
