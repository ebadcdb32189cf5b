"""Extra joint sets: vertex joints, regressors loaded from ``.npy`` and the standard maps.

Convention:
    A joint regressor is a ``(K, N)`` matrix: joint ``k`` is
    ``sum_n regressor[k, n] * vertices[n]``. The LSP-14 order is SPIN's:
    ``LSP14_JOINT_NAMES``. The Human3.6M 17-joint order is that of the common
    ``J_regressor_h36m.npy``; :data:`H36M_TO_LSP14` selects the 14 joints of the
    reconstruction error (SPIN's ``H36M_TO_J14``), and :data:`H36M17_JOINT_NAMES`
    names the 17 joints consistently with that map. SPIN's ``J_regressor_extra.npy``
    holds the 9 joints of :data:`SPIN_EXTRA_JOINT_NAMES`, in that order.

    A **vertex joint** is one mesh vertex taken as a joint (nose, eyes, ears, toes,
    heels, finger tips), as smplx adds them: :data:`SMPL_VERTEX_IDS` are the vertex
    indices on the official SMPL mesh (6890 vertices), ordered as smplx appends them
    after the 24 kinematic joints. The resulting 45 joints (:data:`SMPL45_JOINT_NAMES`)
    are what :class:`~kornia_tpose.body.smpl.SMPL` returns with
    ``vertex_joints=SMPL_VERTEX_IDS``, and what :data:`SMPL45_TO_COCO17` and
    :data:`SMPL45_TO_OPENPOSE25` index. Those maps take each keypoint from the SMPL
    joint or vertex of the same name; the hips, shoulders and mid-hip are SMPL's
    joints, which sit inside the body where the 2D detectors' hips sit on its
    surface (SPIN's choice; the same approximation every SMPL regressor makes).

    The root joint: index 0 is the pelvis in the SMPL-24 (and SMPL-45) order and in
    the Human3.6M-17 order (:data:`SMPL_ROOT`, :data:`H36M17_ROOT`); the LSP-14 order
    has no pelvis joint, its root is the mean of the two hips (:data:`LSP14_ROOT`).
"""

from __future__ import annotations

from collections.abc import Mapping
from os import PathLike
from pathlib import Path

import numpy as np
import torch

from kornia_tpose.core.check import check_choice, check_floating, check_shape, is_index

__all__ = [
    "COCO17_JOINT_NAMES",
    "H36M17_ROOT",
    "JOINT_REGRESSOR_LAYOUTS",
    "LSP14_ROOT",
    "OPENPOSE25_JOINT_NAMES",
    "SMPL45_JOINT_NAMES",
    "SMPL45_TO_COCO17",
    "SMPL45_TO_OPENPOSE25",
    "SMPL_JOINT_NAMES",
    "SMPL_ROOT",
    "SMPL_VERTEX_IDS",
    "SMPL_VERTEX_JOINT_NAMES",
    "SPIN_EXTRA_JOINT_NAMES",
    "select_vertex_joints",
    "LSP14_JOINT_NAMES",
    "H36M17_JOINT_NAMES",
    "H36M_TO_LSP14",
    "SMPL_TO_LSP14",
    "load_joint_regressor",
    "h36m_to_lsp14",
    "h36m_regressor_from_smpl",
]

#: The 24 joints of SMPL's kinematic tree, in model order.
SMPL_JOINT_NAMES = (
    "pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee", "spine2",
    "left_ankle", "right_ankle", "spine3", "left_foot", "right_foot", "neck",
    "left_collar", "right_collar", "head", "left_shoulder", "right_shoulder",
    "left_elbow", "right_elbow", "left_wrist", "right_wrist", "left_hand", "right_hand",
)  # fmt: skip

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

#: The root joint of the SMPL-24 (and SMPL-45) order, 0, the pelvis.
SMPL_ROOT = 0
#: The root joint of the Human3.6M-17 order, 0, the pelvis.
H36M17_ROOT = 0
#: The root of the LSP-14 order, the mean of its hips (``right_hip``, ``left_hip``).
LSP14_ROOT = (2, 3)

#: The 9 joints of SPIN's ``J_regressor_extra.npy`` ``(9, 6890)``, in its row order.
SPIN_EXTRA_JOINT_NAMES = (
    "right_hip_lsp", "left_hip_lsp", "neck_lsp", "head_top_lsp", "pelvis_mpii",
    "thorax_mpii", "spine_h36m", "jaw_h36m", "head_h36m",
)  # fmt: skip

#: The joint sets of the regressor files :func:`load_joint_regressor` knows, by layout.
JOINT_REGRESSOR_LAYOUTS: dict[str, tuple[str, ...]] = {
    "h36m": H36M17_JOINT_NAMES,
    "spin_extra": SPIN_EXTRA_JOINT_NAMES,
}

