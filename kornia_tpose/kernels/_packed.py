"""Products with a constant matrix, with the matrix pre-packed, on the CPU.

A GEMM first copies ("packs") its right operand into the blocked layout of its
kernels: for the body models' blend-shape product, ``(B, K) x (K, 3N)`` with a
``K x 3N`` matrix of 18 MB and a batch of a few dozen rows, the packing is a large
part of the work on every call. :class:`PackedRightOperand` packs the constant matrix
once and keeps the pack, in one of two ways chosen by the CPU (:func:`blend_path`):

* **native panels** (x86-64 CPUs with AVX2 + FMA and without AVX-512F, the native
  kernel ``kornia_tpose.kernels._blend`` built): the matrix in panels of 16 columns and
  a register-blocked AVX2 kernel on the caller's OpenMP team (see ``_blend.c``). One
  pack serves every batch size, made on the first call. On the 2-core AMD EPYC
  measured (Zen 3, no AVX-512), SMPL's product at batch 64 takes 3.6 ms against 6.5-8.9
  ms for MKL's GEMM, packed or not (about 160 GFLOP/s, MKL's own rate for a square
  1024 product on this machine, against 55-65): MKL's kernels for a few dozen rows fall
  far short of its peak there. Each entry is the sum over the matrix's rows in order,
  one FMA per term, so the values equal the plain product's up to float32 rounding
  (not bit for bit) and a row's values do not depend on the batch it is in, nor on the
  number of threads.
* **MKL packs** (elsewhere with a PyTorch built with MKL: AVX-512 CPUs among them, where
  MKL's AVX-512 kernels run): ``cblas_sgemm_pack``, reached through PyTorch's
  ``torch.ops.mkl`` operators (the ones ``torch.compile`` uses for frozen linear
  layers), which gives the plain product's values bit for bit, 12-30% faster for 8 to
  512 rows (measured on a 2-core AVX-512 machine), and no faster for one or two rows.
  MKL's packed layout is specific to the number of rows: packs are kept for the batch
  sizes last used, made from the second call with a batch size on (a one-off call does
  not pay the packing: 27 ms, some eight products, at SMPL's size).

Packs are used only where they apply: float32 on the CPU, outside ``torch.compile``,
``torch.jit`` tracing and ``torch.func`` transforms, and a matrix that does not require
a gradient and is no inference tensor. Anywhere else the product is the plain
``x @ matrix``. Each pack holds a copy of the matrix (about its size in memory). The
backward is the plain ``grad @ matrix.T`` on both paths. ``KORNIA_TPOSE_NATIVE=0`` in
the environment turns the native panels off (MKL packs are used instead, where they
apply).
"""

from __future__ import annotations

import os
import threading
import weakref
from collections import OrderedDict
from typing import Literal

import torch

from kornia_tpose.kernels import parallel
from kornia_tpose.kernels._capture import capture_active

try:
    from kornia_tpose.kernels import _blend as _native
except ImportError:  # not built (no compiler at install, another architecture)
    _native = None

#: Fewer rows than this gain nothing from an MKL pack (measured: 1 and 2 rows).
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


def native_blend_available() -> bool:
    """Whether the native blend kernel (``_blend``) is built, runs here and is not turned off.

    It runs on x86-64 CPUs with AVX2 + FMA; ``KORNIA_TPOSE_NATIVE=0`` in the
    environment turns it off.
    """
    if _native is None or os.environ.get("KORNIA_TPOSE_NATIVE", "1") == "0":
        return False
    return bool(_native.available())


BlendPath = Literal["native avx2 panels", "mkl packs", "plain"]


def _best_path() -> BlendPath:
    if native_blend_available() and not _native.avx512f():
        return "native avx2 panels"
    return "mkl packs" if mkl_packing_available() else "plain"


_AVAILABLE = mkl_packing_available()
#: The pack a float32 CPU product gets here (tests set it to run each path this CPU has).
_PATH: BlendPath = _best_path()


def blend_path() -> BlendPath:
    """Which packed product float32 CPU inputs get here, for benchmarks and reports.

    Returns:
        ``"native avx2 panels"`` (the native kernel: x86-64 with AVX2 + FMA and without
        AVX-512F), ``"mkl packs"`` (MKL's packed GEMM) or ``"plain"`` (neither: the
        product is always ``x @ matrix``). See the module docstring for why.
    """
    return _PATH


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


