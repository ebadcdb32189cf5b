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

:func:`lbs` chains them (steps 1 and 3 as one product, :func:`posed_rest_vertices`;
steps 4 and 5 as :func:`articulate`). Every function is batched over a leading ``B``,
works in float32 and float64 on any device and is differentiable.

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

from kornia_tpose.core.precision import own_precision
from kornia_tpose.kernels import KernelCache, blend_product, skin, skin_and_place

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
    "stack_blend_dirs",
    "posed_rest_vertices",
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
    # Three (n, 4, 3, B) products summed in order: the same values as one (n, 4, 3, 3, B)
    # product reduced over the columns, in operations a third of its size.
    composed = parent[:, None, 0] * local[:, :, 0, None]
    composed = composed + parent[:, None, 1] * local[:, :, 1, None]
    composed = composed + parent[:, None, 2] * local[:, :, 2, None]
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
        index = _index_tensor(step, columns.device)
        # the same values either way; under autograd, indexing (whose backward accumulates
        # in index order in one pass) rather than index_select (a scatter per step)
        gathered = columns[index] if columns.requires_grad else columns.index_select(0, index)
        columns = _compose(gathered, columns)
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

    Args:
        world_rotmats: ``(B, J, 3, 3)`` the joints' rotations in the world (posed) frame.
        world_joints: ``(B, J, 3)`` the posed joint positions.
        rest_joints: ``(B, J, 3)`` the rest-pose joint positions.

    Returns:
        ``(B, J, 3, 4)`` the transforms ``[world_R_j | world_J_j - world_R_j rest_J_j]``.
    """
    shift = world_joints - (world_rotmats @ rest_joints.unsqueeze(-1)).squeeze(-1)
    return torch.cat([world_rotmats, shift.unsqueeze(-1)], dim=-1)


def skin_vertices(
    vertices: torch.Tensor, weights: torch.Tensor, transforms: torch.Tensor
) -> torch.Tensor:
    """Linear blend skinning ``v'_n = sum_j weights[n, j] A_j v_n``.

    Args:
        vertices: ``(B, 3, N)`` rest-pose (pose-corrected) vertices, coordinate-major.
        weights: ``(N, J)`` skinning weights.
        transforms: ``(B, J, 3, 4)`` from :func:`relative_transforms`.

    Returns:
        ``(B, 3, N)`` skinned vertices, coordinate-major (computed by
        :func:`kornia_tpose.kernels.skin`).
    """
    return skin(transforms, weights, vertices)


@dataclass
class LBSOutput:
    """What :func:`lbs` returns (all in the model's canonical body frame).

    Attributes:
        vertices: ``(B, N, 3)`` posed vertices, global orientation applied.
        joints: ``(B, J, 3)`` posed joints, global orientation applied.
        canonical_vertices: ``(B, N, 3)`` posed vertices with the root rotation replaced by
            the identity (contiguous, like every field).
        canonical_joints: ``(B, J, 3)`` the joints likewise.
    """

    vertices: torch.Tensor
    joints: torch.Tensor
    canonical_vertices: torch.Tensor
    canonical_joints: torch.Tensor




def articulate(
    rotmats: torch.Tensor,
    v_posed: torch.Tensor,
    rest_joints: torch.Tensor,
    parents: torch.Tensor | Sequence[int],
    lbs_weights: torch.Tensor,
    *,
    transl: torch.Tensor | None = None,
    cache: KernelCache | None = None,
) -> LBSOutput:
    """Steps 4-5 of :func:`lbs`: the kinematic chain and skinning of pose-corrected vertices.

    The chain runs once, with the root rotation replaced by the identity (the
    canonical body); the global rotation ``R0`` is then applied rigidly about the root
    joint ``J0``: since skinning is linear in the transforms,
    ``v = R0 v_canonical + s (J0 - R0 J0)`` with ``s = sum_j w_j`` (1 for SMPL), which
    equals skinning with the rotated chain exactly (both by
    :func:`kornia_tpose.kernels.skin_and_place`).

    Args:
        rotmats: ``(B, J, 3, 3)`` per-joint rotations (index 0: global orientation).
        v_posed: ``(B, 3, N)`` shaped and pose-corrected rest vertices, coordinate-major.
        rest_joints: ``(B, J, 3)`` shaped rest joints.
        parents: ``(J,)`` parent indices.
        lbs_weights: ``(N, J)`` skinning weights.
        transl: ``(B, 3)`` translation added to the posed vertices and joints (not to the
            canonical ones).
        cache: the body model's :class:`~kornia_tpose.kernels.KernelCache` (what the
            kernels keep between calls; the results are the same without it).

    Under ``torch.autocast`` it runs in ``lbs_weights``' dtype with autocast off, its
    floating inputs cast to it (:mod:`kornia_tpose.core.precision`).
    """
    with own_precision(lbs_weights) as precision:
        if precision.active:
            rotmats, v_posed, rest_joints, transl = (
                precision.cast(t) for t in (rotmats, v_posed, rest_joints, transl))
        return _articulate(rotmats, v_posed, rest_joints, parents, lbs_weights,
                           transl=transl, cache=cache)


def _articulate(
    rotmats: torch.Tensor,
    v_posed: torch.Tensor,
    rest_joints: torch.Tensor,
    parents: torch.Tensor | Sequence[int],
    lbs_weights: torch.Tensor,
    *,
    transl: torch.Tensor | None,
    cache: KernelCache | None,
) -> LBSOutput:
    columns, canonical_joints = _chain_columns(rotmats, rest_joints, parents, canonical=True)
    canonical_joints = canonical_joints.permute(2, 0, 1).contiguous()
    root_r = rotmats[:, 0]
    root_j = rest_joints[:, 0]
    shift = root_j - (root_r @ root_j.unsqueeze(-1)).squeeze(-1)
    offset = shift if transl is None else shift + transl
    canonical, vertices = skin_and_place(
        columns.permute(3, 0, 2, 1), v_posed, lbs_weights, rotation=root_r, shift=shift,
        transl=transl, cache=cache)
    joints = canonical_joints @ root_r.transpose(-1, -2) + offset[:, None]
    return LBSOutput(
        vertices=vertices,
        joints=joints,
        canonical_vertices=canonical,
        canonical_joints=canonical_joints,
    )


def stack_blend_dirs(
    v_template: torch.Tensor, shapedirs: torch.Tensor, posedirs: torch.Tensor
) -> torch.Tensor:
    """The template, shape and pose directions as one ``(1 + K + P, 3 * N)`` matrix.

    Row 0 is the template, then the ``K`` shape and ``P`` pose directions, all
    coordinate-major (see :func:`blend_shapes`), so that the shaped and pose-corrected
    vertices are one product: ``[1, betas, pose_features] @ blend_dirs``
    (:func:`posed_rest_vertices`).

    Args:
        v_template: ``(N, 3)`` template vertices.
        shapedirs: ``(K, 3 * N)`` shape directions, coordinate-major.
        posedirs: ``(P, 3 * N)`` pose directions, coordinate-major.
    """
    n = v_template.shape[0]
    return torch.cat([v_template.t().reshape(1, 3 * n), shapedirs, posedirs])


def posed_rest_vertices(
    rotmats: torch.Tensor,
    betas: torch.Tensor,
    blend_dirs: torch.Tensor,
    *,
    cache: KernelCache | None = None,
) -> torch.Tensor:
    """Steps 1 and 3 of the module docstring: ``T + S beta + P (R_1..J-1 - I)``, ``(B, 3, N)``.

    One product ``[1, betas, pose_features(rotmats)] @ blend_dirs`` (by
    :func:`kornia_tpose.kernels.blend_product`).

    Args:
        rotmats: ``(B, J, 3, 3)`` per-joint rotations.
        betas: ``(B, K)`` shape coefficients (as many as ``blend_dirs`` has directions).
        blend_dirs: ``(1 + K + P, 3 * N)`` from :func:`stack_blend_dirs`.
        cache: the body model's :class:`~kornia_tpose.kernels.KernelCache`.
    """
    b = rotmats.shape[0]
    coefficients = torch.cat([betas.new_ones(b, 1), betas, pose_features(rotmats)], dim=1)
    flat = blend_product(coefficients, blend_dirs, cache=cache)
    return flat.reshape(b, 3, blend_dirs.shape[1] // 3)


def lbs(
    rotmats: torch.Tensor,
    betas: torch.Tensor,
    blend_dirs: torch.Tensor,
    joint_template: torch.Tensor,
    joint_shapedirs: torch.Tensor,
    parents: torch.Tensor | Sequence[int],
    lbs_weights: torch.Tensor,
    *,
    transl: torch.Tensor | None = None,
    cache: KernelCache | None = None,
) -> LBSOutput:
    """The full SMPL-style forward pass: what :class:`~kornia_tpose.body.smpl.SMPL` runs.

    Blend shapes and pose corrections (:func:`posed_rest_vertices`), the rest joints
    (:func:`shaped_joints`), then :func:`articulate` (the chain and skinning; see there
    for how the global orientation is applied).

    Args:
        rotmats: ``(B, J, 3, 3)`` per-joint rotations (index 0: global orientation).
        betas: ``(B, K)`` shape coefficients.
        blend_dirs: ``(1 + K + (J - 1) * 9, 3 * N)`` the template, shape and pose
            directions (:func:`stack_blend_dirs`).
        joint_template: ``(J, 3)`` regressed template joints.
        joint_shapedirs: ``(K, J * 3)`` regressed shape directions (joint-major).
        parents: ``(J,)`` parent indices.
        lbs_weights: ``(N, J)`` skinning weights.
        transl: ``(B, 3)`` translation added to the posed vertices and joints.
        cache: the body model's :class:`~kornia_tpose.kernels.KernelCache` (what the
            kernels keep between calls, the weights' row sums included; the results are
            the same without it).

    Example:
        >>> import torch
        >>> from kornia_tpose.body.synthetic import synthetic_smpl
        >>> m = synthetic_smpl()
        >>> out = lbs(torch.eye(3).expand(1, 24, 3, 3), torch.zeros(1, 10), m.blend_dirs,
        ...           m.joint_template, m.joint_shapedirs, m.parents, m.lbs_weights)
        >>> torch.allclose(out.vertices[0], m.v_template, atol=1e-6)
        True

    Under ``torch.autocast`` it runs in ``blend_dirs``' dtype with autocast off, its
    floating inputs cast to it (:mod:`kornia_tpose.core.precision`), as the body
    models' forward does.
    """
    with own_precision(blend_dirs) as precision:
        if precision.active:
            rotmats, betas, joint_template, joint_shapedirs, lbs_weights, transl = (
                precision.cast(t) for t in (rotmats, betas, joint_template, joint_shapedirs,
                                            lbs_weights, transl))
        rest_joints = shaped_joints(betas, joint_template, joint_shapedirs)
        v_posed = posed_rest_vertices(rotmats, betas, blend_dirs, cache=cache)
        return _articulate(rotmats, v_posed, rest_joints, parents, lbs_weights,
                           transl=transl, cache=cache)