#: The vertex joints smplx appends to SMPL's 24 joints, in its order.
SMPL_VERTEX_JOINT_NAMES = (
    "nose", "right_eye", "left_eye", "right_ear", "left_ear",
    "left_big_toe", "left_small_toe", "left_heel",
    "right_big_toe", "right_small_toe", "right_heel",
    "left_thumb", "left_index", "left_middle", "left_ring", "left_pinky",
    "right_thumb", "right_index", "right_middle", "right_ring", "right_pinky",
)  # fmt: skip

#: The vertex of the official SMPL mesh (6890 vertices) for each vertex joint.
SMPL_VERTEX_IDS: Mapping[str, int] = dict(zip(SMPL_VERTEX_JOINT_NAMES, (
    332, 6260, 2800, 4071, 583,
    3216, 3226, 3387,
    6617, 6624, 6787,
    2746, 2319, 2445, 2556, 2673,
    6191, 5782, 5905, 6016, 6133,
)))  # fmt: skip

#: SMPL's 24 kinematic joints followed by the 21 vertex joints (smplx's SMPL output).
SMPL45_JOINT_NAMES = tuple(SMPL_JOINT_NAMES) + SMPL_VERTEX_JOINT_NAMES

#: The 17 COCO keypoints, in COCO's order.
COCO17_JOINT_NAMES = (
    "nose", "left_eye", "right_eye", "left_ear", "right_ear", "left_shoulder",
    "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist",
    "left_hip", "right_hip", "left_knee", "right_knee", "left_ankle", "right_ankle",
)  # fmt: skip

#: The 25 keypoints of OpenPose's BODY_25 model, in its order.
OPENPOSE25_JOINT_NAMES = (
    "nose", "neck", "right_shoulder", "right_elbow", "right_wrist", "left_shoulder",
    "left_elbow", "left_wrist", "mid_hip", "right_hip", "right_knee", "right_ankle",
    "left_hip", "left_knee", "left_ankle", "right_eye", "left_eye", "right_ear",
    "left_ear", "left_big_toe", "left_small_toe", "left_heel", "right_big_toe",
    "right_small_toe", "right_heel",
)  # fmt: skip


def _smpl45_map(names: tuple[str, ...], aliases: Mapping[str, str]) -> tuple[int, ...]:
    index = {name: i for i, name in enumerate(SMPL45_JOINT_NAMES)}
    return tuple(index[aliases.get(name, name)] for name in names)


#: Indices into the 45 SMPL joints giving the 17 COCO keypoints.
SMPL45_TO_COCO17 = _smpl45_map(COCO17_JOINT_NAMES, {})

#: Indices into the 45 SMPL joints giving OpenPose's 25 BODY_25 keypoints
#: (``mid_hip`` is SMPL's pelvis).
SMPL45_TO_OPENPOSE25 = _smpl45_map(OPENPOSE25_JOINT_NAMES, {"mid_hip": "pelvis"})


def select_vertex_joints(vertices: torch.Tensor, vertex_ids: Mapping[str, int] | object
                         ) -> torch.Tensor:
    """The vertices ``(..., K, 3)`` at ``vertex_ids`` (a name -> vertex mapping or indices).

    Args:
        vertices: ``(..., N, 3)`` floating-point vertices (any leading dimensions).
        vertex_ids: the ``K`` vertex indices, in ``[0, N)``: a mapping name -> index
            (its values, in its order, e.g. :data:`SMPL_VERTEX_IDS`), an integer
            tensor (flattened) or a sequence of ints.

    Returns:
        ``(..., K, 3)`` the selected vertices, a new tensor (differentiable).

    Raises:
        TypeError: when ``vertices`` is not a floating-point tensor or an index is not
            an integer (bools and floating-point tensors included).
        ShapeError: when ``vertices`` is not ``(..., N, 3)``.
        ValueError: when an index is out of ``[0, N)``.

    Example:
        >>> import torch
        >>> vertices = torch.arange(12.0).reshape(1, 4, 3)
        >>> select_vertex_joints(vertices, {"nose": 2, "left_eye": 0})
        tensor([[[6., 7., 8.],
                 [0., 1., 2.]]])
    """
    check_floating(vertices, "vertices")
    dims = check_shape(vertices, ["*", "N", 3], "vertices")
    if isinstance(vertex_ids, torch.Tensor):
        if vertex_ids.is_floating_point() or vertex_ids.is_complex() or (
                vertex_ids.dtype == torch.bool):
            raise TypeError(f"vertex_ids: expected integer vertex indices, got {vertex_ids.dtype}")
        ids = vertex_ids.flatten().tolist()
    else:
        ids = list(vertex_ids.values()) if isinstance(vertex_ids, Mapping) else list(vertex_ids)
    bad = [i for i in ids if not is_index(i)]
    if bad:
        raise TypeError(f"vertex_ids: expected integer vertex indices, got {bad[0]!r}")
    index = torch.as_tensor([int(i) for i in ids], dtype=torch.long, device=vertices.device)
    if index.numel() and (int(index.min()) < 0 or int(index.max()) >= dims["N"]):
        raise ValueError(f"vertex_ids: expected vertex indices in [0, {dims['N']}), got "
                         f"[{int(index.min())}, {int(index.max())}]")
    return vertices.index_select(-2, index)