class _PanelProduct(torch.autograd.Function):
    """``x @ matrix`` by the native kernel from the matrix's panels.

    The backward is ``grad @ matrix.T``.
    """

    @staticmethod
    def forward(ctx, x, matrix, panels):  # noqa: ANN001, ANN205, D102
        ctx.save_for_backward(matrix)
        x = x.contiguous()
        rows, k = x.shape
        m = matrix.shape[1]
        out = torch.empty(rows, m, dtype=x.dtype)
        slivers = torch.empty(-(-rows // _native.ROWS) * _native.ROWS * k, dtype=x.dtype)
        team, threads = parallel.openmp_team()
        _native.product(rows, k, m, x.data_ptr(), panels.data_ptr(), out.data_ptr(),
                        slivers.data_ptr(), team, threads)
        return out

    @staticmethod
    def backward(ctx, grad):  # noqa: ANN001, ANN205, D102
        (matrix,) = ctx.saved_tensors
        return grad @ matrix.t(), None, None


def _packable(x: torch.Tensor, matrix: torch.Tensor) -> bool:
    """Whether ``x @ matrix`` may use a kept pack of ``matrix`` (see the module docstring)."""
    return (
        x.dim() == 2
        and matrix.dim() == 2
        and x.shape[1] == matrix.shape[0]
        and x.dtype == matrix.dtype == torch.float32
        and x.device.type == matrix.device.type == "cpu"
        and x.layout == matrix.layout == torch.strided
        and not matrix.requires_grad
        and not matrix.is_inference()  # no version counter: see PackedRightOperand
        and not capture_active()
    )


def _key(matrix: torch.Tensor) -> tuple:
    """What a pack of ``matrix`` is tied to, beside the tensor object itself."""
    return (matrix.data_ptr(), matrix._version, tuple(matrix.shape), matrix.stride())


def _panels_of(matrix: torch.Tensor) -> torch.Tensor:
    """The native kernel's panels of a float32 CPU ``matrix`` ``(K, M)`` (see ``_blend.c``)."""
    k, m = matrix.shape
    source = matrix.contiguous()
    panels = torch.empty(-(-m // _native.PANEL) * k * _native.PANEL, dtype=torch.float32)
    _native.pack(k, m, source.data_ptr(), panels.data_ptr())
    return panels


class PackedRightOperand:
    """The product ``x @ matrix`` of batches ``x (B, K)`` with a constant ``matrix (K, M)``.

    Holds the packs of ``matrix`` of this CPU's path (:func:`blend_path`; see the module
    docstring for when they are used): one set of native panels for every batch size,
    or MKL packs for up to ``capacity`` batch sizes. A pack is remade when ``matrix``
    changes: another tensor object (``.to()``, a new buffer: packs are tied to the tensor
    itself, not to its address, which a new tensor may reuse), or the same one written in
    place by an operation that bumps its version counter (``load_state_dict`` included).
    A write that bypasses the version counter (through ``.data``, numpy, ``gradcheck``'s
    perturbations) is not seen: the packs keep the old values until :meth:`clear`. An
    inference tensor (made under ``torch.inference_mode()``: no version counter) is never
    packed, its product is the plain one. Copies and pickles of the owner start with no
    packs (MKL's packed data cannot be copied).

    Args:
        capacity: batch sizes whose MKL packs are kept (the least recently used one goes).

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
        self._panels: tuple[weakref.ref, tuple, torch.Tensor] | None = None
        self._lock = threading.Lock()

    def __call__(self, x: torch.Tensor, matrix: torch.Tensor) -> torch.Tensor:
        """``x @ matrix`` for ``x`` ``(B, K)`` and ``matrix`` ``(K, M)``."""
        if not _packable(x, matrix):
            return x @ matrix
        if _PATH == "native avx2 panels":
            return _PanelProduct.apply(x, matrix, self._panels_for(matrix))
        packed = self._pack_for(x, matrix) if _PATH == "mkl packs" else None
        if packed is None:
            return x @ matrix
        return _PackedProduct.apply(x, matrix, packed)

    def _panels_for(self, matrix: torch.Tensor) -> torch.Tensor:
        key = _key(matrix)
        with self._lock:
            entry = self._panels
            if entry is None or entry[0]() is not matrix or entry[1] != key:
                entry = (weakref.ref(matrix), key, _panels_of(matrix))
                self._panels = entry
            return entry[2]

    def _pack_for(self, x: torch.Tensor, matrix: torch.Tensor) -> torch.Tensor | None:
        if not _AVAILABLE or x.shape[0] < MIN_PACKED_ROWS:
            return None
        rows = int(x.shape[0])
        key = _key(matrix)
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
            self._panels = None

    def __deepcopy__(self, memo: dict) -> PackedRightOperand:
        return PackedRightOperand(self.capacity)

    def __getstate__(self) -> dict:
        return {"capacity": self.capacity}

    def __setstate__(self, state: dict) -> None:
        self.__init__(state["capacity"])

    def __repr__(self) -> str:
        return (f"PackedRightOperand(capacity={self.capacity}, packed_batches={list(self._packs)}"
                f", panels={self._panels is not None})")
