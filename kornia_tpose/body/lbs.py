"""Linear blend skinning: the pure functions behind :class:`~kornia_tpose.body.smpl.SMPL`.

The SMPL forward pass (Loper et al. 2015) is, for shape ``beta`` and per-joint
rotations ``R``:

1. shaped rest vertices ``v_shaped = T + S beta`` (:func:`blend_shapes`);
2. rest joints ``J = W_J v_shaped`` (:func:`regress_joints`; because it is linear,
   ``J = W_J T + (W_J S) beta``, which :func:`shaped_joints` evaluates without
   touching the vertices);
3. pose-corrected vertices ``v_posed = v_shaped + P (R_1..23 - I)``
   (:func:`pose_features`, :func:`blend_shapes`);
4. the kinematic chain: world rotation and position of every joint
   (:func:`kinematic_chain`), turned into transforms relative to the rest pose
   (:func:`relative_transforms`);
5. skinning ``v = sum_j w_j A_j v_posed`` (:func:`skin_vertices`).

:func:`lbs` chains them. Every function is batched over a leading ``B``, works in
float32 and float64 on any device and is differentiable.

Convention:
    Rotation matrices act on column vectors. ``parents[j]`` is the parent of joint
    ``j`` and ``parents[0] = -1`` (the root). The pose-feature vector is the
    row-major flattening of ``R_j - I`` for joints ``1..J-1`` in joint order (the
    layout of SMPL's ``posedirs``). Transforms are ``(B, J, 3, 4)`` ``[R | t]``
    mapping rest-pose points to posed points.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass

import torch

from kornia_tpose.body.fused_skinning import FusedSkinning, SkinningInputs
from kornia_tpose.core.check import check_floating, check_shape
from kornia_tpose.core.workspace import scratch

__all__ = [
    "LBSOutput",
    "blend_shapes",
    "regress_joints",
    "shaped_joints",
    "pose_features",
    "tree_levels",
    "kinematic_chain",
    "relative_transforms",
    "skinning_transforms",
    "skin_vertices",
    "articulate",
    "offset_basis",
    "lbs",
]


def blend_shapes(
    coefficients: torch.Tensor, directions: torch.Tensor, base: torch.Tensor | None = None
) -> torch.Tensor:
    """Linear blend shapes ``(B, 3, N)``: ``base + sum_k coefficients[:, k] * directions[k]``.

    Args:
        coefficients: ``(B, K)`` shape coefficients (betas) or pose features.
        directions: ``(K, 3 * N)`` the blend directions, coordinate-major (see the module
            convention): SMPL's ``shapedirs`` ``(N, 3, K)`` is
            ``shapedirs.permute(2, 1, 0).reshape(K, 3 * N)``.
        base: ``(3, N)`` or ``(3 * N,)`` offsets added to every result (the template).

    Returns:
        ``(B, 3, N)`` the blended point fields, coordinate-major.

    Example:
        >>> import torch
        >>> blend_shapes(torch.ones(2, 4), torch.ones(4, 3 * 5)).shape
        torch.Size([2, 3, 5])
    """
    b = coefficients.shape[0]
    if base is None:
        flat = coefficients @ directions
    else:
        flat = torch.addmm(base.reshape(1, -1), coefficients, directions)
    return flat.reshape(b, 3, directions.shape[1] // 3)


def regress_joints(regressor: torch.Tensor, vertices: torch.Tensor) -> torch.Tensor:
    """Joint locations ``(B, J, 3)`` as fixed linear combinations of vertices.

    Args:
        regressor: ``(J, N)`` the regression matrix (rows usually sum to one).
        vertices: ``(B, N, 3)``.
    """
    return torch.matmul(regressor, vertices)


def shaped_joints(
    betas: torch.Tensor, joint_template: torch.Tensor, joint_shapedirs: torch.Tensor
) -> torch.Tensor:
    """Rest joints ``(B, J, 3)`` of the shaped body without regressing all vertices.

    Equal to ``regress_joints(W_J, v_template + blend_shapes(betas, shapedirs))``
    because joint regression is linear.

    Args:
        betas: ``(B, K)``.
        joint_template: ``(J, 3)`` = ``W_J @ v_template``.
        joint_shapedirs: ``(K, J * 3)`` = ``W_J`` applied to every shape direction.
    """
    offsets = (betas @ joint_shapedirs).reshape(betas.shape[0], joint_template.shape[0], 3)
    return joint_template + offsets


def pose_features(rotmats: torch.Tensor) -> torch.Tensor:
    """The pose-blend-shape input ``(B, (J - 1) * 9)``: ``R_j - I`` for the non-root joints.

    Args:
        rotmats: ``(B, J, 3, 3)`` per-joint rotations relative to the parent.
    """
    eye = torch.eye(3, dtype=rotmats.dtype, device=rotmats.device)
    return (rotmats[:, 1:] - eye).reshape(rotmats.shape[0], (rotmats.shape[1] - 1) * 9)


@dataclass(frozen=True)
class _Level:
    """Joints at one depth of the tree and where their parents sit in the level above."""

    joints: slice | tuple[int, ...]
    parent_positions: slice | tuple[int, ...]


def _as_index(values: Sequence[int]) -> slice | tuple[int, ...]:
    values = tuple(values)
    if values == tuple(range(values[0], values[0] + len(values))):
        return slice(values[0], values[0] + len(values))
    return values


@functools.lru_cache(maxsize=64)
def tree_levels(parents: tuple[int, ...]) -> tuple[tuple[_Level, ...], tuple[int, ...] | None]:
    """Group the joints of a kinematic tree by depth.

    Args:
        parents: ``parents[j]`` is the parent of joint ``j``; ``parents[0] = -1`` and every
            parent index is smaller than its child's.

    Returns:
        The levels below the root (each with its joints and their parents' positions in
        the previous level) and the permutation from level order back to joint order
        (``None`` when the joints are already sorted by depth, as in SMPL).
    """
    if not parents or parents[0] != -1:
        raise ValueError(f"parents: expected parents[0] == -1, got {list(parents)[:1]}")
    depth = [0] * len(parents)
    for j in range(1, len(parents)):
        if not 0 <= parents[j] < j:
            raise ValueError(
                f"parents: expected 0 <= parents[{j}] < {j} (topological order), "
                f"got {parents[j]}"
            )
        depth[j] = depth[parents[j]] + 1
    by_level: list[list[int]] = [[] for _ in range(max(depth) + 1)]
    for j, d in enumerate(depth):
        by_level[d].append(j)
    levels = []
    for d in range(1, len(by_level)):
        previous = {joint: k for k, joint in enumerate(by_level[d - 1])}
        positions = [previous[parents[j]] for j in by_level[d]]
        levels.append(_Level(_as_index(by_level[d]), _as_index(positions)))
    order = [j for level in by_level for j in level]
    inverse = [0] * len(order)
    for k, j in enumerate(order):
        inverse[j] = k
    return tuple(levels), (None if order == list(range(len(order))) else tuple(inverse))


def _parents_tuple(parents: torch.Tensor | Sequence[int]) -> tuple[int, ...]:
    if isinstance(parents, torch.Tensor):
        return tuple(int(p) for p in parents.tolist())
    return tuple(int(p) for p in parents)


@functools.lru_cache(maxsize=256)
def _index_tensor(values: tuple[int, ...], device: torch.device) -> torch.Tensor:
    return torch.tensor(values, dtype=torch.long, device=device)


def _compose(parent: torch.Tensor, local: torch.Tensor) -> torch.Tensor:
    """``[Rp | tp] [R | t] = [Rp R | Rp t + tp]`` on ``(n, 4, 3, B)`` columns (see below)."""
    composed = (parent[:, None, :3] * local[:, :, :, None]).sum(2)
    composed[:, 3] += parent[:, 3]
    return composed


@functools.lru_cache(maxsize=64)
def _ancestor_steps(parents: tuple[int, ...], canonical: bool) -> tuple[tuple[int, ...], ...]:
    """The gathers of :func:`_chain_columns`' pointer jumping.

    Each gathers ``J + 1`` positions: the ``J`` joints' and an identity at position ``J``.
    Step ``s`` composes every joint's transform with the one ``2^s`` generations up
    (the identity once past the root): ``ceil(log2(depth + 1))`` steps in all (3 for
    SMPL's canonical chain, whose root is the identity). Validates the tree.
    """
    tree_levels(parents)
    j = len(parents)
    up = [j if p < 0 or (canonical and p == 0) else p for p in parents]
    if canonical:
        up[0] = j
    steps = []
    while any(a != j for a in up):
        steps.append((*up, j))
        up = [a if a == j else up[a] for a in up]
    return tuple(steps)


def _chain_columns(
    rotmats: torch.Tensor, rest_joints: torch.Tensor, parents: torch.Tensor | Sequence[int],
    canonical: bool,
) -> tuple[torch.Tensor, torch.Tensor]:
    """The skinning transforms and posed joints of a chain, in joint-major columns.

    The transforms ``A_j`` of :func:`relative_transforms` compose directly:
    ``A_j = A_parent [R_j | J_j - R_j J_j]`` with ``A_root = [R_0 | J_0 - R_0 J_0]``,
    and the posed joints are ``A_j J_j``. They are evaluated on *columns*
    ``(J, 4, 3, B)``: ``columns[j, k, i, b]`` is row ``i`` of column ``k`` of ``[R | t]``
    (``k = 3``: the translation) for joint ``j`` of batch element ``b``; with the batch
    innermost every product is one vectorised operation over all joints and batch
    elements, instead of ``B * J`` tiny matrix products. The products along each
    root-to-joint path are gathered by pointer jumping (every joint composed with its
    ancestor ``1, 2, 4, ...`` generations up): 3 steps for SMPL rather than 8 depths.

    Args:
        rotmats: ``(B, J, 3, 3)`` rotations relative to the parent (index 0: global).
        rest_joints: ``(B, J, 3)``.
        parents: ``(J,)`` parent indices.
        canonical: replace the root rotation by the identity (``rotmats[:, 0]`` unused).

    Returns:
        ``(columns (J, 4, 3, B), joints (J, 3, B))``.
    """
    steps = _ancestor_steps(_parents_tuple(parents), canonical)
    b, j = rotmats.shape[:2]
    joints = rest_joints.permute(1, 2, 0)  # (J, 3, B)
    rotations = rotmats.permute(1, 3, 2, 0)  # (J, column, row, B)
    identity = torch.eye(4, 3, dtype=rotmats.dtype, device=rotmats.device)
    identity = identity[None, :, :, None].expand(1, 4, 3, b)
    turned = (rotations * joints[:, :, None]).sum(1)  # R_j J_j
    columns = torch.cat([rotations, (joints - turned)[:, None]], dim=1)
    # position J: the identity; a canonical root is [I | 0] too
    columns = torch.cat([identity, columns[1:], identity] if canonical else [columns, identity])
    for step in steps:
        columns = _compose(columns.index_select(0, _index_tensor(step, columns.device)),
                           columns)
    columns = columns[:j]
    posed = (columns[:, :3] * joints[:, :, None]).sum(1) + columns[:, 3]
    return columns, posed


def kinematic_chain(
    rotmats: torch.Tensor,
    rest_joints: torch.Tensor,
    parents: torch.Tensor | Sequence[int],
) -> tuple[torch.Tensor, torch.Tensor]:
    """World rotations and positions of every joint (forward kinematics).

    All joints and batch elements are composed at once, ``ceil(log2(depth + 1))``
    times (pointer jumping: 4 steps for SMPL's 24 joints), so the cost barely grows
    with the size of the tree.

    Args:
        rotmats: ``(B, J, 3, 3)`` rotations relative to the parent (index 0: global).
        rest_joints: ``(B, J, 3)`` joint locations in the rest pose.
        parents: ``(J,)`` parent indices, ``parents[0] = -1``, parents before children.

    Returns:
        ``(world_rotmats (B, J, 3, 3), world_joints (B, J, 3))``. The root stays at its
        rest location: ``world_joints[:, 0] = rest_joints[:, 0]``.

    Convention:
        ``world_R[j] = world_R[parent] @ R[j]`` and
        ``world_J[j] = world_J[parent] + world_R[parent] @ (J[j] - J[parent])``.
    """
    columns, joints = _chain_columns(rotmats, rest_joints, parents, canonical=False)
    return columns[:, :3].permute(3, 0, 2, 1).contiguous(), joints.permute(2, 0, 1).contiguous()


def skinning_transforms(
    rotmats: torch.Tensor,
    rest_joints: torch.Tensor,
    parents: torch.Tensor | Sequence[int],
    *,
    canonical: bool = False,
) -> tuple[torch.Tensor, torch.Tensor]:
    """The per-joint skinning transforms and the posed joints, in one pass of the chain.

    Equal to :func:`relative_transforms` of :func:`kinematic_chain`'s result, without
    going through the world rotations.

    Args:
        rotmats: ``(B, J, 3, 3)`` rotations relative to the parent (index 0: global).
        rest_joints: ``(B, J, 3)`` joint locations in the rest pose.
        parents: ``(J,)`` parent indices, ``parents[0] = -1``, parents before children.
        canonical: replace the root rotation by the identity (``rotmats[:, 0]`` unused).

    Returns:
        ``(transforms (B, J, 3, 4), joints (B, J, 3))``: ``transforms[:, j]`` maps a
        rest-pose point rigidly attached to joint ``j`` to its posed place.
    """
    columns, joints = _chain_columns(rotmats, rest_joints, parents, canonical)
    return columns.permute(3, 0, 2, 1).contiguous(), joints.permute(2, 0, 1).contiguous()


def relative_transforms(
    world_rotmats: torch.Tensor, world_joints: torch.Tensor, rest_joints: torch.Tensor
) -> torch.Tensor:
    """Per-joint transforms ``(B, J, 3, 4)`` from rest-pose points to posed points.

    ``A_j x = world_R_j (x - rest_J_j) + world_J_j``: a point attached rigidly to joint
    ``j`` is moved from the rest pose into the posed frame.
    """
    shift = world_joints - (world_rotmats @ rest_joints.unsqueeze(-1)).squeeze(-1)
    return torch.cat([world_rotmats, shift.unsqueeze(-1)], dim=-1)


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
#: (they stay in cache, and one buffer serves every block), and of at least ``_MIN_BLOCK``
#: vertices.
_BLOCK_BYTES = 1 << 23
_MIN_BLOCK = 128


def _chunks(batch: int, n: int, dtype: torch.dtype) -> list[slice]:
    """Vertex ranges whose blended transforms (``12 * batch`` values each) stay in cache."""
    size = max(_MIN_BLOCK, min(n, _BLOCK_BYTES // max(12 * batch * dtype.itemsize, 1)))
    return [slice(i, min(i + size, n)) for i in range(0, n, size)]


def _block_buffer(like: torch.Tensor, batch: int, parts: list[slice]) -> torch.Tensor:
    """One flat buffer for the ``(B * 12, n)`` values of the largest block.

    On the CPU it is the thread's kept :func:`~kornia_tpose.core.workspace.scratch`
    buffer: fresh 8 MiB on every call would cost some 2000 page faults whenever the
    allocator has given the memory back (after any other large workload).
    """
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
        parts = _chunks(b, n, vertices.dtype)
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
    parts = _chunks(b, n, vertices.dtype)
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
    for part in _chunks(b, n, vertices.dtype):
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
    grad_weights = torch.cat(parts_weights) if need_weights else None
    grad_vertices = torch.cat(parts_vertices, dim=2) if need_vertices else None
    return grad_flat, grad_weights, grad_vertices


def skin_vertices(
    vertices: torch.Tensor, weights: torch.Tensor, transforms: torch.Tensor
) -> torch.Tensor:
    """Linear blend skinning ``v'_n = sum_j weights[n, j] A_j v_n``.

    The per-vertex blended transforms come from the matrix product
    ``(B * 12, J) x (J, N)``, evaluated a block of vertices at a time and applied to
    the block's vertices at once (so they never occupy memory whole).

    Args:
        vertices: ``(B, 3, N)`` rest-pose (pose-corrected) vertices, coordinate-major.
        weights: ``(N, J)`` skinning weights.
        transforms: ``(B, J, 3, 4)`` from :func:`relative_transforms`.

    Returns:
        ``(B, 3, N)`` skinned vertices, coordinate-major.
    """
    b, j = transforms.shape[:2]
    flat = transforms.permute(0, 3, 2, 1).reshape(b * 12, j)  # (B, column, row, J)
    return _BlendAndSkin.apply(flat, weights, vertices)


@dataclass
class LBSOutput:
    """What :func:`lbs` returns (all in the model's canonical body frame).

    Attributes:
        vertices: ``(B, N, 3)`` posed vertices, global orientation applied.
        joints: ``(B, J, 3)`` posed joints, global orientation applied.
        canonical_vertices: ``(B, N, 3)`` posed vertices with the root rotation replaced by
            the identity: a transposed view of the coordinate-major skinning result (not
            contiguous; ``.contiguous()`` copies it where a layout matters).
        canonical_joints: ``(B, J, 3)`` the joints likewise.
    """

    vertices: torch.Tensor
    joints: torch.Tensor
    canonical_vertices: torch.Tensor
    canonical_joints: torch.Tensor


def offset_basis(weight_sums: torch.Tensor) -> torch.Tensor:
    """The ``(6, 3 * N)`` basis of the per-vertex offsets ``s_n c_0 + c_1`` of :func:`articulate`.

    Args:
        weight_sums: ``(N,)`` row sums ``s`` of the skinning weights.

    Returns:
        Row ``3 k + i`` holds ``s`` (``k = 0``) or ones (``k = 1``) at coordinate ``i`` of
        every vertex and zeros elsewhere, so that ``[c_0, c_1] @ basis``, for
        ``c_0, c_1`` ``(B, 3)``, is ``s_n c_0 + c_1`` for every vertex ``n`` in the
        ``(N, 3)`` layout, flattened. Body models build it once, as a buffer.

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
    fused)``; outputs ``(skinned (B, 3, N), vertices (B, N, 3))``. The backward is the
    two functions' (the same formulas on the same saved tensors), so the gradients,
    double backward included, are the PyTorch path's; ``weight_sums`` (the kernel's
    ``s``) gets its gradient through ``basis``, as there.
    """

    @staticmethod
    def forward(ctx, flat, weights, vertices, rotation, coefficients, basis, weight_sums,  # noqa: ANN001, ANN205, D102
                fused):
        ctx.set_materialize_grads(False)
        # articulate has asked fused.accepts for these very tensors
        skinned, placed = fused._launch(
            SkinningInputs(flat, vertices, weights, weight_sums, rotation, coefficients))
        ctx.save_for_backward(flat, weights, vertices, skinned, rotation, coefficients, basis)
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
            skin = _skin_grads(flat, weights, vertices, grad, needs[:3])
        return (*skin, *place[1:], None, None)


def articulate(
    rotmats: torch.Tensor,
    v_posed: torch.Tensor,
    rest_joints: torch.Tensor,
    parents: torch.Tensor | Sequence[int],
    lbs_weights: torch.Tensor,
    weight_sums: torch.Tensor | None = None,
    transl: torch.Tensor | None = None,
    basis: torch.Tensor | None = None,
    fused: FusedSkinning | None = None,
) -> LBSOutput:
    """Steps 4-5 of :func:`lbs`: the kinematic chain and skinning of pose-corrected vertices.

    The chain runs once, with the root rotation replaced by the identity (the
    canonical body); the global rotation ``R0`` is then applied rigidly about the root
    joint ``J0``: since skinning is linear in the transforms,
    ``v = R0 v_canonical + s (J0 - R0 J0)`` with ``s = sum_j w_j`` (1 for SMPL), which
    equals skinning with the rotated chain exactly.

    Args:
        rotmats: ``(B, J, 3, 3)`` per-joint rotations (index 0: global orientation).
        v_posed: ``(B, 3, N)`` shaped and pose-corrected rest vertices, coordinate-major.
        rest_joints: ``(B, J, 3)`` shaped rest joints.
        parents: ``(J,)`` parent indices.
        lbs_weights: ``(N, J)`` skinning weights.
        weight_sums: ``(N,)`` row sums of ``lbs_weights`` (computed when omitted).
        transl: ``(B, 3)`` translation added to the posed vertices and joints (not to the
            canonical ones).
        basis: ``(6, 3 * N)`` the :func:`offset_basis` of ``weight_sums`` (built when
            omitted).
        fused: a :class:`~kornia_tpose.body.fused_skinning.FusedSkinning` (a body
            model's): the forward values of skinning and placement by the native kernel
            where it applies (float32 on the CPU; see there), the gradients as below.
    """
    b = rotmats.shape[0]
    columns, canonical_joints = _chain_columns(rotmats, rest_joints, parents, canonical=True)
    canonical_joints = canonical_joints.permute(2, 0, 1).contiguous()
    root_r = rotmats[:, 0]
    root_j = rest_joints[:, 0]
    shift = root_j - (root_r @ root_j.unsqueeze(-1)).squeeze(-1)
    offset = shift if transl is None else shift + transl
    if weight_sums is None:
        weight_sums = lbs_weights.sum(-1)
    flat = columns.permute(3, 1, 2, 0).reshape(b * 12, rotmats.shape[1])  # (B, column, row, J)
    if basis is None:
        basis = offset_basis(weight_sums)
    moved = torch.zeros_like(shift) if transl is None else transl
    coefficients = torch.cat([shift, moved], dim=1)
    if fused is not None and fused.accepts(
        SkinningInputs(flat, v_posed, lbs_weights, weight_sums, root_r, coefficients)
    ):
        skinned, vertices = _FusedSkinAndPlace.apply(
            flat, lbs_weights, v_posed, root_r, coefficients, basis, weight_sums, fused)
    else:
        skinned = _BlendAndSkin.apply(flat, lbs_weights, v_posed)
        vertices = _PlaceBody.apply(skinned, root_r, coefficients, basis)
    joints = canonical_joints @ root_r.transpose(-1, -2) + offset[:, None]
    return LBSOutput(
        vertices=vertices,
        joints=joints,
        # The skinning result itself, seen as (B, N, 3): no copy (strides (3N, 1, N)).
        canonical_vertices=skinned.transpose(1, 2),
        canonical_joints=canonical_joints,
    )


def lbs(
    rotmats: torch.Tensor,
    betas: torch.Tensor,
    v_template: torch.Tensor,
    shapedirs: torch.Tensor,
    posedirs: torch.Tensor,
    joint_template: torch.Tensor,
    joint_shapedirs: torch.Tensor,
    parents: torch.Tensor | Sequence[int],
    lbs_weights: torch.Tensor,
    weight_sums: torch.Tensor | None = None,
) -> LBSOutput:
    """The full SMPL-style forward pass (without translation).

    Blend shapes and joint regression (steps 1-3 of the module docstring), then
    :func:`articulate` (the chain and skinning; see there for how the global
    orientation is applied).

    Args:
        rotmats: ``(B, J, 3, 3)`` per-joint rotations (index 0: global orientation).
        betas: ``(B, K)`` shape coefficients.
        v_template: ``(N, 3)`` template vertices.
        shapedirs: ``(K, 3 * N)`` shape directions, coordinate-major
            (see :func:`blend_shapes`).
        posedirs: ``((J - 1) * 9, 3 * N)`` pose directions, coordinate-major.
        joint_template: ``(J, 3)`` regressed template joints.
        joint_shapedirs: ``(K, J * 3)`` regressed shape directions (joint-major).
        parents: ``(J,)`` parent indices.
        lbs_weights: ``(N, J)`` skinning weights.
        weight_sums: ``(N,)`` row sums of ``lbs_weights`` (computed when omitted).

    Example:
        >>> import torch
        >>> from kornia_tpose.body.synthetic import synthetic_smpl
        >>> m = synthetic_smpl()
        >>> out = lbs(torch.eye(3).expand(1, 24, 3, 3), torch.zeros(1, 10), m.v_template,
        ...           m.shapedirs, m.posedirs, m.joint_template, m.joint_shapedirs,
        ...           m.parents, m.lbs_weights)
        >>> torch.allclose(out.vertices[0], m.v_template, atol=1e-6)
        True
    """
    b, n = rotmats.shape[0], v_template.shape[0]
    rest_joints = shaped_joints(betas, joint_template, joint_shapedirs)
    v_shaped = blend_shapes(betas, shapedirs, v_template.t())
    v_posed = torch.addmm(
        v_shaped.reshape(b, 3 * n), pose_features(rotmats), posedirs
    ).reshape(b, 3, n)
    return articulate(rotmats, v_posed, rest_joints, parents, lbs_weights, weight_sums)