def load_joint_regressor(
    path: str | PathLike[str], num_vertices: int | None = None, *, layout: str | None = None
) -> np.ndarray:
    """Load a ``(K, N)`` joint regressor from a ``.npy`` file (no pickles are loaded).

    Args:
        path: the ``.npy`` file: the common ``J_regressor_h36m.npy`` ``(17, 6890)``,
            SPIN's ``J_regressor_extra.npy`` ``(9, 6890)`` or any ``(K, N)`` array.
        num_vertices: the model's vertex count ``N`` to check against.
        layout: the joint set the file must hold, checked by its row count:
            ``"h36m"`` (:data:`H36M17_JOINT_NAMES`), ``"spin_extra"``
            (:data:`SPIN_EXTRA_JOINT_NAMES`), or ``None`` for any ``K``
            (:data:`JOINT_REGRESSOR_LAYOUTS`).

    Returns:
        The ``(K, N)`` float64 matrix, its rows in the file's (the layout's) order.

    Raises:
        FileNotFoundError: when ``path`` is not a file.
        ValueError: on an unknown ``layout``; when the file is not a ``.npy`` of a
            plain numeric 2-D array (pickled arrays are refused), has another row
            count than ``layout``'s or another column count than ``num_vertices``, or
            holds NaN or infinite weights.

    Example:
        >>> import tempfile, os
        >>> with tempfile.TemporaryDirectory() as d:
        ...     np.save(os.path.join(d, "J_regressor_extra.npy"), np.full((9, 5), 0.2))
        ...     load_joint_regressor(os.path.join(d, "J_regressor_extra.npy"), 5,
        ...                          layout="spin_extra").shape
        (9, 5)
    """
    if layout is not None:
        check_choice(layout, tuple(JOINT_REGRESSOR_LAYOUTS), "layout")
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
    if layout is not None and matrix.shape[0] != len(JOINT_REGRESSOR_LAYOUTS[layout]):
        raise ValueError(
            f"path: expected the {len(JOINT_REGRESSOR_LAYOUTS[layout])} joints of layout "
            f"{layout!r} ({', '.join(JOINT_REGRESSOR_LAYOUTS[layout])}), got a regressor "
            f"of {matrix.shape[0]} rows in {path}"
        )
    if num_vertices is not None and matrix.shape[1] != num_vertices:
        raise ValueError(
            f"path: expected a (K, {num_vertices}) regressor for this model, got "
            f"{matrix.shape} in {path}"
        )
    bad = ~np.isfinite(matrix)
    if bad.any():
        row, col = (int(i) for i in np.argwhere(bad)[0])
        raise ValueError(
            f"path: expected finite weights in {path}, got {int(bad.sum())} NaN or infinite "
            f"(the first at row {row}, vertex {col})"
        )
    return matrix.astype(np.float64)


def h36m_to_lsp14(joints: torch.Tensor) -> torch.Tensor:
    """Select the 14 LSP joints ``(..., 14, 3)`` from 17 Human3.6M joints ``(..., 17, 3)``.

    Args:
        joints: ``(..., 17, 3)`` joints in the order of :data:`H36M17_JOINT_NAMES`
            (any dtype, any leading dimensions).

    Returns:
        ``(..., 14, 3)`` the joints of :data:`LSP14_JOINT_NAMES`, in that order
        (:data:`H36M_TO_LSP14`; a new tensor).

    Raises:
        TypeError: when ``joints`` is not a tensor.
        ShapeError: when ``joints`` is not ``(..., 17, 3)``.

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

    Args:
        j_regressor: SMPL's ``(24, N)`` joint regressor, an array or a tensor.

    Returns:
        The ``(17, N)`` float64 regressor.

    Raises:
        ShapeError: when ``j_regressor`` is not ``(24, N)``.
    """
    base = np.asarray(j_regressor.cpu() if torch.is_tensor(j_regressor) else j_regressor)
    check_shape(torch.as_tensor(base), [24, "N"], "j_regressor")
    rows = [(0,), (1,), (4,), (7,), (2,), (5,), (8,), (3, 6), (9, 12), (12, 15), (15,),
            (16,), (18,), (20,), (17,), (19,), (21,)]
    return np.stack([base[list(r)].mean(0) for r in rows]).astype(np.float64)
