"""Linear blend skinning and the placement of the posed body, behind two functions.

:func:`skin` skins vertices with per-joint transforms; :func:`skin_and_place` skins the
canonical body (root rotation the identity) and places the posed one,
``R0 v_canonical + s_n c_0 + c_1``, at once. Each is documented with the plain PyTorch
expression it equals (tested against it); how it is computed is this package's affair:

* the PyTorch path (any device and dtype): the blended transforms come from one matrix
  product ``(B * 12, J) x (J, N)`` a block of vertices at a time (about 8 MiB, in a
  buffer kept per thread on the CPU: fresh memory of that size costs thousands of page
  faults whenever the allocator has given it back) and are applied at once; the
  backward recomputes them block by block (as differentiable operations under
  ``create_graph=True``, so double backward works); the placement is a matrix product
  that also transposes into the ``(B, N, 3)`` layout;
* the native kernel (:func:`~kornia_tpose.kernels.native_available`; for float32 an
  AVX-512F and an AVX2 + FMA variant, chosen at run time, for float64 an AVX2 + FMA
  one): float32 or float64 on the CPU, at most 8 nonzero
  weights per vertex and 32 joints, outside ``torch.compile``,
  ``torch.jit`` tracing and ``torch.func`` transforms, with a
  :class:`~kornia_tpose.kernels.KernelCache`: one pass over the vertices with only their
  nonzero weights; the skinning's backward too where no gradient of the weights and
  no double backward is asked for (otherwise the PyTorch path's formulas, from the
  same saved tensors). Results equal the PyTorch path's up to rounding (the
  sums run in another order; tested to 1e-5 in float32, 1e-12 in float64).
  ``KORNIA_TPOSE_NATIVE=0`` in the environment turns it off;
* under the ``torch.func`` transforms (``grad``, ``jacrev``, ``vmap``...), which cannot
  run a custom ``torch.autograd.Function`` such as the two paths' hand-written
  backwards: the reference expressions themselves, as plain differentiable operations
  (nothing kept, no buffer reused), which the transforms differentiate and batch.

``N = 0`` vertices give empty outputs of the documented shapes on every path.
"""

from __future__ import annotations

import torch

from kornia_tpose.core.check import check_floating, check_same_device, check_shape
from kornia_tpose.kernels._capture import functorch_active
from kornia_tpose.kernels._dense import (
    _BlendAndSkin,
    _FusedSkinAndPlace,
    _PlaceBody,
    offset_basis,
)
from kornia_tpose.kernels._native import SkinningInputs
from kornia_tpose.kernels.cache import KernelCache

__all__ = ["skin", "skin_and_place"]


def _flat(transforms: torch.Tensor) -> torch.Tensor:
    """``(B, J, 3, 4)`` transforms as the ``(B * 12, J)`` operand (``(B, column, row)`` rows)."""
    b, j = transforms.shape[:2]
    return transforms.permute(0, 3, 2, 1).reshape(b * 12, j)


def _skin_plain(flat: torch.Tensor, lbs_weights: torch.Tensor,
                vertices: torch.Tensor) -> torch.Tensor:
    """:func:`skin` as plain differentiable operations (for the ``torch.func`` transforms).

    ``flat`` ``(B * 12, J)`` (see :func:`_flat`), ``lbs_weights`` ``(N, J)``, ``vertices``
    ``(B, 3, N)``; returns ``(B, 3, N)``: the blended transforms ``(B, 4, 3, N)`` by one
    product, then applied.
    """
    b, n = vertices.shape[0], vertices.shape[2]
    blended = (flat @ lbs_weights.t()).reshape(b, 4, 3, n)
    return (blended[:, 3] + blended[:, 0] * vertices[:, None, 0]
            + blended[:, 1] * vertices[:, None, 1] + blended[:, 2] * vertices[:, None, 2])


def _check(transforms: torch.Tensor, vertices: torch.Tensor, lbs_weights: torch.Tensor,
           **placement: torch.Tensor | None) -> None:
    """Shapes, dtypes and devices of :func:`skin`'s (and :func:`skin_and_place`'s) inputs.

    Every floating input shares ``transforms``' dtype and device, so that a mismatch is
    named here rather than failing inside a product (or in the native kernel).
    """
    check_floating(transforms, "transforms")
    dims = check_shape(transforms, ["B", "J", 3, 4], "transforms")
    specs = {"vertices": ["B", 3, "N"], "lbs_weights": ["N", "J"], "rotation": ["B", 3, 3],
             "shift": ["B", 3], "transl": ["B", 3], "weight_sums": ["N"]}
    given = {"vertices": vertices, "lbs_weights": lbs_weights, **placement}
    for name, value in given.items():
        if value is None:
            continue
        check_floating(value, name, transforms.dtype)
        check_shape(value, specs[name], name, dims)
    check_same_device({"transforms": transforms, **given})


