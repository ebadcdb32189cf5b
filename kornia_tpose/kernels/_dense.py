"""The dense PyTorch path of skinning and placement, with hand-written backwards.

Private: :mod:`kornia_tpose.kernels.skinning` is the public face. Everything here is
made of PyTorch operations (no native code) and works on any device and dtype:

* :class:`_BlendAndSkin`: ``(B * 12, J)`` transforms blended per vertex by one matrix
  product and applied, a block of vertices at a time, in a kept buffer (the blended
  transforms, the largest intermediate of skinning, are never stored whole); its
  backward recomputes them block by block (into reused buffers, or as differentiable
  operations under ``create_graph=True`` so that double backward works);
* :class:`_PlaceBody`: the posed vertices ``(B, N, 3)`` from the skinned canonical ones
  ``(B, 3, N)`` by one product that also transposes, the offsets by another with the
  :func:`offset_basis`;
* :class:`_FusedSkinAndPlace`: both at once by the native kernel
  (:mod:`kornia_tpose.kernels._native`), with the two functions' backward (the
  skinning's by the kernel too, with each vertex's few joints, when no double backward
  and no gradient of the weights is asked for).
"""

from __future__ import annotations

import torch

from kornia_tpose.core.check import check_floating, check_shape
from kornia_tpose.kernels._native import SkinningInputs
from kornia_tpose.kernels._workspace import scratch


def _swap_last(x: torch.Tensor) -> torch.Tensor:
    """``x.transpose(1, 2)`` made contiguous, ``(B, P, Q) -> (B, Q, P)``, by a matrix product.

    Multiplying by the identity lets BLAS do the transposition, which is several times
    faster on the CPU than the strided copy of ``.contiguous()`` for these thin
    ``(B, 3, N)`` shapes. Exact for finite values (an infinite coordinate would spread
    NaN to the others of its vertex, as any product does).
    """
    small = min(x.shape[1], x.shape[2])
    eye = torch.eye(small, dtype=x.dtype, device=x.device).expand(x.shape[0], -1, -1)
    if x.shape[1] == small:
        return torch.bmm(x.transpose(1, 2), eye)
    return torch.bmm(eye, x.transpose(1, 2))



#: Skinning works on blocks of vertices whose blended transforms take about this many bytes
#: (on the CPU they stay in cache, and one buffer serves every block), and of at least
#: ``_MIN_BLOCK`` vertices. On other devices, where every block costs kernel launches,
#: blocks of up to ``_DEVICE_BLOCK_BYTES`` (a batch of 512 SMPL bodies in float32 is one).
_BLOCK_BYTES = 1 << 23
_DEVICE_BLOCK_BYTES = 1 << 28
_MIN_BLOCK = 128


