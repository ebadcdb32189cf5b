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

    Reference: ``coefficients @ matrix``, which this returns bit for bit. With a
    ``cache``, in float32 on the CPU with a PyTorch built with MKL, the product uses MKL
    packs of ``matrix`` kept in the cache (made from the second call with a batch size
    on, for the last two batch sizes, each about the size of ``matrix``: a GEMM
    otherwise copies its right operand into its kernels' layout on every call, much of
    the work for a few dozen rows by an 18 MB matrix). Anywhere else (other devices and
    dtypes, a ``matrix`` that requires a gradient, ``torch.compile``, ``torch.jit``
    tracing, ``torch.func`` transforms) it is the plain product. Differentiable.

    Args:
        coefficients: ``(B, K)``.
        matrix: ``(K, M)``, for instance the stacked blend directions of a body model.
        cache: the body model's :class:`~kornia_tpose.kernels.KernelCache`.

    Returns:
        ``(B, M)``.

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
