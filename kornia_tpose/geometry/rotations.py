"""Rotation representations: axis-angle, rotation matrices and the 6D representation.

Convention:
    Rotation matrices act on column vectors (``x' = R @ x``) and are stored
    ``(..., 3, 3)``. Axis-angle vectors are ``(..., 3)``: the unit axis times the
    angle in radians. The 6D representation (Zhou et al., CVPR 2019) holds the first
    two **columns** of ``R`` in one of two layouts, named by ``layout``:

    * ``"interleaved"`` (default, SPIN / TexturePose checkpoints):
      ``(R00, R01, R10, R11, R20, R21)`` = ``R[..., :, :2]`` flattened row-major;
    * ``"columns"`` (4D-Humans): ``(R00, R10, R20, R01, R11, R21)``.

Every function supports any number of leading batch dimensions and is
differentiable everywhere, including at the identity (zero axis-angle), where the
gradient is finite and exact.
"""

from __future__ import annotations

from typing import Literal

import kornia.geometry.conversions as kgc
import torch

from kornia_tpose.core.check import (
    ValueCheckError,
    check_choice,
    check_floating,
    check_rotation,
    check_shape,
    value_checks_enabled,
)

__all__ = [
    "Rot6dLayout",
    "axis_angle_to_rotmat",
    "rotmat_to_axis_angle",
    "rot6d_to_rotmat",
    "rotmat_to_rot6d",
    "convert_rot6d_layout",
]

Rot6dLayout = Literal["interleaved", "columns"]
_LAYOUTS = ("interleaved", "columns")


def axis_angle_to_rotmat(axis_angle: torch.Tensor) -> torch.Tensor:
    """Rodrigues' formula: axis-angle ``(..., 3)`` to rotation matrices ``(..., 3, 3)``.

    ``R = cos(t) I + sin(t) / t [r]_x + 2 q q^T`` for ``t = |r|`` and
    ``q = sin(t / 2) / t r`` (``2 q q^T = (1 - cos t) / t^2 r r^T`` without the
    cancellation of ``1 - cos t`` at small angles). The angle is taken as
    ``sqrt(|r|^2 + tiny)`` (``tiny``: the dtype's smallest normal number, below the
    rounding of any angle but zero), so that at the zero rotation every ratio is exact
    and the gradient is finite and correct. The entries are computed as planes over
    all rotations at once: one vectorised operation per term rather than many tiny
    ``3 x 3`` products; float16 and bfloat16 angles are computed in float32. kornia's
    ``axis_angle_to_rotation_matrix`` (0.9.2) gives the
    same values and the same finite, exact gradient at zero (both pinned by
    ``tests/geometry/test_rotations_kornia.py``); this one is used for its speed
    (for 1536 rotations on one CPU thread of an AMD EPYC, 0.37 of kornia's time
    forward and 0.46 forward + backward).

    Args:
        axis_angle: ``(..., 3)`` floating-point axis-angle vectors: the unit axis times
            the angle in radians.

    Returns:
        ``(..., 3, 3)`` rotation matrices, of ``axis_angle``'s dtype and device.

    Raises:
        TypeError: when ``axis_angle`` is not a floating-point tensor.
        ShapeError: when its last dimension is not 3.

    Example:
        >>> import torch
        >>> axis_angle_to_rotmat(torch.zeros(2, 3)).shape
        torch.Size([2, 3, 3])
    """
    check_floating(axis_angle, "axis_angle")
    check_shape(axis_angle, ["*", 3], "axis_angle")
    if torch.finfo(axis_angle.dtype).bits < 32:
        # |r|^2 overflows float16 from |r| = 256 rad: computed in float32, rounded once
        return axis_angle_to_rotmat(axis_angle.float()).to(axis_angle.dtype)
    lead = axis_angle.shape[:-1]
    r = axis_angle.reshape(-1, 3).t().contiguous()  # (3, M): the x, y and z planes
    angle = (r * r).sum(0).add_(torch.finfo(r.dtype).tiny).sqrt()
    q = torch.sin(0.5 * angle) / angle * r
    outer = (2 * q)[:, None] * q[None]  # (3, 3, M)
    cos = torch.cos(angle)
    turn = torch.sin(angle) / angle * r
    x, y, z = turn.unbind(0)
    nx, ny, nz = (-turn).unbind(0)
    linear = torch.stack([cos, nz, y, z, cos, nx, ny, x, cos])  # cos t I + sin t / t [r]_x
    # (a transposed view would reshape into a strided (..., 3, 3) view: copy instead)
    return (outer.view(9, -1) + linear).t().contiguous().view(*lead, 3, 3)


