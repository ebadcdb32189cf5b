"""Data in the wrong units, as the data readers refuse it (one rule for all of them).

Both readers of users' data, the data folder (:mod:`~kornia_tpose.training.data.folder`)
and SPIN's files (:mod:`~kornia_tpose.training.data.spin_data`), take keypoints in pixels
and 3D joints in metres. Values in other units read as valid numbers and train on
garbage, so the readers refuse what no real data set holds:

* keypoints in normalised coordinates (``[-1, 1]`` or ``[0, 1]``, a little beyond for a
  keypoint outside the image) instead of pixels: every labelled keypoint of every entry
  within ``[-1.5, 1.5]``, which in pixels is the image's corner 3 x 3 pixels. No real
  data set labels every person in that corner once the images are larger than
  :data:`MIN_IMAGE_SIDE` pixels a side; smaller images are not judged;
* 3D joints in millimetres (or centimetres): an entry whose joints span more than
  :data:`MAX_JOINT_SPAN` metres along an axis (a body spans about 2 m).
"""

from __future__ import annotations

import numpy as np

__all__ = ["MAX_JOINT_SPAN", "MIN_IMAGE_SIDE", "NORMALISED_BOUND", "joint_spans",
           "millimetres_message", "normalised_message"]

#: The bound (pixels) within which every labelled keypoint lies in normalised data.
NORMALISED_BOUND = 1.5
#: Images of at most this side (pixels) are not judged by :func:`normalised_message`.
MIN_IMAGE_SIDE = 16
#: The largest extent (metres) of one entry's 3D joints along an axis.
MAX_JOINT_SPAN = 10.0


def normalised_message(keypoints: np.ndarray, sides: np.ndarray) -> str | None:
    """Why the keypoints look normalised (the end of a message), or ``None``.

    Args:
        keypoints: ``(N, K, 3)`` keypoints ``[u, v, c]`` (pixels, then the confidence).
        sides: ``(N,)`` the smaller side of each entry's image, in pixels.

    Returns:
        ``"got values within [-1.5, 1.5] (...): normalised coordinates? ..."`` when every
        labelled keypoint (``c > 0``) of every entry lies within
        :data:`NORMALISED_BOUND` and the images of those entries are larger than
        :data:`MIN_IMAGE_SIDE`; ``None`` otherwise (no labelled keypoint either).
    """
    labelled = keypoints[..., 2] > 0
    entries = labelled.any(-1)
    if not entries.any() or np.asarray(sides)[entries].min() <= MIN_IMAGE_SIDE:
        return None
    xy = keypoints[..., :2][labelled]
    if np.abs(xy).max() > NORMALISED_BOUND:
        return None
    return (f"got values within [-{NORMALISED_BOUND:g}, {NORMALISED_BOUND:g}] (from "
            f"{float(xy.min()):.3g} to {float(xy.max()):.3g}) for every labelled keypoint of "
            f"every entry ({int(entries.sum())} entries, images of at least "
            f"{int(np.asarray(sides)[entries].min())} pixels a side): normalised coordinates? "
            "Convert them to pixels of the image")


def joint_spans(joints: np.ndarray, labelled: np.ndarray | None = None) -> np.ndarray:
    """The largest extent of each entry's joints along an axis (``-inf``: none labelled).

    Args:
        joints: ``(N, J, 3)`` 3D joints.
        labelled: ``(N, J)`` which joints count, ``None`` for all.

    Returns:
        ``(N,)`` the spans, in the joints' unit.
    """
    mask = np.ones(joints.shape[:2], bool) if labelled is None else labelled
    mask = mask[..., None]
    return (np.where(mask, joints, -np.inf).max(1)
            - np.where(mask, joints, np.inf).min(1)).max(-1)


def millimetres_message(span: float, what: str = "joints") -> str:
    """The end of the message for joints spanning ``span`` > :data:`MAX_JOINT_SPAN`.

    Args:
        span: the entry's span (:func:`joint_spans`).
        what: the joints named (``"labelled joints"``).

    Returns:
        ``"expected 3D joints in metres (...), got joints spanning ...: millimetres?"``.
    """
    return (f"expected 3D joints in metres (a body spans about 2 m), got {what} spanning "
            f"{span:.4g} along an axis, more than {MAX_JOINT_SPAN:g}: millimetres?")
