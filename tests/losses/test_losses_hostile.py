"""Hostile values in the losses: masked-out NaN does not matter, NaN that counts and
values out of range are refused naming the argument (issue 14)."""

import math

import pytest
import torch

from kornia_tpose.core.check import ShapeError, ValueCheckError, value_checks
from kornia_tpose.geometry import WeakPerspectiveCamera
from kornia_tpose.losses import (
    fit_gain_bias,
    fit_gain_bias_naive,
    joints3d_loss,
    keypoint_loss,
    lsgan_discriminator_loss,
    lsgan_generator_loss,
    mesh_consistency_loss,
    meshes_in_first_view,
    shape_consistency_loss,
    shape_prior_loss,
    texture_consistency_loss,
)

G = torch.Generator().manual_seed(0)
NONFINITE = [math.nan, math.inf, -math.inf]


def _grad_is_finite(loss, *tensors):
    loss.backward()
    return all(t.grad is None or t.grad.isfinite().all() for t in tensors)


@pytest.mark.parametrize("value", NONFINITE)
@pytest.mark.parametrize("with_camera", [False, True])
def test_missing_keypoints_may_hold_anything(value, with_camera):
    # The reproducer: a NaN keypoint with confidence 0 made the loss and gradient NaN.
    points = torch.randn(2, 5, 3 if with_camera else 2, generator=G, requires_grad=True)
    camera = WeakPerspectiveCamera.from_vector(torch.tensor([[0.9, 0.0, 0.0]] * 2)) \
        if with_camera else None
    keypoints = torch.randn(2, 5, 2, generator=G)
    conf = torch.ones(2, 5)
    clean = keypoint_loss(points, keypoints, conf, camera=camera)
    keypoints[1, 2] = value
    conf[1, 2] = 0.0
    with torch.no_grad():
        points[0, 4] = value  # a prediction for a missing keypoint does not count either
    conf[0, 4] = 0.0
    for spin_style in (False, True):
        kp = torch.cat([keypoints, conf[..., None]], -1) if spin_style else keypoints
        loss = keypoint_loss(points, kp, None if spin_style else conf, camera=camera)
        assert loss.isfinite() and _grad_is_finite(loss, points)
        points.grad = None
    assert clean.isfinite()


@pytest.mark.parametrize("value", NONFINITE)
def test_keypoints_that_count_must_be_finite(value):
    points, keypoints = torch.zeros(2, 5, 2), torch.zeros(2, 5, 2)
    keypoints[1, 3, 0] = value
    with pytest.raises(ValueCheckError, match=r"^keypoints: expected finite values where the "
                       r"confidence is > 0, got 1 NaN or infinite value\(s\) of 20 \(the first "
                       r"at index \(1, 3, 0\)\)"):
        keypoint_loss(points, keypoints, torch.ones(2, 5))
    with pytest.raises(ValueCheckError, match=r"^points: expected finite values"):
        keypoint_loss(keypoints, points, torch.ones(2, 5))
    with value_checks(False):
        assert not keypoint_loss(points, keypoints, torch.ones(2, 5)).isfinite()


@pytest.mark.parametrize("bad", [-1.0, math.nan, math.inf])
def test_confidences_must_be_finite_and_non_negative(bad):
    conf = torch.ones(1, 3)
    conf[0, 1] = bad
    with pytest.raises(ValueCheckError, match=r"^confidence: expected"):
        keypoint_loss(torch.zeros(1, 3, 2), torch.zeros(1, 3, 2), conf)
    spin = torch.cat([torch.zeros(1, 3, 2), conf[..., None]], -1)
    with pytest.raises(ValueCheckError, match=r"^keypoints\[\.\.\., 2\] \(the confidence\)"):
        keypoint_loss(torch.zeros(1, 3, 2), spin)
    with pytest.raises(ValueCheckError, match=r"^confidence: expected"):
        joints3d_loss(torch.zeros(1, 3, 3), torch.zeros(1, 3, 3), confidence=conf, root=None)


def _textures():
    texture = torch.rand(4, 3, 6, 6, generator=G, requires_grad=True)
    visibility = (torch.rand(4, 1, 6, 6, generator=G) > 0.4).double().float()
    return texture, visibility, torch.tensor([0, 0, 1, 1])


