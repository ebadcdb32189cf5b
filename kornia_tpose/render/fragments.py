"""The per-pixel result of rasterization."""

from __future__ import annotations

from dataclasses import dataclass

import torch

from kornia_tpose.core.display import dataclass_repr

__all__ = ["Fragments"]


@dataclass
class Fragments:
    """What the rasterizer found at every pixel: the nearest face, where on it, how far.

    ``pix_to_face[b, y, x] = f`` means face ``f`` (a row of ``faces``) is the nearest face
    of mesh ``b`` whose interior or boundary contains the centre of pixel (row ``y``,
    column ``x``); ``-1`` means background (no face covers that centre).

    Attributes:
        pix_to_face: ``(B, H, W)`` ``int64``, the nearest face's index or ``-1``.
        bary: ``(B, H, W, 3)`` barycentric coordinates of the pixel centre on that face,
            with respect to the face's own vertex order (``faces[f, 0]``, ``faces[f, 1]``,
            ``faces[f, 2]``); they sum to one. Perspective-correct when the rasterizer ran
            with ``perspective=True``. Zero on background pixels.
        zbuf: ``(B, H, W)`` the interpolated depth of the nearest face at the pixel centre
            (camera z for perspective rasterization, the screen depth otherwise);
            ``+inf`` on background pixels.
        num_faces: ``F``, the number of faces that were rasterized (the rows of
            ``faces``), which per-face attributes interpolated on these fragments must
            have; ``None`` when unknown (fragments built by hand), where
            :func:`~kornia_tpose.render.interpolate_face_attributes` checks the largest
            face index instead.
    """

    __repr__ = dataclass_repr

    pix_to_face: torch.Tensor
    bary: torch.Tensor
    zbuf: torch.Tensor
    num_faces: int | None = None

    @property
    def mask(self) -> torch.Tensor:
        """``(B, H, W)`` ``bool``: whether a face covers the pixel (``pix_to_face >= 0``)."""
        return self.pix_to_face >= 0
