"""The Anny forward pass as pure functions: T-pose offsets on top of SMPL-style LBS.

Anny's rest mesh is an A-pose (arms about 45 degrees down, elbows slightly bent).
The library's bodies are posed relative to a T-pose, so :func:`anny_lbs` inserts,
for each joint ``j``, a fixed rotation ``T_j`` (:func:`tpose_rotations`) that takes
the joint's segment from the A-pose to the T-pose: the skinning transform of joint
``j`` is ``x -> G_j T_j (x - J_j) + j_j`` with ``G_j = R_0 R_1 ... R_j`` the chained
pose rotations and ``J_j`` the rest (A-pose) joints. This equals SMPL-style LBS of
the A-pose mesh with the per-joint rotations ``T_parent^T R_j T_j``
(:func:`local_rotations`), which is how it is computed (with
:func:`kornia_tpose.body.lbs.articulate`).
"""

from __future__ import annotations

import torch
from kornia.geometry.conversions import vector_to_skew_symmetric_matrix

from kornia_tpose.body.anny.tree import ANNY_PARENTS, TPOSE_FOLLOW, TPOSE_SEGMENTS
from kornia_tpose.body.lbs import (
    LBSOutput,
    articulate,
    blend_shapes,
    shaped_joints,
    skinning_transforms,
)
from kornia_tpose.core.precision import own_precision
from kornia_tpose.kernels import KernelCache

__all__ = [
    "align_rotation",
    "tpose_rotations",
    "local_rotations",
    "canonical_transforms",
    "anny_lbs",
]


def _skew(v: torch.Tensor) -> torch.Tensor:
    """``[v]_x`` ``(..., 3, 3)`` of ``(..., 3)`` vectors (kornia's takes ``(B, 3)``)."""
    flat = vector_to_skew_symmetric_matrix(v.reshape(-1, 3))
    return flat.reshape(*v.shape[:-1], 3, 3)