@pytest.mark.parametrize("value", NONFINITE)
@pytest.mark.parametrize("photometric", [False, True])
@pytest.mark.parametrize("reduction", ["mean", "none"])
def test_texture_on_hidden_texels_may_hold_anything(value, photometric, reduction):
    # The reproducer: a NaN texture value at a texel with V = 0 made the loss NaN.
    texture, visibility, group = _textures()
    with torch.no_grad():
        texture.masked_fill_(visibility.expand(-1, 3, -1, -1) == 0, value)
    loss = texture_consistency_loss(texture, visibility, group, photometric=photometric,
                                    reduction=reduction)
    assert loss.isfinite().all() and _grad_is_finite(loss.sum(), texture)


@pytest.mark.parametrize("value", NONFINITE)
def test_texture_on_visible_texels_must_be_finite(value):
    texture, visibility, group = _textures()
    visibility[2, 0, 1, 1] = 1.0
    with torch.no_grad():
        texture[2, 1, 1, 1] = value
    with pytest.raises(ValueCheckError, match=r"^texture: expected finite values on texels of "
                       r"weight > 0 \(visible\), got 1 NaN or infinite value\(s\)"):
        texture_consistency_loss(texture, visibility, group)


@pytest.mark.parametrize("bad", [-1.0, 2.0, math.nan])
def test_visibility_and_texel_weights_out_of_range_are_refused(bad):
    texture, visibility, group = _textures()
    broken = visibility.clone()
    broken[0, 0, 0, 0] = bad
    with pytest.raises(ValueCheckError, match=r"^visibility: expected"):
        texture_consistency_loss(texture, broken, group)
    if bad != 2.0:
        with pytest.raises(ValueCheckError, match=r"^texel_weight: expected"):
            texture_consistency_loss(texture, visibility, group, texel_weight=broken)


def test_channels_last_texture_maps_are_refused_saying_so():
    with pytest.raises(ShapeError, match=r"^texture: expected channels first"):
        texture_consistency_loss(torch.rand(2, 8, 8, 3), torch.ones(2, 1, 8, 8),
                                 torch.tensor([0, 0]))


@pytest.mark.parametrize("value", NONFINITE)
def test_non_finite_betas_are_refused(value):
    betas = torch.zeros(3, 10)
    betas[2, 4] = value
    with pytest.raises(ValueCheckError, match=r"^betas: expected finite values"):
        shape_consistency_loss(betas, torch.tensor([0, 0, 1]))


@pytest.mark.parametrize("value", NONFINITE)
def test_joints3d_unlabelled_or_missing_joints_may_hold_anything(value):
    pred = torch.randn(3, 6, 3, generator=G, requires_grad=True)
    gt = torch.randn(3, 6, 3, generator=G)
    conf = torch.ones(3, 6)
    gt[1, 4] = value  # a missing joint
    conf[1, 4] = 0.0
    gt[2] = value  # an unlabelled sample
    with torch.no_grad():
        pred[2] = value
    loss = joints3d_loss(pred, gt, torch.tensor([True, True, False]), confidence=conf, root=0)
    assert loss.isfinite() and _grad_is_finite(loss, pred)
    # a missing root joint is read by the centring: it must be finite
    gt[0, 0] = value
    with pytest.raises(ValueCheckError, match=r"^gt_joints: expected finite values on the "
                       r"labelled joints"):
        joints3d_loss(pred, gt, torch.tensor([True, True, False]), confidence=conf, root=0)


@pytest.mark.parametrize("matrix", [torch.zeros(3, 3), 2 * torch.eye(3),
                                    torch.diag(torch.tensor([1.0, -1.0, 1.0]))])
def test_mesh_extrinsics_must_be_rotations(matrix):
    # the reproducer: zero "rotations" moved every mesh to one point, a loss of exactly 0
    verts = torch.randn(3, 7, 3, generator=G, dtype=torch.float64)
    group = torch.tensor([0, 0, 0])
    rotation = torch.eye(3, dtype=torch.float64).repeat(3, 1, 1)
    rotation[1] = matrix
    with pytest.raises(ValueCheckError, match=r"^rotation: expected rotation matrices .* "
                       r"\(matrix at index \(1,\)\)"):
        mesh_consistency_loss(verts, group, rotation=rotation)
    with pytest.raises(ValueCheckError, match=r"^rotation: expected rotation matrices"):
        meshes_in_first_view(verts, group, rotation)


