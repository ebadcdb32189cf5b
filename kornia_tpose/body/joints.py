"""Extra joint sets: regressors loaded from ``.npy`` and the standard index maps.

Convention:
    A joint regressor is a ``(K, N)`` matrix: joint ``k`` is
    ``sum_n regressor[k, n] * vertices[n]``. The LSP-14 order is SPIN's:
    ``LSP14_JOINT_NAMES``. The Human3.6M 17-joint order is that of the common
    ``J_regressor_h36m.npy``; :data:`H36M_TO_LSP14` selects the 14 joints of the
    reconstruction error (SPIN's ``H36M_TO_J14``), and :data:`H36M17_JOINT_NAMES`
    names the 17 joints consistently with that map.
"""

from __future__ import annotations

from os import PathLike
from pathlib import Path

import numpy as np
import torch

from kornia_tpose.core.check import check_shape

__all__ = [
    "LSP14_JOINT_NAMES",
    "H36M17_JOINT_NAMES",
    "H36M_TO_LSP14",
    "SMPL_TO_LSP14",
    "load_joint_regressor",
    "h36m_to_lsp14",
    "h36m_regressor_from_smpl",
]

#: The 14 LSP joints used by MPJPE / PA-MPJPE on Human3.6M (SPIN's order).
LSP14_JOINT_NAMES = (
    "right_ankle", "right_knee", "right_hip", "left_hip", "left_knee", "left_ankle",
    "right_wrist", "right_elbow", "right_shoulder", "left_shoulder", "left_elbow",
    "left_wrist", "neck", "head_top",
)  # fmt: skip

#: The 17 joints of the Human3.6M regressor, named so that :data:`H36M_TO_LSP14` holds.
H36M17_JOINT_NAMES = (
    "pelvis", "left_hip", "left_knee", "left_ankle", "right_hip", "right_knee",
    "right_ankle", "spine", "thorax", "neck_nose", "head", "left_shoulder", "left_elbow",
    "left_wrist", "right_shoulder", "right_elbow", "right_wrist",
)  # fmt: skip

#: Indices into the 17 H36M joints giving the 14 LSP joints (SPIN's ``H36M_TO_J14``).
H36M_TO_LSP14 = (6, 5, 4, 1, 2, 3, 16, 15, 14, 11, 12, 13, 8, 10)

#: Approximate LSP-14 joints from SMPL's 24 (``head_top`` is SMPL's ``head`` joint).
SMPL_TO_LSP14 = (8, 5, 2, 1, 4, 7, 21, 19, 17, 16, 18, 20, 12, 15)


def load_joint_regressor(
    path: str | PathLike[str], num_vertices: int | None = None
) -> np.ndarray:
    """Load a ``(K, N)`` joint regressor from a ``.npy`` file (no pickles are loaded).

    Args:
        path: the ``.npy`` file (for instance the common ``J_regressor_h36m.npy``).
        num_vertices: the model's vertex count ``N`` to check against.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"path: joint regressor file {path} does not exist")
    if path.suffix.lower() != ".npy":
        raise ValueError(f"path: expected a .npy joint regressor, got {path.name!r}")
    try:
        matrix = np.load(path, allow_pickle=False)
    except ValueError as err:
        raise ValueError(f"path: {path} is not a plain numeric .npy array ({err})") from None
    if matrix.ndim != 2 or matrix.dtype.kind not in "biuf":
        raise ValueError(
            f"path: expected a numeric (K, N) regressor in {path}, got {matrix.dtype} "
            f"{matrix.shape}"
        )
    if num_vertices is not None and matrix.shape[1] != num_vertices:
        raise ValueError(
            f"path: expected a (K, {num_vertices}) regressor for this model, got "
            f"{matrix.shape} in {path}"
        )
    return matrix.astype(np.float64)


def h36m_to_lsp14(joints: torch.Tensor) -> torch.Tensor:
    """Select the 14 LSP joints ``(..., 14, 3)`` from 17 Human3.6M joints ``(..., 17, 3)``.

    Example:
        >>> import torch
        >>> h36m_to_lsp14(torch.zeros(2, 17, 3)).shape
        torch.Size([2, 14, 3])
    """
    check_shape(joints, ["*", 17, 3], "joints")
    return joints[..., list(H36M_TO_LSP14), :]


def h36m_regressor_from_smpl(j_regressor: np.ndarray | torch.Tensor) -> np.ndarray:
    """An approximate 17-joint Human3.6M regressor ``(17, N)`` built from SMPL's ``(24, N)``.

    For models without the official H36M regressor (such as the synthetic body):
    each H36M joint is an SMPL joint or the mean of two (spine = spine1/spine2,
    thorax = spine3/neck, neck_nose = neck/head, head = head). Ordered as
    :data:`H36M17_JOINT_NAMES`.
    """
    base = np.asarray(j_regressor.cpu() if torch.is_tensor(j_regressor) else j_regressor)
    check_shape(torch.as_tensor(base), [24, "N"], "j_regressor")
    rows = [(0,), (1,), (4,), (7,), (2,), (5,), (8,), (3, 6), (9, 12), (12, 15), (15,),
            (16,), (18,), (20,), (17,), (19,), (21,)]
    return np.stack([base[list(r)].mean(0) for r in rows]).astype(np.float64)
