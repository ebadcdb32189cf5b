"""The blend-shape product ``coefficients @ matrix`` with a constant model matrix."""

from __future__ import annotations

import torch

from kornia_tpose.core.check import check_floating
from kornia_tpose.kernels.cache import KernelCache

__all__ = ["blend_product"]


def blend_product(
    coefficients: torch.Tensor, matrix: torch.Tensor, *, cache: KernelCache | None = None
) -> torch.Tensor:
    """The product ``coefficients @ matrix`` of a batch with a constant model matrix.

    Reference: ``coefficients @ matrix``. With a ``cache``, in float32 on the CPU, the
    product uses a pack of ``matrix`` kept in the cache (a GEMM otherwise copies its
    right operand into its kernels' layout on every call, much of the work for a few
    dozen rows by an 18 MB matrix), one of two kinds chosen by the CPU
    (:func:`~kornia_tpose.kernels.blend_path`; see :mod:`kornia_tpose.kernels._packed`):

    * the native blend kernel's panels (x86-64 with AVX2 + FMA and without AVX-512F):
      one copy of ``matrix`` made on the first call, for every batch size; the values
      equal the reference's up to float32 rounding of the sum over ``K`` (each entry is
      summed in order of ``k``, so a row's values do not depend on the batch it is in
      or on the number of threads);
    * MKL's packs (elsewhere, with a PyTorch built with MKL): for the last two batch
      sizes, made from the second call with a batch size on, each about the size of
      ``matrix``; the reference's values bit for bit.

    Anywhere else (other devices and dtypes, a ``matrix`` that requires a gradient,
    ``torch.compile``, ``torch.jit`` tracing, ``torch.func`` transforms, without a
    cache) it is the plain product. Differentiable (the backward is the plain
    ``grad @ matrix.T``).

    Args:
        coefficients: ``(B, K)``.
        matrix: ``(K, M)``, for instance the stacked blend directions of a body model.
        cache: the body model's :class:`~kornia_tpose.kernels.KernelCache`.

    Returns:
        ``(B, M)``.

    Raises:
        TypeError: when ``coefficients`` or ``matrix`` is not a floating-point tensor.
        ValueError: when they are not ``(B, K)`` and ``(K, M)``.

    Example:
        >>> x, matrix = torch.randn(3, 4), torch.randn(4, 6)
        >>> torch.equal(blend_product(x, matrix), x @ matrix)
        True
    """
    check_floating(coefficients, "coefficients")
    check_floating(matrix, "matrix")
    if coefficients.dim() != 2 or matrix.dim() != 2 or coefficients.shape[1] != matrix.shape[0]:
        raise ValueError(
            f"blend_product: expected coefficients (B, K) and matrix (K, M), got "
            f"coefficients {tuple(coefficients.shape)} and matrix {tuple(matrix.shape)}")
    if cache is None:
        return coefficients @ matrix
    return cache._packs(coefficients, matrix)