def _chunks(batch: int, n: int, like: torch.Tensor) -> list[slice]:
    """Vertex ranges whose blended transforms (``12 * batch`` values each) stay in cache.

    ``like`` gives the dtype and the device (see :data:`_DEVICE_BLOCK_BYTES`).
    """
    budget = _BLOCK_BYTES if like.device.type == "cpu" else _DEVICE_BLOCK_BYTES
    size = max(_MIN_BLOCK, min(n, budget // max(12 * batch * like.dtype.itemsize, 1)))
    return [slice(i, min(i + size, n)) for i in range(0, n, size)]


def _block_buffer(like: torch.Tensor, batch: int, parts: list[slice]) -> torch.Tensor:
    """One flat buffer for the ``(B * 12, n)`` values of the largest block.

    On the CPU it is the thread's kept :func:`~kornia_tpose.kernels._workspace.scratch`
    buffer: fresh 8 MiB on every call would cost some 2000 page faults whenever the
    allocator has given the memory back (after any other large workload).
    """
    if not parts:  # no vertices
        return like.new_empty(0)
    return scratch(12 * batch * (parts[0].stop - parts[0].start), like)


def _blend(flat: torch.Tensor, weights_t: torch.Tensor, part: slice, buffer: torch.Tensor):
    """The blended transforms ``(B, 4, 3, n)`` of the block ``part``, written into ``buffer``."""
    n = part.stop - part.start
    out = buffer[: flat.shape[0] * n].view(flat.shape[0], n)
    return torch.mm(flat, weights_t[:, part], out=out).view(-1, 4, 3, n)


def _apply(blended: torch.Tensor, vertices: torch.Tensor, out: torch.Tensor) -> None:
    """``out[b, i, n] = T[b, 3, i, n] + sum_k T[b, k, i, n] v[b, k, n]``, ``T`` (B, 4, 3, n)."""
    torch.addcmul(blended[:, 3], blended[:, 0], vertices[:, None, 0], out=out)
    out.addcmul_(blended[:, 1], vertices[:, None, 1])
    out.addcmul_(blended[:, 2], vertices[:, None, 2])


class _BlendAndSkin(torch.autograd.Function):
    """Blend the per-joint transforms per vertex and apply them, a block of vertices at a time.

    Inputs: ``flat`` ``(B * 12, J)`` the transforms (column-major ``(B, 4, 3)`` blocks),
    ``weights`` ``(N, J)`` and ``vertices`` ``(B, 3, N)``; output the skinned vertices
    ``(B, 3, N)`` (all coordinate-major). The blended transforms ``(B, 4, 3, N)`` (the
    largest intermediate of skinning) are never stored whole: each block is made in a
    reused buffer, applied and overwritten while it is in cache, and the backward
    recomputes them block by block. With
    ``create_graph=True`` the backward is made of differentiable operations (so double
    backward works); otherwise it writes into reused buffers.
    """

    @staticmethod
    def forward(ctx, flat, weights, vertices):  # noqa: ANN001, ANN205, D102
        b, n = vertices.shape[0], vertices.shape[2]
        # BLAS is much slower on a transposed view; no copy when ``weights`` is the
        # transpose of a contiguous (J, N) tensor (as the body models store it).
        weights_t = weights.t().contiguous()
        parts = _chunks(b, n, vertices)
        buffer = _block_buffer(vertices, b, parts)
        out = vertices.new_empty(b, 3, n)
        for part in parts:
            _apply(_blend(flat, weights_t, part, buffer), vertices[:, :, part], out[:, :, part])
        ctx.save_for_backward(flat, weights, vertices)
        return out

    @staticmethod
    def backward(ctx, grad: torch.Tensor):  # noqa: ANN205, D102
        flat, weights, vertices = ctx.saved_tensors
        return _skin_grads(flat, weights, vertices, grad, ctx.needs_input_grad[:3])


def _skin_grads(flat, weights, vertices, grad, needs):  # noqa: ANN001, ANN201
    """The gradients of :class:`_BlendAndSkin` for ``(flat, weights, vertices)``.

    ``needs`` says which are wanted (the others are ``None``). With grad mode on (a
    backward with ``create_graph=True``) they are made of differentiable operations.
    """
    if not grad.is_contiguous():  # it arrives transposed from the (B, N, 3) outputs
        grad = _swap_last(grad.transpose(1, 2))
    if torch.is_grad_enabled():
        return _skin_backward_differentiable(flat, weights, vertices, grad, needs)
    return _skin_backward(flat, weights, vertices, grad, needs)


def _skin_backward(flat, weights, vertices, grad, needs):  # noqa: ANN001, ANN202
    """The backward of :class:`_BlendAndSkin` into reused block buffers (no double backward)."""
    need_flat, need_weights, need_vertices = needs
    b, n = vertices.shape[0], vertices.shape[2]
    weights_t = weights.t().contiguous()
    parts = _chunks(b, n, vertices)
    buffer = _block_buffer(vertices, b, parts)
    grad_flat = torch.zeros_like(flat) if need_flat else None
    grad_weights = weights.new_empty(weights.shape) if need_weights else None
    grad_vertices = torch.empty_like(vertices) if need_vertices else None
    for part in parts:
        g = grad[:, :, part]
        if need_vertices:  # grad_v[b, k, n] = sum_i T[b, k, i, n] g[b, i, n]
            blended = _blend(flat, weights_t, part, buffer)
            out = grad_vertices[:, :, part]
            torch.mul(blended[:, :3, 0], g[:, None, 0], out=out)
            out.addcmul_(blended[:, :3, 1], g[:, None, 1])
            out.addcmul_(blended[:, :3, 2], g[:, None, 2])
        if need_flat or need_weights:  # grad_T[b, k, i, n] = vh[b, k, n] g[b, i, n]
            size = part.stop - part.start
            grad_blended = buffer[: 12 * b * size].view(b, 4, 3, size)
            torch.mul(g[:, None], vertices[:, :, None, part], out=grad_blended[:, :3])
            grad_blended[:, 3] = g
            grad_blended = grad_blended.view(12 * b, size)
            if need_flat:
                grad_flat.addmm_(grad_blended, weights[part])
            if need_weights:
                torch.mm(grad_blended.t(), flat, out=grad_weights[part])
    return grad_flat, grad_weights, grad_vertices


def _skin_backward_differentiable(flat, weights, vertices, grad, needs):  # noqa: ANN001, ANN202
    """The backward of :class:`_BlendAndSkin` as differentiable operations (double backward)."""
    need_flat, need_weights, need_vertices = needs
    b, n = vertices.shape[0], vertices.shape[2]
    weights_t = weights.t()
    grad_flat = torch.zeros_like(flat) if need_flat else None
    parts_weights, parts_vertices = [], []
    for part in _chunks(b, n, vertices):
        g = grad[:, :, part]
        if need_vertices:
            blended = (flat @ weights_t[:, part]).view(b, 4, 3, part.stop - part.start)
            parts_vertices.append(
                blended[:, :3, 0] * g[:, None, 0]
                + blended[:, :3, 1] * g[:, None, 1]
                + blended[:, :3, 2] * g[:, None, 2]
            )
        if need_flat or need_weights:
            v = vertices[:, :, part]
            homogeneous = torch.cat([v, torch.ones_like(v[:, :1])], dim=1)
            grad_blended = (g[:, None] * homogeneous[:, :, None]).reshape(b * 12, v.shape[2])
            if need_flat:
                grad_flat = torch.addmm(grad_flat, grad_blended, weights[part])
            if need_weights:
                parts_weights.append(grad_blended.t() @ flat)
    if n == 0:  # no blocks: the (empty) gradients of no vertices
        grad_weights = torch.zeros_like(weights) if need_weights else None
        grad_vertices = torch.zeros_like(vertices) if need_vertices else None
        return grad_flat, grad_weights, grad_vertices
    grad_weights = torch.cat(parts_weights) if need_weights else None
    grad_vertices = torch.cat(parts_vertices, dim=2) if need_vertices else None
    return grad_flat, grad_weights, grad_vertices



def offset_basis(weight_sums: torch.Tensor) -> torch.Tensor:
    """The ``(6, 3 * N)`` basis of the per-vertex offsets ``s_n c_0 + c_1`` of placement.

    Args:
        weight_sums: ``(N,)`` row sums ``s`` of the skinning weights.

    Returns:
        Row ``3 k + i`` holds ``s`` (``k = 0``) or ones (``k = 1``) at coordinate ``i`` of
        every vertex and zeros elsewhere, so that ``[c_0, c_1] @ basis``, for
        ``c_0, c_1`` ``(B, 3)``, is ``s_n c_0 + c_1`` for every vertex ``n`` in the
        ``(N, 3)`` layout, flattened. A :class:`~kornia_tpose.kernels.KernelCache` keeps it.

    Example:
        >>> basis = offset_basis(torch.tensor([1.0, 0.5]))
        >>> (torch.tensor([[1.0, 2.0, 3.0, 10.0, 20.0, 30.0]]) @ basis).view(2, 3)
        tensor([[11.0000, 22.0000, 33.0000],
                [10.5000, 21.0000, 31.5000]])
    """
    check_floating(weight_sums, "weight_sums")
    check_shape(weight_sums, ["N"], "weight_sums")
    n = weight_sums.shape[0]
    basis = weight_sums.new_zeros(2, 3, n, 3)
    for i in range(3):
        basis[0, i, :, i] = weight_sums
        basis[1, i, :, i] = 1.0
    return basis.view(6, 3 * n)



class _PlaceBody(torch.autograd.Function):
    """The posed vertices ``(B, N, 3)`` from the skinned canonical vertices ``(B, 3, N)``.

    ``vertices = R0 canonical + s shift (+ transl)``: one product that also transposes
    into the ``(B, N, 3)`` layout (BLAS transposes far faster than a strided copy), the
    offsets one more, ``(B, 3k) x (3k, 3N)`` with the :func:`offset_basis` (exact: it
    holds ``s``, ones and zeros). The backward gathers the gradient back into the
    coordinate-major layout with one product. It is made of differentiable
    operations, so double backward works.
    """

    @staticmethod
    def forward(ctx, skinned, rotation, coefficients, basis):  # noqa: ANN001, ANN205, D102
        b = skinned.shape[0]
        vertices = torch.bmm(skinned.transpose(1, 2), rotation.transpose(1, 2))
        vertices.view(b, basis.shape[1]).addmm_(coefficients, basis)
        ctx.save_for_backward(skinned, rotation, coefficients, basis)
        return vertices

    @staticmethod
    def backward(ctx, grad_vertices):  # noqa: ANN001, ANN205, D102
        skinned, rotation, coefficients, basis = ctx.saved_tensors
        return _place_grads(skinned, rotation, coefficients, basis, grad_vertices,
                           ctx.needs_input_grad[:4])


def _place_grads(skinned, rotation, coefficients, basis, grad_vertices, needs):  # noqa: ANN001, ANN201
    """The gradients of :class:`_PlaceBody` for ``(skinned, rotation, coefficients, basis)``.

    Made of differentiable operations (so double backward works); ``needs`` says which
    are wanted.
    """
    b = skinned.shape[0]
    grads = [None] * 4
    grad_vertices = grad_vertices.contiguous()  # e.g. the stride-0 gradient of a sum
    if needs[0]:  # (BLAS is slow here unless R^T is a contiguous operand)
        inverse = rotation.transpose(1, 2).contiguous()
        grads[0] = torch.bmm(inverse, grad_vertices.transpose(1, 2))
    if needs[1]:
        grads[1] = torch.bmm(skinned, grad_vertices).transpose(1, 2)
    flat_grad = grad_vertices.view(b, basis.shape[1])
    if needs[2]:
        grads[2] = flat_grad @ basis.t()
    if needs[3]:
        grads[3] = coefficients.t() @ flat_grad
    return tuple(grads)


class _FusedSkinAndPlace(torch.autograd.Function):
    """:class:`_BlendAndSkin` then :class:`_PlaceBody`, the forward by the native kernel.

    Inputs ``(flat, weights, vertices, rotation, coefficients, basis, weight_sums,
    fused, slots)`` (``slots``: what ``fused.accepted_slots`` gave); outputs
    ``(skinned (B, 3, N), vertices (B, N, 3))``. The backward is the two functions' (the
    same formulas on the same saved tensors), so the gradients,
    double backward included, are the PyTorch path's; ``weight_sums`` (the kernel's
    ``s``) gets its gradient through ``basis``, as there.
    """

    @staticmethod
    def forward(ctx, flat, weights, vertices, rotation, coefficients, basis, weight_sums,  # noqa: ANN001, ANN205, D102
                fused, slots):
        ctx.set_materialize_grads(False)
        # skin_and_place has asked fused.accepted_slots for these very tensors (slots)
        skinned, placed = fused._launch(
            SkinningInputs(flat, vertices, weights, weight_sums, rotation, coefficients),
            slots)
        ctx.save_for_backward(flat, weights, vertices, skinned, rotation, coefficients, basis)
        ctx.fused, ctx.slots = fused, slots
        return skinned, placed

    @staticmethod
    def backward(ctx, grad_skinned, grad_vertices):  # noqa: ANN001, ANN205, D102
        flat, weights, vertices, skinned, rotation, coefficients, basis = ctx.saved_tensors
        needs = ctx.needs_input_grad
        skin_needed = any(needs[:3])
        place = [None] * 4
        if grad_vertices is not None:
            place = _place_grads(skinned, rotation, coefficients, basis, grad_vertices,
                                 (skin_needed, needs[3], needs[4], needs[5]))
        grad = grad_skinned
        if place[0] is not None:
            grad = place[0] if grad is None else grad + place[0]
        skin = [None] * 3
        if skin_needed and grad is not None:
            native = None
            if not torch.is_grad_enabled() and not needs[1]:  # no double backward, weights
                native = ctx.fused.backward(flat, ctx.slots, vertices, grad, needs[2])
            if native is not None:  # the kernel's backward, with the vertices' few joints
                skin = [native[0] if needs[0] else None, None, native[1]]
            else:
                skin = _skin_grads(flat, weights, vertices, grad, needs[:3])
        return (*skin, *place[1:], None, None, None)


