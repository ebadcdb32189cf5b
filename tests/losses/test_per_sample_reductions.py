"""The ``reduction="none"`` of the keypoint, adversarial, 3D joint and mesh losses.

Each per-sample (per-pair) value is checked against the ``"mean"`` reduction itself: a
sample's value is the loss of that sample alone, and the documented weighted mean of
the values is the ``"mean"`` value. The mesh pairs are also checked against a numpy
loop over the pairs.
"""

import numpy as np
import pytest
import torch

from kornia_tpose.geometry.camera import WeakPerspectiveCamera
from kornia_tpose.geometry.rotations import axis_angle_to_rotmat
from kornia_tpose.losses.adversarial import LSGANGeneratorLoss, lsgan_generator_loss
from kornia_tpose.losses.keypoints import KeypointLoss, keypoint_loss
from kornia_tpose.losses.mesh_consistency import MeshConsistencyLoss, mesh_consistency_loss
from kornia_tpose.losses.pairs import group_pairs_naive
from kornia_tpose.losses.supervised import Joints3dLoss, joints3d_loss


def _generator(seed=0):
    return torch.Generator().manual_seed(seed)


@pytest.mark.parametrize("penalty", ["l2", "l1", "charbonnier"])
@pytest.mark.parametrize("with_camera", [False, True])
def test_keypoint_loss_none_is_each_sample_alone_and_weights_to_the_mean(penalty, with_camera):
    g = _generator(1)
    b, k = 5, 7
    keypoints = torch.rand(b, k, 2, generator=g, dtype=torch.float64) * 2 - 1
    confidence = torch.rand(b, k, generator=g, dtype=torch.float64)
    confidence[confidence < 0.3] = 0.0  # missing keypoints
    confidence[3] = 0.0  # a sample without any keypoint
    keypoints[0, confidence[0] == 0] = float("nan")  # what a missing one holds is not read
    camera = None
    if with_camera:
        points = torch.randn(b, k, 3, generator=g, dtype=torch.float64)
        camera = WeakPerspectiveCamera.from_vector(
            torch.rand(b, 3, generator=g, dtype=torch.float64) + 0.5)
    else:
        points = torch.rand(b, k, 2, generator=g, dtype=torch.float64) * 2 - 1
    per_sample = keypoint_loss(points, keypoints, confidence, camera=camera, penalty=penalty,
                               reduction="none")
    assert per_sample.shape == (b,)
    for i in range(b):
        cam = None if camera is None else WeakPerspectiveCamera.from_vector(
            camera.to_vector()[i:i + 1])
        alone = keypoint_loss(points[i:i + 1], keypoints[i:i + 1], confidence[i:i + 1],
                              camera=cam, penalty=penalty)
        torch.testing.assert_close(per_sample[i], alone, rtol=1e-12, atol=1e-15)
    assert per_sample[3] == 0
    weights = confidence.sum(-1)
    mean = keypoint_loss(points, keypoints, confidence, camera=camera, penalty=penalty)
    torch.testing.assert_close((weights * per_sample).sum() / weights.sum(), mean,
                               rtol=1e-12, atol=1e-15)
    module = KeypointLoss(penalty=penalty, reduction="none")
    torch.testing.assert_close(module(points, keypoints, confidence, camera=camera), per_sample)


def test_keypoint_loss_none_gradient_reaches_only_its_sample():
    g = _generator(2)
    points = torch.rand(3, 4, 2, generator=g, dtype=torch.float64, requires_grad=True)
    keypoints = torch.rand(3, 4, 2, generator=g, dtype=torch.float64)
    keypoint_loss(points, keypoints, reduction="none")[1].backward()
    assert points.grad[[0, 2]].abs().max() == 0 and points.grad[1].abs().max() > 0


def test_lsgan_generator_none_is_each_sample_alone_and_its_mean_the_mean():
    scores = torch.randn(6, 25, generator=_generator(3), dtype=torch.float64)
    per_sample = lsgan_generator_loss(scores, reduction="none")
    assert per_sample.shape == (6,)
    for i in range(6):
        torch.testing.assert_close(per_sample[i], lsgan_generator_loss(scores[i:i + 1]),
                                   rtol=1e-12, atol=0)
    torch.testing.assert_close(per_sample.mean(), lsgan_generator_loss(scores), rtol=1e-12, atol=0)
    torch.testing.assert_close(LSGANGeneratorLoss(reduction="none")(scores), per_sample)
    assert lsgan_generator_loss(scores[:0], reduction="none").shape == (0,)