@pytest.mark.parametrize("value", NONFINITE)
def test_mesh_vertices_and_translations_must_be_finite(value):
    verts = torch.randn(3, 7, 3, generator=G, dtype=torch.float64)
    group = torch.tensor([0, 0, 1])
    rotation = torch.eye(3, dtype=torch.float64).repeat(3, 1, 1)
    bad = verts.clone()
    bad[2, 4, 1] = value
    for call in (lambda: mesh_consistency_loss(bad, group),
                 lambda: mesh_consistency_loss(bad, group, rotation=rotation)):
        with pytest.raises(ValueCheckError, match=r"^vertices: expected finite values, got 1 "
                           r"NaN or infinite value\(s\) of 63 \(the first at index \(2, 4, 1\)\)"):
            call()
    translation = torch.zeros(3, 3, dtype=torch.float64)
    translation[0, 2] = value
    with pytest.raises(ValueCheckError, match=r"^translation: expected finite values"):
        mesh_consistency_loss(verts, group, rotation=rotation, translation=translation)


@pytest.mark.parametrize("value", NONFINITE)
def test_prior_and_adversarial_inputs_must_be_finite(value):
    betas = torch.zeros(2, 10)
    betas[1, 3] = value
    with pytest.raises(ValueCheckError, match=r"^betas: expected finite values"):
        shape_prior_loss(betas)
    scores = torch.zeros(4, 25)
    scores[2, 7] = value
    with pytest.raises(ValueCheckError, match=r"^fake_scores: expected finite values"):
        lsgan_generator_loss(scores)
    with pytest.raises(ValueCheckError, match=r"^real_scores: expected finite values"):
        lsgan_discriminator_loss(scores, torch.zeros(3, 25))
    with pytest.raises(ValueCheckError, match=r"^fake_scores: expected finite values"):
        lsgan_discriminator_loss(torch.zeros(3, 25), scores)


@pytest.mark.parametrize("value", NONFINITE)
def test_gain_bias_fit_reads_only_the_texels_of_positive_weight(value):
    # the fit multiplied by the weight: a NaN texel of weight 0 made gain and bias NaN
    source = torch.rand(2, 3, 8, generator=G, dtype=torch.float64)
    target = 1.5 * source + 0.2 + 0.01 * torch.rand(2, 3, 8, generator=G, dtype=torch.float64)
    weight = (torch.rand(2, 1, 8, generator=G) > 0.3).double()
    weight[:, :, 0] = 0.0
    reference = fit_gain_bias_naive(source, target, weight)  # the clean values, a loop
    bad_source, bad_target = source.clone(), target.clone()
    bad_source[:, 1, 0] = value  # texel 0 has weight 0 everywhere
    bad_target[1, :, 0] = value
    gain, bias = fit_gain_bias(bad_source, bad_target, weight)
    torch.testing.assert_close(gain, reference[0])
    torch.testing.assert_close(bias, reference[1])
    torch.testing.assert_close((gain, bias), fit_gain_bias(source, target, weight))
    counted = weight.clone()
    counted[1, 0, 0] = 0.5
    with pytest.raises(ValueCheckError, match=r"^source: expected finite values on texels of "
                       r"weight > 0, got 1 NaN or infinite value\(s\) of 48 \(the first at "
                       r"index \(1, 1, 0\)\)"):
        fit_gain_bias(bad_source, bad_target, counted)
    with pytest.raises(ValueCheckError, match=r"^target: expected finite values on texels of "
                       r"weight > 0, got 3 NaN or infinite"):
        fit_gain_bias(source, bad_target, counted)


@pytest.mark.parametrize("bad", [-0.5, math.nan, math.inf])
def test_gain_bias_weights_must_be_finite_and_non_negative(bad):
    source = torch.rand(1, 2, 5, generator=G)
    weight = torch.ones(1, 1, 5)
    weight[0, 0, 3] = bad
    with pytest.raises(ValueCheckError, match=r"^weight: expected"):
        fit_gain_bias(source, source, weight)
    for eps in (math.inf, math.nan, -1.0):
        with pytest.raises(ValueError, match=r"^eps: expected a finite non-negative number"):
            fit_gain_bias(source, source, torch.ones(1, 1, 5), eps=eps)
