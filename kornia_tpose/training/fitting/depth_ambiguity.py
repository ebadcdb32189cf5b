"""Depth ambiguities of limbs, and a texture score that cannot be lowered by hiding.

Under a weak-perspective (or any distant) camera, a bone mirrored in depth about the
plane through its parent joint parallel to the image (its child joint moved from
``z`` to ``-z`` relative to the parent) leaves every 2D keypoint where it was. A
fit that starts from a mean pose and follows gradients cannot cross from one side
to the other (half-way, the bone lies in the image plane and its projection is too
long, so the keypoint term forms a barrier), and the paper's texture term cannot see
the difference either: a wrong limb stops being co-visible and drops out of the
mean over co-visible texels (``shared/notes``: texture consistency rewards hiding).

This module provides the two pieces of a discrete search over those flips:

* :func:`flip_bone_depth`: the pose whose bone ``(joint, child)`` is mirrored in
  depth, every other bone keeping its direction in the camera frame;
* :func:`texture_reprojection_error`: per frame, the group's consensus texture
  (from the *other* frames of its group) rendered onto the frame's mesh and compared
  with the frame's pixels **inside its person mask**. The compared pixels are fixed
  by the image, not by the pose, so a pose cannot lower the error by hiding a limb.

:func:`resolve_depth_ambiguities` searches greedily, bone by bone, for the flips that
lower a per-frame objective; :func:`~kornia_tpose.training.fitting.fit.fit_frames` runs it
with each run's own loss (the fit's terms and weights, with the texture score in place
of the texture-consistency term; see ``FitConfig.depth_search``), so every run gets the
same search.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import torch
import torch.nn.functional as F

from kornia_tpose.core.check import ShapeError, check_faces, check_shape
from kornia_tpose.geometry.camera import WeakPerspectiveCamera
from kornia_tpose.geometry.rotations import axis_angle_to_rotmat
from kornia_tpose.render.rasterize import rasterize
from kornia_tpose.render.renderer import interpolate_face_attributes

__all__ = [
    "LIMB_BONES",
    "consensus_of_others",
    "flip_bone_depth",
    "global_rotations",
    "resolve_depth_ambiguities",
    "texture_reprojection_error",
]

#: The limb bones ``(joint, child)`` of the SMPL-24 tree whose depth is ambiguous:
#: thighs, shins, upper arms and forearms, left then right.
LIMB_BONES: tuple[tuple[int, int], ...] = (
    (1, 4), (2, 5), (4, 7), (5, 8), (16, 18), (17, 19), (18, 20), (19, 21),
)


def global_rotations(rotmats: torch.Tensor, parents: Sequence[int]) -> torch.Tensor:
    """World rotations ``(B, J, 3, 3)`` from rotations relative to the parents.

    ``parents[j] < j`` for every non-root joint (SMPL's order); ``rotmats[:, 0]`` is
    the global orientation.

    Args:
        rotmats: ``(B, J, 3, 3)`` rotations relative to the parents.
        parents: the kinematic tree, ``J`` entries, ``0 <= parents[j] < j`` for
            ``j >= 1`` (``parents[0]`` is not read).

    Returns:
        ``(B, J, 3, 3)`` the world rotations.

    Raises:
        ShapeError: when ``rotmats`` is not ``(B, len(parents), 3, 3)``.
        TypeError: when ``rotmats`` is not a tensor.
        ValueError: naming ``parents``, when a non-root joint's parent is not in
            ``[0, j)``.
    """
    check_shape(rotmats, ["B", len(parents), 3, 3], "rotmats")
    world = [rotmats[:, 0]]
    for j in range(1, len(parents)):
        parent = int(parents[j])
        if not 0 <= parent < j:
            raise ValueError(f"parents: expected parents[{j}] in [0, {j}), got {parent}")
        world.append(world[parent] @ rotmats[:, j])
    return torch.stack(world, 1)


def _mirror_rotation(direction: torch.Tensor) -> torch.Tensor:
    """The smallest rotation taking ``d = (x, y, z)`` to ``(x, y, -z)``; ``(B, 3, 3)``."""
    d = F.normalize(direction, dim=-1)
    mirrored = d * d.new_tensor([1.0, 1.0, -1.0])
    axis = torch.linalg.cross(d, mirrored)
    sin = axis.norm(dim=-1, keepdim=True)
    cos = (d * mirrored).sum(-1, keepdim=True)
    angle = torch.atan2(sin, cos)
    axis = axis / sin.clamp_min(1e-12)
    return axis_angle_to_rotmat(axis * angle)


def flip_bone_depth(
    rotmats: torch.Tensor,
    joints: torch.Tensor,
    parents: Sequence[int],
    bone: tuple[int, int],
    frames: torch.Tensor | None = None,
) -> torch.Tensor:
    """Relative rotations with bone ``(joint, child)`` mirrored in depth.

    The bone's direction ``joints[child] - joints[joint]`` in the camera frame
    ``(x, y, z)`` becomes ``(x, y, -z)`` (by the smallest rotation, about an axis in
    the image plane); every other bone keeps its world direction, so the joints below
    ``child`` only move in depth and no joint moves in the image of an orthographic
    or weak-perspective camera.

    Args:
        rotmats: ``(B, J, 3, 3)`` rotations relative to the parents (the root's is the
            global orientation in the camera frame).
        joints: ``(B, J, 3)`` the posed joints of those rotations, camera frame.
        parents: the kinematic tree, ``parents[j] < j``.
        bone: ``(joint, child)`` with ``parents[child] == joint``.
        frames: optional ``(B,)`` bool, the frames to flip (all when ``None``).

    Returns:
        ``(B, J, 3, 3)`` the new relative rotations.

    Raises:
        ValueError: naming ``bone``, when ``child`` is not a joint of ``parents`` or
            ``joint`` is not its parent; naming ``parents``, as
            :func:`global_rotations`.
        ShapeError: when ``rotmats`` is not ``(B, len(parents), 3, 3)``, ``joints``
            not ``(B, J, 3)`` with ``J >= len(parents)`` or ``frames`` not ``(B,)``.
        TypeError: when ``rotmats``, ``joints`` or ``frames`` is not a tensor, or
            ``frames`` is not ``bool``.
    """
    joint, child = bone
    if not 0 <= child < len(parents) or int(parents[child]) != joint:
        raise ValueError(f"bone: expected (parents[child], child), got {bone}")
    world = global_rotations(rotmats, parents)
    dims = check_shape(joints, [rotmats.shape[0], "J", 3], "joints")
    if dims["J"] < len(parents):  # a body may return extra joints after its tree's
        raise ShapeError(f"joints: expected (B, J, 3) with J >= {len(parents)} (the joints "
                         f"of parents), got {tuple(joints.shape)}")
    if frames is not None:
        check_shape(frames, [rotmats.shape[0]], "frames")
        if frames.dtype != torch.bool:
            raise TypeError(f"frames: expected a bool tensor (the frames to flip), got "
                            f"dtype {frames.dtype}")
    flip = _mirror_rotation(joints[:, child] - joints[:, joint])
    if frames is not None:
        eye = torch.eye(3, dtype=flip.dtype, device=flip.device).expand_as(flip)
        flip = torch.where(frames[:, None, None], flip, eye)
    new_world = flip @ world[:, joint]
    out = rotmats.clone()
    parent = int(parents[joint])
    out[:, joint] = new_world if parent < 0 else world[:, parent].transpose(-1, -2) @ new_world
    for k in range(len(parents)):
        if int(parents[k]) == joint:
            out[:, k] = new_world.transpose(-1, -2) @ world[:, k]
    return out


def consensus_of_others(
    texture: torch.Tensor, visibility: torch.Tensor, group: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Per frame, the visibility-weighted sum of the *other* frames' texture maps of its group.

    The inputs of :func:`texture_reprojection_error`: frame ``i``'s consensus colour is
    ``texture_sum[i] / texture_weight[i]`` wherever ``texture_weight[i] > 0``.

    Args:
        texture: ``(B, C, R, R)`` texture maps.
        visibility: ``(B, 1, R, R)`` their visibilities.
        group: ``(B,)`` integer group ids.

    Returns:
        ``texture_sum (B, C, R, R)`` and ``texture_weight (B, 1, R, R)``.

    Raises:
        ShapeError: when ``texture`` is not ``(B, C, R, R)`` (square maps),
            ``visibility`` not ``(B, 1, R, R)`` or ``group`` not ``(B,)``.
        TypeError: when one of them is not a tensor.
    """
    dims = check_shape(texture, ["B", "C", "R", "R"], "texture")
    check_shape(visibility, ["B", 1, "R", "R"], "visibility", dims)
    check_shape(group, ["B"], "group", dims)
    index = torch.unique(group, return_inverse=True)[1]
    groups = int(index.max()) + 1 if index.numel() else 0
    weighted = texture * visibility
    total = weighted.new_zeros(groups, *weighted.shape[1:]).index_add_(0, index, weighted)
    seen = visibility.new_zeros(groups, *visibility.shape[1:]).index_add_(0, index, visibility)
    return total[index] - weighted, seen[index] - visibility


def texture_reprojection_error(
    images: torch.Tensor,
    masks: torch.Tensor,
    vertices: torch.Tensor,
    camera: WeakPerspectiveCamera,
    faces: torch.Tensor,
    face_uv: torch.Tensor,
    texture_sum: torch.Tensor,
    texture_weight: torch.Tensor,
    min_weight: float = 0.5,
    unexplained_cost: float = 0.1,
) -> torch.Tensor:
    r"""Per frame: the consensus texture rendered onto its mesh against its pixels.

    For frame ``i``, the consensus colour of a texel is
    ``texture_sum_i / texture_weight_i`` (for instance the visibility-weighted sum of
    the other frames' texture maps, and the sum of their visibilities). The frame's
    mesh is rasterized; each pixel inside ``masks[i]`` covered by a face takes the
    consensus colour at its UV (bilinear, where the interpolated weight is at least
    ``min_weight``). The error is the mean over **all** person pixels ``M_i``: the
    absolute colour difference (mean over channels) where the pixel is explained
    (set ``\Omega_i``), and ``unexplained_cost`` where it is not (no face, or no
    consensus colour), so that neither hiding a limb nor leaving the mask lowers it.

    .. math::

        E_i = \frac{1}{|M_i|} \Big( \sum_{p \in M_i \cap \Omega_i}
              \tfrac{1}{C} \lVert I_i(p) - C_i(\mathrm{uv}_i(p)) \rVert_1
              + c_u \, |M_i \setminus \Omega_i| \Big)

    Runs without gradients (a score for a discrete search).

    Args:
        images: ``(B, C, H, W)`` the frames.
        masks: ``(B, 1, H, W)`` person masks (nonzero = person).
        vertices: ``(B, N, 3)`` the meshes, camera frame.
        camera: the frames' weak-perspective cameras.
        faces: ``(F, 3)`` int64 faces.
        face_uv: ``(F, 3, 2)`` the UV ``(u, v)`` of each face corner (``v`` up).
        texture_sum: ``(B, C, R, R)`` per frame, the weighted sum of the texture maps
            it is compared with.
        texture_weight: ``(B, 1, R, R)`` per frame, the sum of their weights.
        min_weight: the least interpolated weight at which a texel colour is defined.
        unexplained_cost: ``c_u``, the error of a person pixel that is not explained.

    Returns:
        ``(B,)`` the errors (``0`` for a frame with no compared pixel).

    Raises:
        ShapeError: when ``images`` is not ``(B, C, H, W)``, ``masks`` not
            ``(B, 1, H, W)``, ``vertices`` not ``(B, N, 3)``, ``camera`` does not hold
            ``B`` cameras, ``faces`` not ``(F, 3)``, ``face_uv`` not ``(F, 3, 2)`` for
            the ``F`` faces, ``texture_sum`` not ``(B, C, R, R)`` or ``texture_weight``
            not ``(B, 1, R, R)``.
        TypeError: when one of those is not a tensor, ``camera`` is not a
            :class:`~kornia_tpose.geometry.camera.WeakPerspectiveCamera` or ``faces``
            not ``int64``.
        ValueError: naming ``faces``, on an index out of range of the ``N`` vertices.
    """
    dims = check_shape(images, ["B", "C", "H", "W"], "images")
    check_shape(masks, ["B", 1, "H", "W"], "masks", dims)
    check_shape(vertices, ["B", "N", 3], "vertices", dims)
    if not isinstance(camera, WeakPerspectiveCamera):
        raise TypeError(f"camera: expected a WeakPerspectiveCamera, got "
                        f"{type(camera).__name__}")
    if camera.batch_size != dims["B"]:
        raise ShapeError(f"camera: expected {dims['B']} cameras (one per frame of images), "
                         f"got {camera.batch_size}")
    check_faces(faces, vertices.shape[1], "faces")
    check_shape(face_uv, [faces.shape[0], 3, 2], "face_uv")
    check_shape(texture_sum, ["B", "C", "R", "R"], "texture_sum", dims)
    check_shape(texture_weight, ["B", 1, "R", "R"], "texture_weight", dims)
    size = (dims["H"], dims["W"])
    with torch.no_grad():
        fragments = rasterize(camera.to_screen(vertices, size), faces, size)
        uv = interpolate_face_attributes(fragments, face_uv[None].to(images.dtype))
        grid = torch.stack([2 * uv[..., 0] - 1, 1 - 2 * uv[..., 1]], -1)
        colour_sum = F.grid_sample(texture_sum, grid, mode="bilinear", align_corners=False)
        weight = F.grid_sample(texture_weight, grid, mode="bilinear", align_corners=False)
        colour = colour_sum / weight.clamp_min(1e-8)
        person = masks > 0
        compared = person & (fragments.pix_to_face[:, None] >= 0) & (weight >= min_weight)
        error = ((images - colour).abs().mean(1, keepdim=True) * compared).sum((1, 2, 3))
        unexplained = (person & ~compared).sum((1, 2, 3))
        return (error + unexplained_cost * unexplained) / person.sum((1, 2, 3)).clamp_min(1)


def resolve_depth_ambiguities(
    objective: Callable[[torch.Tensor, torch.Tensor], torch.Tensor],
    rotmats: torch.Tensor,
    joints: Callable[[torch.Tensor], torch.Tensor],
    parents: Sequence[int],
    bones: Sequence[tuple[int, int]] = LIMB_BONES,
    rounds: int = 2,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Greedy search over per-frame depth flips of ``bones`` that lower ``objective``.

    Bone by bone (``rounds`` passes over ``bones``), every frame's bone is flipped
    (:func:`flip_bone_depth`) and the flip is kept in the frames where
    ``objective`` (one value per frame) decreases.

    Args:
        objective: ``(candidate, current) -> (B,)``, both ``(B, J, 3, 3)``: frame
            ``i``'s score with its rotations from ``candidate`` and the other frames
            (its group, for the terms that compare frames) as in ``current``; lower
            is better.
        rotmats: ``(B, J, 3, 3)`` the starting relative rotations.
        joints: ``rotmats -> (B, J, 3)`` the posed joints in the camera frame.
        parents: the kinematic tree.
        bones: the bones to try.
        rounds: passes over ``bones``.

    Returns:
        The rotations found and ``(B, len(bones))`` int64, the number of times each
        frame's bone was flipped (odd = flipped).

    Raises:
        ValueError: naming ``bone``, on a bone of ``bones`` that is not
            ``(parents[child], child)`` (with ``rounds >= 1``); naming ``parents``, as
            :func:`global_rotations`.
        ShapeError: when ``rotmats`` is not ``(B, len(parents), 3, 3)``.
    """
    flips = torch.zeros(rotmats.shape[0], len(bones), dtype=torch.int64, device=rotmats.device)
    current = rotmats
    with torch.no_grad():
        score = objective(current, current)
        for _ in range(rounds):
            for k, bone in enumerate(bones):
                candidate = flip_bone_depth(current, joints(current), parents, bone)
                candidate_score = objective(candidate, current)
                better = candidate_score < score
                current = torch.where(better[:, None, None, None], candidate, current)
                score = torch.where(better, candidate_score, score)
                flips[:, k] += better.to(torch.int64)
                if better.any():
                    score = objective(current, current)
    return current, flips