def skin(
    transforms: torch.Tensor, lbs_weights: torch.Tensor, vertices: torch.Tensor
) -> torch.Tensor:
    """Linear blend skinning ``v'_n = sum_j w[n, j] A_j v_n`` in the coordinate-major layout.

    Reference (the plain PyTorch expression it equals up to rounding)::

        torch.einsum("nj,bjik,bkn->bin", lbs_weights, transforms[..., :3], vertices)
        + torch.einsum("nj,bji->bin", lbs_weights, transforms[..., 3])

    Args:
        transforms: ``(B, J, 3, 4)`` ``[R | t]`` per joint.
        lbs_weights: ``(N, J)`` skinning weights.
        vertices: ``(B, 3, N)`` rest vertices, coordinate-major.

    Returns:
        ``(B, 3, N)`` skinned vertices, coordinate-major; differentiable twice for every
        input.

    Example:
        >>> t = torch.eye(3, 4).expand(2, 5, 3, 4)
        >>> v = torch.randn(2, 3, 7)
        >>> torch.allclose(skin(t, torch.full((7, 5), 0.2), v), v)
        True
    """
    _check(transforms, vertices, lbs_weights)
    if functorch_active():  # no custom autograd.Function under torch.func transforms
        return _skin_plain(_flat(transforms), lbs_weights, vertices)
    return _BlendAndSkin.apply(_flat(transforms), lbs_weights, vertices)


def skin_and_place(
    transforms: torch.Tensor,
    vertices: torch.Tensor,
    lbs_weights: torch.Tensor,
    *,
    rotation: torch.Tensor,
    shift: torch.Tensor,
    transl: torch.Tensor | None = None,
    weight_sums: torch.Tensor | None = None,
    cache: KernelCache | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Skin the canonical body and place the posed one: ``R0 v_canonical + s_n shift + transl``.

    Reference (the plain PyTorch expressions it equals up to rounding), with
    ``s = lbs_weights.sum(-1)`` (``weight_sums`` when given; the cache's, kept between
    calls, when a cache is given)::

        canonical = skin(transforms, lbs_weights, vertices).transpose(1, 2)
        posed = canonical @ rotation.transpose(1, 2) + s[:, None] * shift[:, None]
        posed = posed + transl[:, None]  # when given

    Because skinning is linear in the transforms, ``posed`` equals skinning with every
    transform moved rigidly by ``[R0 | shift]`` (for ``shift = J0 - R0 J0``: the root
    rotation ``R0`` about the root joint ``J0``) and translated.

    Args:
        transforms: ``(B, J, 3, 4)`` the canonical skinning transforms.
        vertices: ``(B, 3, N)`` pose-corrected rest vertices, coordinate-major.
        lbs_weights: ``(N, J)`` skinning weights.
        rotation: ``(B, 3, 3)`` the root rotation ``R0``.
        shift: ``(B, 3)`` the offset scaled by each vertex's weight sum.
        transl: ``(B, 3)`` the translation added to every posed vertex.
        weight_sums: ``(N,)`` the row sums ``s`` of ``lbs_weights`` (computed, or taken
            from ``cache``, when omitted).
        cache: the body model's :class:`~kornia_tpose.kernels.KernelCache` (the native
            kernel runs only with one; see the module docstring).

    Returns:
        ``(canonical (B, N, 3), posed (B, N, 3))``, both contiguous; differentiable twice
        for every input.
    """
    _check(transforms, vertices, lbs_weights, rotation=rotation, shift=shift, transl=transl,
           weight_sums=weight_sums)
    if weight_sums is None:
        weight_sums = lbs_weights.sum(-1) if cache is None else cache.weight_sums(lbs_weights)
    flat = _flat(transforms)
    if functorch_active():  # the reference itself: no custom autograd.Function, no cache
        canonical = _skin_plain(flat, lbs_weights, vertices).transpose(1, 2)
        posed = canonical @ rotation.transpose(1, 2) + weight_sums[:, None] * shift[:, None]
        if transl is not None:
            posed = posed + transl[:, None]
        return canonical.contiguous(), posed.contiguous()
    moved = torch.zeros_like(shift) if transl is None else transl
    coefficients = torch.cat([shift, moved], dim=1)
    basis = offset_basis(weight_sums) if cache is None else cache.offset_basis(weight_sums)
    fused = None if cache is None else cache._skinning
    slots = None if fused is None else fused.accepted_slots(
        SkinningInputs(flat, vertices, lbs_weights, weight_sums, rotation, coefficients))
    if slots is not None:
        skinned, posed = _FusedSkinAndPlace.apply(
            flat, lbs_weights, vertices, rotation, coefficients, basis, weight_sums, fused,
            slots)
    else:
        skinned = _BlendAndSkin.apply(flat, lbs_weights, vertices)
        posed = _PlaceBody.apply(skinned, rotation, coefficients, basis)
    # contiguous already where the kernel wrote (B, N, 3); otherwise a copy (a strided copy
    # is exact for every value, and measured faster here than a product by the identity)
    return skinned.transpose(1, 2).contiguous(), posed
