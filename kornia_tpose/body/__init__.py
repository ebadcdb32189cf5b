"""Body models: the SMPL layer, its pure LBS functions, file loading and the synthetic body."""

from kornia_tpose.body.output import BodyOutput
from kornia_tpose.body.pose import POSE_TYPES, PoseType, pose_to_rotmat
from kornia_tpose.body.smpl import SMPL, SMPL_JOINT_NAMES

__all__ = ["BodyOutput", "POSE_TYPES", "PoseType", "SMPL", "SMPL_JOINT_NAMES", "pose_to_rotmat"]