def rotmat_to_axis_angle(rotmat: torch.Tensor) -> torch.Tensor:
    """Rotation matrices ``(..., 3, 3)`` to axis-angle ``(..., 3)`` (angle in ``[0, pi]``).

    This is kornia's ``rotation_matrix_to_axis_angle`` (through a quaternion, robust
    near ``pi``) after the argument checks.

    Args:
        rotmat: ``(..., 3, 3)`` floating-point rotation matrices.

    Returns:
        ``(..., 3)`` axis-angle vectors (unit axis times the angle in radians, the
        angle in ``[0, pi]``), of ``rotmat``'s dtype and device.

    Raises:
        TypeError: when ``rotmat`` is not a floating-point tensor.
        ShapeError: when it is not ``(..., 3, 3)``.
        ValueCheckError: on matrices that are not rotations or hold NaN or infinite
            values (a value check, see :mod:`kornia_tpose.core.check`): the
            conversion would give some angle for them (``[0, 0, pi]`` for the zero
            matrix).
    """
    check_floating(rotmat, "rotmat")
    check_shape(rotmat, ["*", 3, 3], "rotmat")
    check_rotation(rotmat, "rotmat")
    return kgc.rotation_matrix_to_axis_angle(rotmat)


def _check_layout(layout: str) -> None:
    check_choice(layout, _LAYOUTS, "layout")


def _rot6d_sine_tolerance(dtype: torch.dtype) -> float:
    """The smallest sine between the two 3-vectors of a 6D rotation that is accepted.

    Gram-Schmidt's second column is off by about ``eps / sine``: ``1000 eps`` keeps it
    within about ``1e-3`` (:func:`~kornia_tpose.core.check.check_rotation`'s tolerance)
    in float32 and float64; float16 and bfloat16, whose rounding alone is near
    ``1e-3``, get ``8 eps``.
    """
    eps = torch.finfo(dtype).eps
    return 1000 * eps if torch.finfo(dtype).bits >= 32 else 8 * eps


def _check_rot6d_vectors(
    rot6d: torch.Tensor, norm1: torch.Tensor, a2: torch.Tensor, norm_perp: torch.Tensor,
    name: str,
) -> None:
    """A value check: the two 3-vectors of every 6D rotation are independent.

    ``norm1``: the norms ``(...)`` of the first 3-vectors, ``a2`` ``(..., 3)`` the
    second ones, ``norm_perp`` the norms of ``a2`` with its component along ``a1``
    removed (``|a2| sine``), what Gram-Schmidt computes anyway: the check adds the
    norms of ``a2``, a few comparisons and one reduction (one host synchronisation on
    an accelerator). Skipped like every value check
    (see :mod:`kornia_tpose.core.check`), and under ``torch.compile``, ``torch.export``
    and ``torch.jit`` tracing, which cannot branch on a value. A 6D rotation holding
    NaN or infinite values is left to the finiteness checks.
    """
    if (torch.compiler.is_compiling() or torch.jit.is_tracing()  # first: no graph break
            or not value_checks_enabled() or rot6d.is_meta or rot6d.numel() == 0):
        return
    eps = torch.finfo(rot6d.dtype).eps
    sine = _rot6d_sine_tolerance(rot6d.dtype)
    with torch.no_grad():
        # NaN compares False: a non-finite vector lands in `bad`, sorted out below.
        ok = (norm1 > eps) & (norm_perp > eps) & (norm_perp > sine * a2.norm(dim=-1))
        if bool(ok.all()):
            return
        bad = ~ok & torch.isfinite(rot6d).all(-1)
        if not bool(bad.any()):
            return
    raise ValueCheckError(
        f"{name}: expected two linearly independent 3-vectors per rotation, got "
        f"{int(bad.sum())} of {bad.numel()} zero or parallel (the first at index "
        f"{tuple(int(i) for i in bad.nonzero()[0].tolist())}); Gram-Schmidt makes no "
        f"rotation of them (a 3-vector of norm <= {eps:.3g} counts as zero, two whose "
        f"angle has a sine <= {sine:.3g} as parallel)"
    )


