"""The 24-joint kinematic tree of the Anny body and how Anny's 104 bones map onto it.

Anny's default rig (``anny.Anny()``) has 104 bones: a root, the spine (``spine05`` at
the pelvis up to ``spine01`` at the chest), neck, head, eyes, and per side the pelvis,
leg (with twist bones), foot, 14 toe bones, clavicle, shoulder, arm (with twist
bones), wrist, metacarpals and 15 finger bones. :class:`~kornia_tpose.body.anny.AnnyBody`
drives 24 of them with the joint order, names and parents of SMPL, so that poses,
joint sets and losses written for SMPL apply unchanged.

Every Anny bone follows exactly one of the 24 joints (:func:`bone_to_joint`): a
driven bone is the joint (the joint sits at the bone's head), an undriven bone moves
rigidly with its nearest driven ancestor (it stays at rest relative to it), and the
finger and toe bones follow the ``*_hand`` and ``*_foot`` joints, which sit at the
head of the middle finger's and the middle toe's first bone. Skinning weights of the
bones that follow a joint are summed onto it.
"""

from __future__ import annotations

from collections.abc import Sequence

__all__ = [
    "ANNY_JOINT_NAMES",
    "ANNY_PARENTS",
    "JOINT_BONES",
    "TPOSE_FOLLOW",
    "TPOSE_SEGMENTS",
    "bone_to_joint",
]

#: The 24 joints, in SMPL's order and with SMPL's names.
ANNY_JOINT_NAMES = (
    "pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee", "spine2",
    "left_ankle", "right_ankle", "spine3", "left_foot", "right_foot", "neck",
    "left_collar", "right_collar", "head", "left_shoulder", "right_shoulder",
    "left_elbow", "right_elbow", "left_wrist", "right_wrist", "left_hand", "right_hand",
)  # fmt: skip

#: Parent of each joint (SMPL's tree); ``ANNY_PARENTS[0] = -1``.
ANNY_PARENTS = (
    -1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19, 20, 21,
)  # fmt: skip

#: The Anny bone whose head is each joint (same order as :data:`ANNY_JOINT_NAMES`).
JOINT_BONES = (
    "root", "upperleg01.L", "upperleg01.R", "spine03", "lowerleg01.L", "lowerleg01.R",
    "spine02", "foot.L", "foot.R", "spine01", "toe3-1.L", "toe3-1.R", "neck01",
    "clavicle.L", "clavicle.R", "head", "upperarm01.L", "upperarm01.R",
    "lowerarm01.L", "lowerarm01.R", "wrist.L", "wrist.R", "finger3-1.L", "finger3-1.R",
)  # fmt: skip

#: The arm segments straightened in the T-pose, ``(joint, towards joint, x sign)``. In
#: the rest pose of :class:`~kornia_tpose.body.anny.AnnyBody`, the segment from
#: ``joint`` to ``towards`` points along ``x sign * x`` (the body's left for ``+1``).
TPOSE_SEGMENTS = (
    (16, 18, 1.0), (17, 19, -1.0),  # upper arms
    (18, 20, 1.0), (19, 21, -1.0),  # forearms
    (20, 22, 1.0), (21, 23, -1.0),  # hands (wrist to middle knuckle)
)  # fmt: skip

#: Joints that take the T-pose rotation of another (the fingers keep their rest
#: configuration relative to the palm).
TPOSE_FOLLOW = ((22, 20), (23, 21))


def _side(label: str) -> str:
    return label.rsplit(".", 1)[-1] if "." in label else ""


def bone_to_joint(bone_labels: Sequence[str], bone_parents: Sequence[int]) -> list[int]:
    """The joint (index into :data:`ANNY_JOINT_NAMES`) that each Anny bone follows.

    Args:
        bone_labels: Anny's bone names (``model.bone_labels``).
        bone_parents: the parent index of each bone (``model.bone_parents``, root -1).

    Returns:
        One joint index per bone, the bone's own joint when it is in
        :data:`JOINT_BONES`, the side's ``*_foot`` joint for toe bones, the side's
        ``*_hand`` joint for finger bones (thumb included), and otherwise the joint of
        its nearest ancestor in :data:`JOINT_BONES`.

    Raises:
        ValueError: when the two sequences differ in length, the first bone is not
            ``"root"``, or a bone has no ancestor in :data:`JOINT_BONES`.

    Example:
        >>> bone_to_joint(["root", "spine05", "spine04", "spine03"], [-1, 0, 1, 2])
        [0, 0, 0, 3]
    """
    if len(bone_labels) != len(bone_parents):
        raise ValueError(
            f"bone_parents: expected {len(bone_labels)} entries (one per bone label), "
            f"got {len(bone_parents)}"
        )
    index = {bone: j for j, bone in enumerate(JOINT_BONES)}
    if bone_labels[0] != JOINT_BONES[0]:
        raise ValueError(f"bone_labels: expected the root bone 'root' first, got "
                         f"{bone_labels[0]!r}")
    result = []
    for b, label in enumerate(bone_labels):
        side = _side(label)
        if label.startswith("toe") and side in ("L", "R"):
            result.append(index[f"toe3-1.{side}"])
            continue
        if label.startswith("finger") and side in ("L", "R"):
            result.append(index[f"finger3-1.{side}"])
            continue
        current = b
        while bone_labels[current] not in index:
            current = int(bone_parents[current])
            if current < 0:
                raise ValueError(f"bone_labels: bone {label!r} has no driven ancestor")
        result.append(index[bone_labels[current]])
    return result
