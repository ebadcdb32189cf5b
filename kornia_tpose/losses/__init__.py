"""TexturePose losses: consistency (texture, shape, mesh), keypoints, silhouettes, priors.

Each loss is a function plus a thin :class:`torch.nn.Module` holding its options;
:class:`TexturePoseLoss` combines them by name.
"""

from kornia_tpose.losses.adversarial import (
    LSGANDiscriminatorLoss,
    LSGANGeneratorLoss,
    lsgan_discriminator_loss,
    lsgan_generator_loss,
)
from kornia_tpose.losses.camera_scale import CameraScaleLoss, camera_scale_loss
from kornia_tpose.losses.composite import (
    TERM_NAMES,
    LossInputs,
    LossOutput,
    LossWeights,
    TexturePoseLoss,
)
from kornia_tpose.losses.keypoints import KeypointLoss, keypoint_loss, split_keypoints
from kornia_tpose.losses.mesh_consistency import (
    MeshConsistencyLoss,
    mesh_consistency_loss,
    meshes_in_first_view,
)
from kornia_tpose.losses.pairs import (
    PAIR_MODES,
    PairMode,
    first_in_group,
    group_pairs,
    group_pairs_naive,
    pairwise_penalty,
)
from kornia_tpose.losses.penalties import PENALTIES, Penalty, apply_penalty, charbonnier
from kornia_tpose.losses.photometric import fit_gain_bias, fit_gain_bias_naive
from kornia_tpose.losses.reduction import REDUCTIONS, Reduction, check_reduction, reduce_loss
from kornia_tpose.losses.shape_consistency import ShapeConsistencyLoss, shape_consistency_loss
from kornia_tpose.losses.shape_prior import ShapePriorLoss, shape_prior_loss
from kornia_tpose.losses.silhouette import (
    SilhouetteLoss,
    SilhouetteTarget,
    mask_boundary,
    silhouette_loss,
    silhouette_loss_naive,
    strided_vertex_ids,
)
from kornia_tpose.losses.supervised import (
    Joints3dLoss,
    SMPLParameterLoss,
    VertexLoss,
    joints3d_loss,
    smpl_parameter_loss,
    vertex_loss,
)
from kornia_tpose.losses.texture_consistency import (
    TextureConsistencyLoss,
    texture_consistency_loss,
    texture_consistency_loss_naive,
)

__all__ = [
    "CameraScaleLoss",
    "Joints3dLoss",
    "KeypointLoss",
    "LSGANDiscriminatorLoss",
    "LSGANGeneratorLoss",
    "LossInputs",
    "LossOutput",
    "LossWeights",
    "MeshConsistencyLoss",
    "PAIR_MODES",
    "PENALTIES",
    "PairMode",
    "Penalty",
    "REDUCTIONS",
    "Reduction",
    "SMPLParameterLoss",
    "ShapeConsistencyLoss",
    "ShapePriorLoss",
    "SilhouetteLoss",
    "SilhouetteTarget",
    "TERM_NAMES",
    "TextureConsistencyLoss",
    "TexturePoseLoss",
    "VertexLoss",
    "apply_penalty",
    "camera_scale_loss",
    "charbonnier",
    "check_reduction",
    "first_in_group",
    "fit_gain_bias",
    "fit_gain_bias_naive",
    "group_pairs",
    "group_pairs_naive",
    "joints3d_loss",
    "keypoint_loss",
    "lsgan_discriminator_loss",
    "lsgan_generator_loss",
    "mask_boundary",
    "mesh_consistency_loss",
    "meshes_in_first_view",
    "pairwise_penalty",
    "reduce_loss",
    "shape_consistency_loss",
    "shape_prior_loss",
    "silhouette_loss",
    "silhouette_loss_naive",
    "smpl_parameter_loss",
    "split_keypoints",
    "strided_vertex_ids",
    "texture_consistency_loss",
    "texture_consistency_loss_naive",
    "vertex_loss",
]