def rot6d_to_rotmat(
    rot6d: torch.Tensor, layout: Rot6dLayout = "interleaved", *, name: str = "rot6d"
) -> torch.Tensor:
    """6D representation ``(..., 6)`` to rotation matrices ``(..., 3, 3)`` by Gram-Schmidt.

    Convention:
        ``layout="interleaved"``: ``rot6d = (R00, R01, R10, R11, R20, R21)``;
        ``layout="columns"``: ``rot6d = (R00, R10, R20, R01, R11, R21)``. The first
        column of the result is ``a1 / |a1|``, the second is ``a2`` made orthogonal
        to it and normalised, the third is their cross product.

    Args:
        rot6d: ``(..., 6)`` floating-point 6D rotations; the two 3-vectors need not be
            unit length nor orthogonal (a network's raw output), but must be
            linearly independent: a zero ``a1`` or ``a2``, or two parallel ones, has
            no Gram-Schmidt rotation and is refused (a value check, see Raises).
        layout: ``"interleaved"`` or ``"columns"``, the order of the six entries.
        name: the argument's name in the messages (``"rot6d"``; a caller that
            decodes its own argument names that).

    Returns:
        ``(..., 3, 3)`` rotation matrices with columns ``(b1, b2, b1 x b2)``, of
        ``rot6d``'s dtype and device.

    Raises:
        ValueError: when ``layout`` is not ``"interleaved"`` or ``"columns"``.
        TypeError: when ``rot6d`` is not a floating-point tensor.
        ShapeError: when its last dimension is not 6.
        ValueCheckError: when the two 3-vectors of a 6D rotation are zero (norm at
            most the dtype's epsilon) or parallel (the sine of their angle at most
            ``1000 eps``, 1.2e-4 in float32, where Gram-Schmidt's rounding reaches
            1e-3; ``8 eps`` in float16 and bfloat16): the message gives their count
            and the index of the first. A value check (see
            :mod:`kornia_tpose.core.check`): skipped when the value checks are off,
            under ``torch.func.vmap``, ``torch.compile``, ``torch.export`` and
            ``torch.jit`` tracing; with it skipped such a rotation gives a matrix
            with zero columns, not a rotation. NaN and infinite values are not
            checked here (they give NaN matrices).

    Example:
        >>> import torch
        >>> r = rot6d_to_rotmat(torch.tensor([1.0, 0.0, 0.0, 1.0, 0.0, 0.0]))
        >>> torch.allclose(r, torch.eye(3))
        True
    """
    _check_layout(layout)
    check_floating(rot6d, name)
    check_shape(rot6d, ["*", 6], name)
    if layout == "interleaved":
        pairs = rot6d.reshape(*rot6d.shape[:-1], 3, 2)
        a1, a2 = pairs[..., 0], pairs[..., 1]
    else:
        a1, a2 = rot6d[..., :3], rot6d[..., 3:]
    eps = torch.finfo(rot6d.dtype).eps
    norm1 = a1.norm(dim=-1, keepdim=True)
    b1 = a1 / norm1.clamp_min(eps)
    perp = a2 - (b1 * a2).sum(-1, keepdim=True) * b1
    norm_perp = perp.norm(dim=-1, keepdim=True)
    _check_rot6d_vectors(rot6d, norm1[..., 0], a2, norm_perp[..., 0], name)
    b2 = perp / norm_perp.clamp_min(eps)
    b3 = torch.cross(b1, b2, dim=-1)
    return torch.stack([b1, b2, b3], dim=-1)


def rotmat_to_rot6d(rotmat: torch.Tensor, layout: Rot6dLayout = "interleaved") -> torch.Tensor:
    """Rotation matrices ``(..., 3, 3)`` to the 6D representation ``(..., 6)``.

    The inverse of :func:`rot6d_to_rotmat` for the same ``layout`` (see there).

    Args:
        rotmat: ``(..., 3, 3)`` floating-point rotation matrices. They are not checked
            to be rotations: the first two columns of any matrix are returned.
        layout: ``"interleaved"`` or ``"columns"``, the order of the six entries.

    Returns:
        ``(..., 6)`` the first two columns of ``rotmat`` in ``layout``.

    Raises:
        ValueError: when ``layout`` is not ``"interleaved"`` or ``"columns"``.
        TypeError: when ``rotmat`` is not a floating-point tensor.
        ShapeError: when it is not ``(..., 3, 3)``.

    Example:
        >>> import torch
        >>> rotmat_to_rot6d(torch.eye(3), "columns")
        tensor([1., 0., 0., 0., 1., 0.])
    """
    _check_layout(layout)
    check_floating(rotmat, "rotmat")
    check_shape(rotmat, ["*", 3, 3], "rotmat")
    two = rotmat[..., :, :2]
    if layout == "interleaved":
        return two.reshape(*rotmat.shape[:-2], 6)
    return two.transpose(-1, -2).reshape(*rotmat.shape[:-2], 6)


def convert_rot6d_layout(
    rot6d: torch.Tensor, source: Rot6dLayout, target: Rot6dLayout
) -> torch.Tensor:
    """Reorder 6D rotations ``(..., 6)`` from layout ``source`` to layout ``target``.

    A pure permutation (no orthogonalisation), so that stored predictions convert
    exactly, for example 4D-Humans outputs into the SPIN layout.

    Args:
        rot6d: ``(..., 6)`` 6D rotations, of any dtype.
        source: the layout of ``rot6d``, ``"interleaved"`` or ``"columns"``.
        target: the layout wanted, ``"interleaved"`` or ``"columns"``.

    Returns:
        ``(..., 6)`` the same entries reordered; ``rot6d`` itself (not a copy) when
        ``source == target``.

    Raises:
        ValueError: when ``source`` or ``target`` is not a layout.
        TypeError: when ``rot6d`` is not a tensor.
        ShapeError: when its last dimension is not 6.

    Example:
        >>> import torch
        >>> convert_rot6d_layout(torch.arange(6.0), "columns", "interleaved")
        tensor([0., 3., 1., 4., 2., 5.])
    """
    check_choice(source, _LAYOUTS, "source")
    check_choice(target, _LAYOUTS, "target")
    check_shape(rot6d, ["*", 6], "rot6d")
    if source == target:
        return rot6d
    # interleaved index i = 2*row + col; columns index j = 3*col + row.
    if source == "interleaved":
        perm = [0, 2, 4, 1, 3, 5]
    else:
        perm = [0, 3, 1, 4, 2, 5]
    return rot6d[..., perm]
