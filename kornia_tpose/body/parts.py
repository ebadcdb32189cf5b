"""Body-part labels per vertex, from the skinning weights.

Convention:
    The six parts of the LSP part-segmentation evaluation, with ids
    ``0`` background (never assigned to a vertex), ``1`` head (SMPL joints neck, head),
    ``2`` torso (pelvis, spine1-3, collars), ``3`` left arm (left shoulder, elbow,
    wrist, hand), ``4`` right arm, ``5`` left leg (left hip, knee, ankle, foot),
    ``6`` right leg. "Left" is the body's left (+x in the body frame).
"""

from __future__ import annotations

import torch

from kornia_tpose.core.check import check_floating, check_shape

__all__ = ["PART_NAMES", "SMPL_JOINT_TO_PART", "part_labels_from_weights"]

#: Part names by id.
PART_NAMES = ("background", "head", "torso", "left_arm", "right_arm", "left_leg", "right_leg")

#: The part of each of SMPL's 24 joints.
SMPL_JOINT_TO_PART = (2, 5, 6, 2, 5, 6, 2, 5, 6, 2, 5, 6, 1, 2, 2, 1, 3, 4, 3, 4, 3, 4, 3, 4)


def part_labels_from_weights(lbs_weights: torch.Tensor) -> torch.Tensor:
    """Part id ``(N,)`` int64 of each vertex: the part of its dominant SMPL joint.

    Args:
        lbs_weights: ``(N, 24)`` skinning weights of an SMPL-layout model.

    Example:
        >>> import torch
        >>> w = torch.zeros(2, 24)
        >>> w[0, 15] = 1.0  # head
        >>> w[1, 21] = 1.0  # right wrist
        >>> part_labels_from_weights(w).tolist()
        [1, 4]
    """
    check_floating(lbs_weights, "lbs_weights")
    check_shape(lbs_weights, ["N", 24], "lbs_weights")
    table = torch.tensor(SMPL_JOINT_TO_PART, dtype=torch.int64, device=lbs_weights.device)
    return table[lbs_weights.argmax(dim=1)]
