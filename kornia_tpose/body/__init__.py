"""Body models: the SMPL layer, its pure LBS functions, file loading and the synthetic body."""

from kornia_tpose.body.io import (
    SMPLFileError,
    UnsafePickleError,
    convert_pkl_to_npz,
    load_smpl_arrays,
)
from kornia_tpose.body.joints import (
    H36M17_JOINT_NAMES,
    H36M_TO_LSP14,
    LSP14_JOINT_NAMES,
    SMPL_TO_LSP14,
    h36m_regressor_from_smpl,
    h36m_to_lsp14,
    load_joint_regressor,
)
from kornia_tpose.body.output import BodyOutput
from kornia_tpose.body.parts import PART_NAMES, part_labels_from_weights
from kornia_tpose.body.pose import POSE_TYPES, PoseType, pose_to_rotmat
from kornia_tpose.body.protocol import BodyModel, check_body_model
from kornia_tpose.body.smpl import SMPL, SMPL_JOINT_NAMES

__all__ = [
    "BodyModel",
    "BodyOutput",
    "H36M17_JOINT_NAMES",
    "H36M_TO_LSP14",
    "LSP14_JOINT_NAMES",
    "PART_NAMES",
    "POSE_TYPES",
    "PoseType",
    "SMPL",
    "SMPLFileError",
    "SMPL_JOINT_NAMES",
    "SMPL_TO_LSP14",
    "UnsafePickleError",
    "convert_pkl_to_npz",
    "check_body_model",
    "h36m_regressor_from_smpl",
    "h36m_to_lsp14",
    "load_joint_regressor",
    "load_smpl_arrays",
    "part_labels_from_weights",
    "pose_to_rotmat",
]
