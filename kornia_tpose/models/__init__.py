"""Regression networks and the adversarial discriminator."""

from kornia_tpose.models.backbone import SmallConvBackbone, resnet50_backbone
from kornia_tpose.models.discriminator import PoseShapeDiscriminator
from kornia_tpose.models.keypoint_regressor import KeypointRegressor
from kornia_tpose.models.regressor import IEFHead, MeanParameters, PoseRegressor, RegressorOutput

__all__ = [
    "IEFHead",
    "KeypointRegressor",
    "MeanParameters",
    "PoseRegressor",
    "PoseShapeDiscriminator",
    "RegressorOutput",
    "SmallConvBackbone",
    "resnet50_backbone",
]
