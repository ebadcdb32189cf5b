"""Joint sets of the Anny body as vertex regressors (``(K, N)`` matrices).

* ``"coco17"``: Anny's own COCO keypoint regressor (``anny.KeypointsRegressor.coco``,
  its first 17 rows); ``"coco23"`` adds its six foot keypoints (big toe, small toe,
  heel per side, COCO-WholeBody order).
* ``"smpl24"``: the 24 kinematic-tree joints regressed from the surface, fitted once at
  conversion (:func:`fit_vertex_regressor`) like SMPL's ``J_regressor``, so that
  evaluation code that regresses joints from (possibly predicted) vertices works.
* ``"lsp14"`` and ``"h36m17"``: the 14 LSP joints and a Human3.6M-like 17-joint
  skeleton, in the orders of :mod:`kornia_tpose.body.joints` (so that
  ``h36m_to_lsp14`` of the ``h36m17`` joints gives the ``lsp14`` ones), built from
  ``smpl24`` rows, Anny's COCO nose (H36M's ``neck_nose``) and the top of the head
  (the vertex highest in the rest pose; H36M's ``head``). They follow the joint
  definitions of those data sets approximately (H36M's pelvis is the mid-hip point,
  its thorax SMPL's neck joint, its spine the midpoint of pelvis and thorax); they are
  not the regressors fitted to the data sets' markers.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import torch

from kornia_tpose.body.anny.tree import ANNY_JOINT_NAMES, ANNY_PARENTS
from kornia_tpose.body.joints import H36M17_JOINT_NAMES, LSP14_JOINT_NAMES

__all__ = [
    "COCO17_NAMES",
    "LSP14_NAMES",
    "H36M17_NAMES",
    "fit_vertex_regressor",
    "joint_set_regressors",
]

COCO17_NAMES = (
    "nose", "left_eye", "right_eye", "left_ear", "right_ear", "left_shoulder",
    "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist", "left_hip",
    "right_hip", "left_knee", "right_knee", "left_ankle", "right_ankle",
)  # fmt: skip

#: The LSP-14 order (SPIN's), as for SMPL.
LSP14_NAMES = LSP14_JOINT_NAMES

#: The Human3.6M 17-joint order of ``J_regressor_h36m.npy``, as for SMPL: its
#: ``neck_nose`` is Anny's COCO nose and its ``head`` the top of the head here.
H36M17_NAMES = H36M17_JOINT_NAMES

_CANDIDATES = 256
_MIN_WEIGHT = 0.05
_FIT_SAMPLES = 48


def _pose_samples(arrays: Mapping[str, np.ndarray], count: int, seed: int):
    """Posed vertices ``(S, N, 3)`` and joints ``(S, 24, 3)`` of the linear model."""
    from kornia_tpose.body.anny.lbs import anny_lbs
    from kornia_tpose.geometry.rotations import axis_angle_to_rotmat

    g = torch.Generator().manual_seed(seed)
    t = {k: torch.as_tensor(np.asarray(arrays[k], dtype=np.float64)) for k in (
        "v_template", "shapedirs", "joint_template", "joint_shapedirs", "lbs_weights")}
    k = t["shapedirs"].shape[0]
    pose = 0.35 * torch.randn(count, 24, 3, generator=g, dtype=torch.float64)
    pose[:, 0] = 0.0
    pose[0] = 0.0
    betas = torch.rand(count, k, generator=g, dtype=torch.float64) - 0.5
    betas[0] = 0.0
    out = anny_lbs(
        axis_angle_to_rotmat(pose), betas, t["v_template"],
        t["shapedirs"].permute(0, 2, 1).reshape(k, -1),
        t["joint_template"], t["joint_shapedirs"].reshape(k, -1), t["lbs_weights"],
    )
    return out.vertices.numpy(), out.joints.numpy()


def fit_vertex_regressor(arrays: Mapping[str, np.ndarray], seed: int = 0) -> np.ndarray:
    """Fit a sparse, non-negative ``(24, N)`` joint regressor (rows sum to one).

    For each joint, the candidate vertices are the ``256`` rest vertices nearest to it
    among those skinned (weight >= 0.05) to the joint or its parent; non-negative
    least squares then fits, over ``48`` random poses and shapes of the body, the
    weights whose vertex average best reproduces the joint (the sum-to-one constraint
    as a heavily weighted extra equation).

    Args:
        arrays: the converted arrays (``v_template``, ``shapedirs``, ``joint_template``,
            ``joint_shapedirs``, ``lbs_weights``).
        seed: seed of the fitting poses.
    """
    from scipy.optimize import nnls

    vertices, joints = _pose_samples(arrays, _FIT_SAMPLES, seed)
    rest = np.asarray(arrays["v_template"])
    rest_joints = np.asarray(arrays["joint_template"])
    weights = np.asarray(arrays["lbs_weights"])
    regressor = np.zeros((len(ANNY_JOINT_NAMES), rest.shape[0]))
    for j in range(len(ANNY_JOINT_NAMES)):
        related = [j] + ([ANNY_PARENTS[j]] if ANNY_PARENTS[j] >= 0 else [])
        skinned = np.flatnonzero(weights[:, related].max(1) >= _MIN_WEIGHT)
        dist = np.linalg.norm(rest[skinned] - rest_joints[j], axis=1)
        chosen = skinned[np.argsort(dist)[:_CANDIDATES]]
        a = vertices[:, chosen].transpose(0, 2, 1).reshape(-1, chosen.size)
        y = joints[:, j].reshape(-1)
        penalty = 10.0 * np.sqrt(len(y))
        a = np.vstack([a, penalty * np.ones((1, chosen.size))])
        y = np.concatenate([y, [penalty]])
        solution, _ = nnls(a, y, maxiter=50 * chosen.size)
        regressor[j, chosen] = solution / solution.sum()
    return regressor


def joint_set_regressors(arrays: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The named ``(K, N)`` regressors of the module docstring, from converted arrays.

    Args:
        arrays: the converted arrays; ``smpl24_regressor`` ``(24, N)``,
            ``keypoint_regressor`` ``(23, N)`` and ``v_template`` ``(N, 3)`` are read.

    Returns:
        ``{"smpl24", "coco17", "coco23", "lsp14", "h36m17"}``: the ``(K, N)``
        regressors by name.
    """
    smpl = np.asarray(arrays["smpl24_regressor"])
    keypoints = np.asarray(arrays["keypoint_regressor"])
    n = smpl.shape[1]
    top = np.zeros(n)
    top[int(np.argmax(np.asarray(arrays["v_template"])[:, 1]))] = 1.0
    row = {name: smpl[i] for i, name in enumerate(ANNY_JOINT_NAMES)}
    row["head_top"] = top
    row["nose"] = keypoints[0]
    lsp = [row[name] for name in LSP14_NAMES]
    pelvis = 0.5 * (row["left_hip"] + row["right_hip"])
    h36m_rows = dict(row, pelvis=pelvis, thorax=row["neck"], spine=0.5 * (pelvis + row["neck"]),
                     neck_nose=row["nose"], head=row["head_top"])
    h36m = [h36m_rows[name] for name in H36M17_NAMES]
    return {
        "smpl24": smpl,
        "coco17": keypoints[:17],
        "coco23": keypoints,
        "lsp14": np.stack(lsp),
        "h36m17": np.stack(h36m),
    }
