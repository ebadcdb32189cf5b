"""Regression networks and the adversarial discriminator."""

from kornia_tpose.models.backbone import SmallConvBackbone, resnet50_backbone
from kornia_tpose.models.discriminator import PoseShapeDiscriminator
from kornia_tpose.models.keypoint_regressor import KeypointRegressor
from kornia_tpose.models.outputs import (
    OUTPUT_LAYOUTS,
    BodyParameters,
    NamedOutputs,
    OutputLayout,
    RegressorOutputError,
    read_iterations,
    read_regressor_output,
)
from kornia_tpose.models.regressor import (
    IEFHead,
    MeanParameters,
    PoseRegressor,
    RegressorOutput,
    decode_parameters,
)

__all__ = [
    "OUTPUT_LAYOUTS",
    "BodyParameters",
    "IEFHead",
    "KeypointRegressor",
    "MeanParameters",
    "NamedOutputs",
    "OutputLayout",
    "PoseRegressor",
    "PoseShapeDiscriminator",
    "RegressorOutput",
    "RegressorOutputError",
    "SmallConvBackbone",
    "decode_parameters",
    "read_iterations",
    "read_regressor_output",
    "resnet50_backbone",
]