def align_rotation(direction: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """The smallest rotation taking ``direction`` onto ``target`` (both ``(..., 3)``).

    ``R = I + [v]_x + [v]_x^2 / (1 + c)`` with ``v = a x b``, ``c = a . b`` for the
    normalised vectors ``a``, ``b``; defined (and smooth) unless they are opposite.

    Args:
        direction: ``(..., 3)`` the vectors to rotate (any non-zero length).
        target: ``(..., 3)`` the directions to rotate them onto, broadcast to
            ``direction``'s shape (any non-zero length).

    Returns:
        ``(..., 3, 3)`` rotation matrices; not finite for opposite vectors (nothing is
        checked).

    Example:
        >>> r = align_rotation(torch.tensor([1.0, -1.0, 0.0]), torch.tensor([1.0, 0.0, 0.0]))
        >>> (r @ torch.tensor([1.0, -1.0, 0.0])).round(decimals=4).abs()
        tensor([1.4142, 0.0000, 0.0000])
    """
    a = direction / direction.norm(dim=-1, keepdim=True)
    b = (target / target.norm(dim=-1, keepdim=True)).expand_as(a)
    k = _skew(torch.linalg.cross(a, b, dim=-1))
    c = (a * b).sum(-1)[..., None, None]
    eye = torch.eye(3, dtype=a.dtype, device=a.device)
    return eye + k + (k @ k) / (1.0 + c)


def tpose_rotations(rest_joints: torch.Tensor) -> torch.Tensor:
    """Per-joint rotations ``(B, 24, 3, 3)`` from the A-pose rest to the T-pose.

    Args:
        rest_joints: ``(B, 24, 3)`` rest (A-pose) joints in the body frame.

    Returns:
        Identity for the legs, spine, neck, head and collars; for each arm segment of
        :data:`~kornia_tpose.body.anny.tree.TPOSE_SEGMENTS` the smallest rotation that
        points it along ``+x`` (left arm) or ``-x`` (right arm); the hands (fingers)
        take their wrist's rotation.

    Convention:
        Body frame (y up, x to the body's left, z to the front). In the T-pose every
        arm segment (shoulder-elbow, elbow-wrist, wrist-middle knuckle) is parallel to
        the x axis.
    """
    b = rest_joints.shape[0]
    eye = torch.eye(3, dtype=rest_joints.dtype, device=rest_joints.device)
    joints = [s[0] for s in TPOSE_SEGMENTS]
    towards = [s[1] for s in TPOSE_SEGMENTS]
    axes = rest_joints.new_tensor([[s[2], 0.0, 0.0] for s in TPOSE_SEGMENTS])
    segments = rest_joints[:, towards] - rest_joints[:, joints]
    aligned = align_rotation(segments, axes)
    slots: list[torch.Tensor] = [eye.expand(b, 3, 3)] * len(ANNY_PARENTS)
    for k, j in enumerate(joints):
        slots[j] = aligned[:, k]
    for j, source in TPOSE_FOLLOW:
        slots[j] = slots[source]
    return torch.stack(slots, dim=1)


def local_rotations(rotmats: torch.Tensor, rest_joints: torch.Tensor) -> torch.Tensor:
    """The rotations ``(B, 24, 3, 3)`` of SMPL-style LBS of the A-pose rest mesh.

    ``T_parent(j)^T R_j T_j`` for every joint but the root, whose rotation ``R_0`` is
    kept (``T_0`` is the identity): the chain of these is ``G_j T_j``.

    Args:
        rotmats: ``(B, 24, 3, 3)`` rotations relative to the parent in the T-pose
            convention (index 0: global orientation).
        rest_joints: ``(B, 24, 3)`` rest (A-pose) joints.
    """
    offsets = tpose_rotations(rest_joints)
    parent_offsets = offsets[:, list(ANNY_PARENTS[1:])]
    local = parent_offsets.transpose(-1, -2) @ rotmats[:, 1:] @ offsets[:, 1:]
    return torch.cat([rotmats[:, :1], local], dim=1)


def canonical_transforms(
    rotmats: torch.Tensor, rest_joints: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Skinning transforms of the 24 joints without the global orientation.

    Args:
        rotmats: ``(B, 24, 3, 3)`` rotations relative to the parent in the T-pose
            convention (``rotmats[:, 0]`` is not used: the root stays unrotated).
        rest_joints: ``(B, 24, 3)`` rest (A-pose) joints.

    Returns:
        ``(transforms (B, 24, 3, 4), joints (B, 24, 3))``: ``transforms[:, j]`` maps a
        rest-pose point rigidly attached to joint ``j`` to its posed place,
        ``x -> G_j T_j (x - J_j) + j_j``, and ``joints`` are the posed joints ``j_j``.
    """
    return skinning_transforms(local_rotations(rotmats, rest_joints), rest_joints,
                               ANNY_PARENTS, canonical=True)


def anny_lbs(
    rotmats: torch.Tensor,
    betas: torch.Tensor,
    v_template: torch.Tensor,
    shapedirs: torch.Tensor,
    joint_template: torch.Tensor,
    joint_shapedirs: torch.Tensor,
    lbs_weights: torch.Tensor,
    *,
    transl: torch.Tensor | None = None,
    cache: KernelCache | None = None,
) -> LBSOutput:
    """The Anny body's forward pass.

    Shape blend shapes and joints, :func:`local_rotations`, then
    :func:`kornia_tpose.body.lbs.articulate` (the kinematic chain and skinning).

    Args:
        rotmats: ``(B, 24, 3, 3)`` rotations relative to the parent, in the T-pose
            convention (index 0: global orientation).
        betas: ``(B, K)`` shape coefficients.
        v_template: ``(N, 3)`` mean-shape A-pose rest vertices.
        shapedirs: ``(K, 3 * N)`` shape directions, coordinate-major (see
            :func:`kornia_tpose.body.lbs.blend_shapes`).
        joint_template: ``(24, 3)`` mean-shape rest joints.
        joint_shapedirs: ``(K, 24 * 3)`` joint shape directions.
        lbs_weights: ``(N, 24)`` skinning weights (rows sum to one).
        transl: ``(B, 3)`` translation of the posed vertices and joints.
        cache: the model's :class:`~kornia_tpose.kernels.KernelCache` (what the kernels
            keep between calls; the results are the same without it).

    Returns:
        :class:`~kornia_tpose.body.lbs.LBSOutput`; the canonical fields have the root
        rotation replaced by the identity and no translation.

    Convention:
        Body frame, metres. The pose is relative to the T-pose of
        :func:`tpose_rotations`: identity rotations give the T-pose; the rotations
        ``T_parent(j) T_j^T`` (root: the identity) give back the A-pose rest mesh.

    Under ``torch.autocast`` it runs in ``shapedirs``' dtype with autocast off, its
    floating inputs cast to it (:mod:`kornia_tpose.core.precision`), as the body
    model's forward does.
    """
    with own_precision(shapedirs) as precision:
        if precision.active:
            (rotmats, betas, v_template, joint_template, joint_shapedirs, lbs_weights,
             transl) = (
                precision.cast(t) for t in (rotmats, betas, v_template, joint_template,
                                            joint_shapedirs, lbs_weights, transl))
        rest_joints = shaped_joints(betas, joint_template, joint_shapedirs)
        v_shaped = blend_shapes(betas, shapedirs, v_template.t())
        chain = local_rotations(rotmats, rest_joints)
        return articulate(chain, v_shaped, rest_joints, ANNY_PARENTS, lbs_weights,
                          transl=transl, cache=cache)