@pytest.mark.parametrize("penalty", ["l1", "l2", "charbonnier"])
@pytest.mark.parametrize("confidence_column", [False, True])
def test_joints3d_none_is_each_sample_alone_and_weights_to_the_mean(penalty, confidence_column):
    g = _generator(4)
    b, j = 5, 6
    pred = torch.randn(b, j, 3, generator=g, dtype=torch.float64)
    gt = torch.randn(b, j, 3, generator=g, dtype=torch.float64)
    confidence = torch.rand(b, j, generator=g, dtype=torch.float64)
    confidence[confidence < 0.3] = 0.0
    confidence[:, 0] = 1.0  # the root is labelled wherever the sample is
    mask = torch.tensor([True, True, False, True, True])
    gt[2] = float("nan")  # unlabelled: never read
    args = ((torch.cat([gt, confidence[..., None]], -1), mask) if confidence_column
            else (gt, mask, confidence))
    per_sample = joints3d_loss(pred, *args, penalty=penalty, reduction="none")
    assert per_sample.shape == (b,)
    for i in range(b):
        alone = joints3d_loss(pred[i:i + 1], *(a[i:i + 1] for a in args), penalty=penalty)
        torch.testing.assert_close(per_sample[i], alone, rtol=1e-12, atol=1e-15)
    assert per_sample[2] == 0
    weights = confidence.sum(-1) * mask
    mean = joints3d_loss(pred, *args, penalty=penalty)
    torch.testing.assert_close((weights * per_sample).sum() / weights.sum(), mean,
                               rtol=1e-12, atol=1e-15)
    module = Joints3dLoss(penalty=penalty, reduction="none")
    torch.testing.assert_close(module(pred, *args) if confidence_column
                               else module(pred, gt, mask, confidence), per_sample)


def _first_view_numpy(vertices, group, rotation):
    """Each mesh in the frame of its group's first view, by a loop (no shared code)."""
    out = np.empty_like(vertices)
    for b in range(len(group)):
        first = next(f for f in range(len(group)) if group[f] == group[b])
        out[b] = vertices[b] @ rotation[b] @ rotation[first].T  # R_f R_b^T x, row vectors
    return out


@pytest.mark.parametrize("extrinsics", [False, True])
@pytest.mark.parametrize("center", [False, True])
@pytest.mark.parametrize("pairs", ["all", "consecutive"])
def test_mesh_consistency_none_is_per_pair_and_its_mean_the_mean(extrinsics, center, pairs):
    g = _generator(5)
    group = torch.tensor([4, 1, 4, 4, 1, 9])
    vertices = torch.randn(6, 11, 3, generator=g, dtype=torch.float64)
    rotation = axis_angle_to_rotmat(torch.randn(6, 3, generator=g, dtype=torch.float64))
    kwargs = {"rotation": rotation} if extrinsics else {}
    per_pair = mesh_consistency_loss(vertices, group, center=center, pairs=pairs,
                                     reduction="none", **kwargs)
    expected_pairs = group_pairs_naive(group, pairs)
    assert per_pair.shape == (len(expected_pairs),)
    meshes = vertices.numpy()
    if extrinsics:
        meshes = _first_view_numpy(meshes, group.tolist(), rotation.numpy())
    if center:
        meshes = meshes - meshes.mean(1, keepdims=True)
    expected = [np.abs(meshes[i] - meshes[j]).mean() for i, j in expected_pairs]
    np.testing.assert_allclose(per_pair.numpy(), expected, rtol=1e-12, atol=1e-14)
    mean = mesh_consistency_loss(vertices, group, center=center, pairs=pairs, **kwargs)
    torch.testing.assert_close(per_pair.mean(), mean, rtol=1e-12, atol=0)
    module = MeshConsistencyLoss(center=center, pairs=pairs, reduction="none")
    torch.testing.assert_close(module(vertices, group, kwargs.get("rotation")), per_pair)


def test_mesh_consistency_none_without_pairs_is_empty():
    out = mesh_consistency_loss(torch.zeros(3, 4, 3), torch.tensor([0, 1, 2]), reduction="none")
    assert out.shape == (0,)


@pytest.mark.parametrize("call", [
    lambda r: keypoint_loss(torch.zeros(1, 2, 2), torch.zeros(1, 2, 2), reduction=r),
    lambda r: KeypointLoss(reduction=r),
    lambda r: lsgan_generator_loss(torch.zeros(1, 3), reduction=r),
    lambda r: LSGANGeneratorLoss(reduction=r),
    lambda r: joints3d_loss(torch.zeros(1, 2, 3), torch.zeros(1, 2, 3), reduction=r),
    lambda r: Joints3dLoss(reduction=r),
    lambda r: mesh_consistency_loss(torch.zeros(2, 2, 3), torch.tensor([0, 0]), reduction=r),
    lambda r: MeshConsistencyLoss(reduction=r),
])
def test_an_unknown_reduction_is_refused_by_name(call):
    with pytest.raises(ValueError, match=r"reduction: expected one of \['mean', 'none'\], "
                                         r"got 'sum'"):
        call("sum")
