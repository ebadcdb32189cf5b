"""Products with a constant matrix, pre-packed for MKL's GEMM on the CPU.

A GEMM first copies ("packs") its right operand into the blocked layout of its
kernels: for the body models' blend-shape product, ``(B, K) x (K, 3N)`` with a
``K x 3N`` matrix of 18 MB and a batch of a few dozen rows, the packing is a large
part of the work on every call. MKL can pack a constant operand once
(``cblas_sgemm_pack``, reached through PyTorch's ``torch.ops.mkl`` operators, the ones
``torch.compile`` uses for frozen linear layers); the product with the packed matrix
gives the same values, bit for bit, 12-30% faster for 8 to 512 rows (measured on a
2-core AVX-512 machine), and no faster for one or two rows.

:class:`PackedRightOperand` keeps such packs for the batch sizes last used (MKL's
packed layout is specific to the number of rows), made from the second call with a
batch size on (a one-off call does not pay the packing: 27 ms, some eight products, at
SMPL's size), and only where they apply: float32 on the CPU, a PyTorch built with MKL,
outside ``torch.compile``, ``torch.jit`` tracing and ``torch.func`` transforms, and a
matrix that does not require a gradient and is no inference tensor. Anywhere else the
product is the plain ``x @ matrix``. Each pack holds a copy of the matrix (about its
size in memory).
"""

from __future__ import annotations

import threading
import weakref
from collections import OrderedDict

import torch

from kornia_tpose.kernels._capture import capture_active

#: Fewer rows than this gain nothing from a pack (measured: 1 and 2 rows).
MIN_PACKED_ROWS = 4


def mkl_packing_available() -> bool:
    """Whether this PyTorch has MKL's packed GEMM operators (x86 builds with MKL)."""
    if not torch.backends.mkl.is_available():
        return False
    try:
        torch.ops.mkl._mkl_reorder_linear_weight  # noqa: B018 (resolves the operator)
        torch.ops.mkl._mkl_linear  # noqa: B018
    except (AttributeError, RuntimeError):
        return False
    return True


_AVAILABLE = mkl_packing_available()


class _PackedProduct(torch.autograd.Function):
    """``x @ matrix`` with ``matrix`` pre-packed; the backward is ``grad @ matrix.T``."""

    @staticmethod
    def forward(ctx, x, matrix, packed):  # noqa: ANN001, ANN205, D102
        ctx.save_for_backward(matrix)
        return torch.ops.mkl._mkl_linear(x, packed, matrix.t(), None, x.shape[0])

    @staticmethod
    def backward(ctx, grad):  # noqa: ANN001, ANN205, D102
        (matrix,) = ctx.saved_tensors
        return grad @ matrix.t(), None, None


class PackedRightOperand:
    """The product ``x @ matrix`` of batches ``x (B, K)`` with a constant ``matrix (K, M)``.

    Holds MKL packs of ``matrix`` for up to ``capacity`` batch sizes (see the module
    docstring for when they are used). A pack is remade when ``matrix`` changes: another
    tensor object (``.to()``, a new buffer: packs are tied to the tensor itself, not to
    its address, which a new tensor may reuse), or the same one written in place by an
    operation that bumps its version counter (``load_state_dict`` included). A write that
    bypasses the version counter (through ``.data``, numpy, ``gradcheck``'s perturbations)
    is not seen: the packs keep the old values until :meth:`clear`. An inference tensor
    (made under ``torch.inference_mode()``: no version counter) is never packed, its
    product is the plain one. Copies and pickles of the owner start with no packs (MKL's
    packed data cannot be copied).

    Args:
        capacity: batch sizes whose packs are kept (the least recently used one goes).

    Example:
        >>> import torch
        >>> product = PackedRightOperand()
        >>> matrix, x = torch.randn(5, 7), torch.randn(8, 5)
        >>> all(torch.allclose(product(x, matrix), x @ matrix) for _ in range(3))
        True
    """

    def __init__(self, capacity: int = 2) -> None:
        if capacity < 1:
            raise ValueError(f"capacity: expected at least 1, got {capacity}")
        self.capacity = capacity
        self._packs: OrderedDict[int, tuple[weakref.ref, tuple, torch.Tensor]] = OrderedDict()
        self._seen: set[int] = set()
        self._lock = threading.Lock()

    def __call__(self, x: torch.Tensor, matrix: torch.Tensor) -> torch.Tensor:
        """``x @ matrix`` for ``x`` ``(B, K)`` and ``matrix`` ``(K, M)``."""
        packed = self._pack_for(x, matrix)
        if packed is None:
            return x @ matrix
        return _PackedProduct.apply(x, matrix, packed)

    def _pack_for(self, x: torch.Tensor, matrix: torch.Tensor) -> torch.Tensor | None:
        if not (
            _AVAILABLE
            and x.dim() == 2
            and matrix.dim() == 2
            and x.shape[0] >= MIN_PACKED_ROWS
            and x.shape[1] == matrix.shape[0]
            and x.dtype == matrix.dtype == torch.float32
            and x.device.type == matrix.device.type == "cpu"
            and x.layout == matrix.layout == torch.strided
            and not matrix.requires_grad
            and not matrix.is_inference()  # no version counter: see the class docstring
            and not capture_active()
        ):
            return None
        rows = int(x.shape[0])
        key = (matrix.data_ptr(), matrix._version, tuple(matrix.shape), matrix.stride())
        with self._lock:
            entry = self._packs.get(rows)
            if entry is not None and entry[0]() is matrix and entry[1] == key:
                self._packs.move_to_end(rows)
                return entry[2]
            if rows not in self._seen:  # a first call with this batch size: no pack yet
                self._seen.add(rows)
                return None
            packed = torch.ops.mkl._mkl_reorder_linear_weight(matrix.t(), rows)
            self._packs[rows] = (weakref.ref(matrix), key, packed)
            self._packs.move_to_end(rows)
            while len(self._packs) > self.capacity:
                self._packs.popitem(last=False)
            return packed

    def clear(self) -> None:
        """Drop every pack (their memory is freed): after a write the version misses."""
        with self._lock:
            self._packs.clear()
            self._seen.clear()

    def __deepcopy__(self, memo: dict) -> PackedRightOperand:
        return PackedRightOperand(self.capacity)

    def __getstate__(self) -> dict:
        return {"capacity": self.capacity}

    def __setstate__(self, state: dict) -> None:
        self.__init__(state["capacity"])

    def __repr__(self) -> str:
        return f"PackedRightOperand(capacity={self.capacity}, packed_batches={list(self._packs)})"
