"""What the kernels keep between calls for one body model."""

from __future__ import annotations

import threading
import weakref

import torch

from kornia_tpose.kernels._capture import capture_active
from kornia_tpose.kernels._dense import offset_basis
from kornia_tpose.kernels._native import FusedSkinning
from kornia_tpose.kernels._packed import PackedRightOperand

__all__ = ["KernelCache"]


class KernelCache:
    """The state the kernels keep for one body model: a body owns one beside its buffers.

    It holds MKL packs of the blend-shape matrix for the batch sizes in use (see
    :func:`~kornia_tpose.kernels.blend_product`), the nonzero skinning weights of the
    native kernel and the basis of the placement offsets (see
    :func:`~kornia_tpose.kernels.skin_and_place`). Each entry is tied to the tensor it was
    made from and remade when that tensor is another object (``.to()``, a new buffer) or
    was changed in place; nothing here changes a result, only how fast it comes. Copies
    and pickles start empty.

    Example:
        >>> import torch
        >>> from kornia_tpose.kernels import blend_product
        >>> cache = KernelCache()
        >>> x, matrix = torch.randn(8, 5), torch.randn(5, 7)
        >>> torch.allclose(blend_product(x, matrix, cache=cache), x @ matrix)
        True
    """

    def __init__(self) -> None:
        self._packs = PackedRightOperand()
        self._skinning = FusedSkinning()
        self._basis: tuple[weakref.ref, tuple, torch.Tensor] | None = None
        self._lock = threading.Lock()

    def offset_basis(self, weight_sums: torch.Tensor) -> torch.Tensor:
        """The ``(6, 3 * N)`` placement basis of ``weight_sums`` ``(N,)``, kept between calls.

        Kept only for a tensor that needs no gradient, outside graph capture and function
        transforms; otherwise made anew.
        """
        if weight_sums.requires_grad or capture_active():
            return offset_basis(weight_sums)
        owner = weight_sums if weight_sums._base is None else weight_sums._base
        key = (weight_sums.data_ptr(), weight_sums._version, tuple(weight_sums.shape),
               weight_sums.stride(), weight_sums.dtype, weight_sums.device)
        with self._lock:
            entry = self._basis
            if entry is not None and entry[0]() is owner and entry[1] == key:
                return entry[2]
        with torch.inference_mode(False), torch.no_grad():
            basis = offset_basis(weight_sums)
        with self._lock:
            self._basis = (weakref.ref(owner), key, basis)
        return basis

    def clear(self) -> None:
        """Drop everything kept (the memory of the packs is freed)."""
        self._packs.clear()
        self._skinning = FusedSkinning()
        with self._lock:
            self._basis = None

    def __deepcopy__(self, memo: dict) -> KernelCache:
        return KernelCache()

    def __getstate__(self) -> dict:
        return {}

    def __setstate__(self, state: dict) -> None:
        self.__init__()

    def __repr__(self) -> str:
        return f"KernelCache(packs={self._packs!r}, skinning={self._skinning!r})"
