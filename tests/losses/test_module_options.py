"""Every loss module checks its options when it is built, with the message its
function gives, instead of failing at the first forward pass (or naming an internal
argument: the pair mode was reported as ``mode``)."""

import math

import pytest
import torch

from kornia_tpose.losses import (
    Joints3dLoss,
    KeypointLoss,
    MeshConsistencyLoss,
    ShapeConsistencyLoss,
    SilhouetteLoss,
    SMPLParameterLoss,
    TextureConsistencyLoss,
    VertexLoss,
    joints3d_loss,
    mesh_consistency_loss,
    shape_consistency_loss,
    texture_consistency_loss,
)

_PAIRS = r"^pairs: expected one of \['all', 'consecutive'\], got 'pairs'"
_PENALTY = r"^penalty: expected one of"


@pytest.mark.parametrize("build, match", [
    (lambda: TextureConsistencyLoss(pairs="pairs"), _PAIRS),
    (lambda: TextureConsistencyLoss(penalty="huber"), _PENALTY),
    (lambda: TextureConsistencyLoss(penalty="charbonnier", eps=0.0), r"^eps: expected a finite"),
    (lambda: TextureConsistencyLoss(reduction="sum"), r"^reduction: expected one of"),
    (lambda: TextureConsistencyLoss(photometric="yes"), r"^photometric: expected a bool"),
    (lambda: TextureConsistencyLoss(photometric_eps=-1.0), r"^photometric_eps: expected a finite"),
    (lambda: TextureConsistencyLoss(photometric_eps=math.nan), r"^photometric_eps: expected"),
    (lambda: ShapeConsistencyLoss(pairs="pairs"), _PAIRS),
    (lambda: ShapeConsistencyLoss(penalty="huber"), _PENALTY),
    (lambda: MeshConsistencyLoss(pairs="pairs"), _PAIRS),
    (lambda: MeshConsistencyLoss(penalty="huber"), _PENALTY),
    (lambda: KeypointLoss(penalty="huber"), _PENALTY),
    (lambda: KeypointLoss(penalty="charbonnier", eps=math.inf), r"^eps: expected a finite"),
    (lambda: SilhouetteLoss(margin=-1.0), r"^margin: expected a finite distance >= 0"),
    (lambda: SilhouetteLoss(margin=True), r"^margin: expected a finite distance >= 0"),
    (lambda: Joints3dLoss(root=True), r"^root: expected a joint index \(an int, not a bool\)"),
    (lambda: Joints3dLoss(root=1.0), r"^root: expected a joint index"),
    (lambda: Joints3dLoss(penalty="huber"), _PENALTY),
    (lambda: SMPLParameterLoss(penalty="huber"), _PENALTY),
    (lambda: VertexLoss(penalty="huber"), _PENALTY),
])
def test_modules_refuse_bad_options_when_built(build, match):
    with pytest.raises((ValueError, TypeError), match=match):
        build()


def test_the_functions_name_the_pair_mode_as_pairs():
    group = torch.tensor([0, 0])
    with pytest.raises(ValueError, match=_PAIRS):
        texture_consistency_loss(torch.rand(2, 3, 4, 4), torch.ones(2, 1, 4, 4), group,
                                 pairs="pairs")
    with pytest.raises(ValueError, match=_PAIRS):
        shape_consistency_loss(torch.rand(2, 10), group, pairs="pairs")
    with pytest.raises(ValueError, match=_PAIRS):
        mesh_consistency_loss(torch.rand(2, 5, 3), group, pairs="pairs")


@pytest.mark.parametrize("root", [True, 1.0, "pelvis", ()])
def test_joints3d_loss_names_a_root_that_is_no_joint_index(root):
    # True was taken as a mask, 1.0 and a string failed inside Python's int()
    with pytest.raises(ValueError, match=r"^root: expected a joint index"):
        joints3d_loss(torch.zeros(2, 5, 3), torch.zeros(2, 5, 3), root=root)


def test_joints3d_loss_takes_numpy_roots_as_ints():
    import numpy as np
    pred, gt = torch.rand(2, 5, 3), torch.rand(2, 5, 3)
    assert float(joints3d_loss(pred, gt, root=np.int64(1))) == float(
        joints3d_loss(pred, gt, root=1))
