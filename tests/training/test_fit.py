import math

import numpy as np
import pytest
import torch

from kornia_tpose.geometry.camera import WeakPerspectiveCamera
from kornia_tpose.geometry.rotations import axis_angle_to_rotmat
from kornia_tpose.losses.composite import LossWeights
from kornia_tpose.metrics import mpjpe
from kornia_tpose.texture import TextureMapper
from kornia_tpose.training.fitting.fit import (
    FitConfig,
    _fit_scale_translation,
    fit_frames,
    initial_parameters,
    mean_real_pose,
)
from kornia_tpose.training.prior.real_poses import RealPoseSampler
from kornia_tpose.training.synthetic.motion import random_poses


def test_fit_scale_translation_matches_lstsq():
    g = torch.Generator().manual_seed(0)
    p = torch.randn(3, 7, 2, generator=g, dtype=torch.float64)
    x = 0.7 * p + torch.tensor([0.1, -0.2], dtype=torch.float64)
    x = x + 0.01 * torch.randn(x.shape, generator=g, dtype=torch.float64)
    c = torch.rand(3, 7, generator=g, dtype=torch.float64)
    s, t, cost = _fit_scale_translation(p, x, c)
    for b in range(3):
        # unknowns (s, tx, ty): rows [px, 1, 0] and [py, 0, 1], weighted by sqrt(c)
        a = np.zeros((14, 3))
        a[:7, 0], a[:7, 1] = p[b, :, 0], 1
        a[7:, 0], a[7:, 2] = p[b, :, 1], 1
        rhs = np.concatenate([x[b, :, 0], x[b, :, 1]])
        w = np.sqrt(np.concatenate([c[b], c[b]]))
        sol, *_ = np.linalg.lstsq(a * w[:, None], rhs * w, rcond=None)
        np.testing.assert_allclose([s[b], t[b, 0], t[b, 1]], sol, atol=1e-10)
        res = (a @ sol - rhs) * w
        np.testing.assert_allclose(cost[b], (res**2).sum(), atol=1e-10)


def test_initial_parameters_recover_camera_and_facing(synthetic_body_and_layout):
    body, _ = synthetic_body_and_layout
    flip = axis_angle_to_rotmat(torch.tensor([math.pi, 0.0, 0.0]))
    pose = torch.eye(3).repeat(2, 24, 1, 1)
    pose[0, 0] = flip  # facing the camera
    pose[1, 0] = flip @ axis_angle_to_rotmat(torch.tensor([0.0, math.pi, 0.0]))  # its back
    joints = body(pose=pose, pose_type="rotmat").joints
    cam = WeakPerspectiveCamera.from_vector(torch.tensor([[0.8, 0.1, -0.05], [1.1, 0.0, 0.2]]))
    kp = cam.project(joints)
    rot6d, betas, camera = initial_parameters(body, kp, torch.ones(2, 24), list(range(24)))
    torch.testing.assert_close(camera, cam.to_vector(), atol=1e-5, rtol=0)
    out = body(pose=rot6d, pose_type="rot6d")
    torch.testing.assert_close(out.rotmats[:, 0], pose[:, 0], atol=1e-5, rtol=0)
    assert torch.equal(betas, torch.zeros(2, 10))


def test_fit_reduces_errors(tiny_benchmark, synthetic_body_and_layout, synthetic_paths):
    body, _ = synthetic_body_and_layout
    d = tiny_benchmark
    idx = d.indices("test")[:3]
    mapper = TextureMapper.from_obj(synthetic_paths.obj, 16)
    real = RealPoseSampler(random_poses(64, torch.Generator().manual_seed(1)))
    config = FitConfig(steps=8, weights=LossWeights(adversarial=0.01, texture=0.5, shape=0.1,
                                                    betas_norm=1e-3),
                       discriminator_warmup=2, real_batch=8)
    kp, conf = d.keypoints[idx], d.confidence[idx]
    group = d.groups("clip")[idx]
    result = fit_frames(body, d.images[idx], kp, conf, group, list(range(24)), config=config,
                        mapper=mapper, real=real)
    assert set(result.history) == {"keypoints", "betas_norm", "adversarial", "texture", "shape",
                                   "total"}
    assert all(len(v) == 8 for v in result.history.values())
    assert result.history["keypoints"][-1] < result.history["keypoints"][0]
    # 3D supervision moves the joints towards the truth
    init = initial_parameters(body, kp, conf, list(range(24)))
    before = mpjpe(body(pose=init[0], pose_type="rot6d").joints, d.joints3d[idx], root=0)
    sup = fit_frames(body, d.images[idx], kp, conf, group, list(range(24)), init=init,
                     config=FitConfig(steps=10, weights=LossWeights(joints3d=10.0)),
                     target_joints=d.joints3d[idx])
    after = mpjpe(body(pose=sup.rot6d, betas=sup.betas, pose_type="rot6d").joints,
                  d.joints3d[idx], root=0)
    assert after < before


def test_bad_arguments(tiny_benchmark, synthetic_body_and_layout):
    body, _ = synthetic_body_and_layout
    d = tiny_benchmark
    args = (body, d.images[:2], d.keypoints[:2], d.confidence[:2], d.groups()[:2],
            list(range(24)))
    with pytest.raises(ValueError, match="mapper"):
        fit_frames(*args, config=FitConfig(weights=LossWeights(texture=1.0)))
    with pytest.raises(ValueError, match="real"):
        fit_frames(*args, config=FitConfig(weights=LossWeights(adversarial=1.0)))
    with pytest.raises(ValueError, match="target_joints"):
        fit_frames(*args, config=FitConfig(weights=LossWeights(joints3d=1.0)))
    with pytest.raises(ValueError, match="keypoint_joints"):
        initial_parameters(body, d.keypoints[:2], d.confidence[:2], [0, 1])
    with pytest.raises(ValueError, match="confidence"):
        fit_frames(body, d.images[:2], d.keypoints[:2], d.confidence[:1], d.groups()[:2],
                   list(range(24)))


def test_person_mask_reaches_the_texture_term(tiny_benchmark, synthetic_body_and_layout,
                                              synthetic_paths):
    body, _ = synthetic_body_and_layout
    d = tiny_benchmark
    idx = d.indices("test")[:3]
    mapper = TextureMapper.from_obj(synthetic_paths.obj, 16)
    config = FitConfig(steps=1, weights=LossWeights(texture=1.0))
    args = (body, d.images[idx], d.keypoints[idx], d.confidence[idx], d.groups("clip")[idx],
            list(range(24)))
    seen = fit_frames(*args, config=config, mapper=mapper,
                      person_mask=d.masks[idx][:, None])
    hidden = fit_frames(*args, config=config, mapper=mapper,
                        person_mask=torch.zeros(3, 1, 32, 32))
    assert seen.history["texture"][0] > 0
    assert hidden.history["texture"][0] == 0.0  # no texel inside an empty mask
    # the (B, H, W) layout of the masks (PoseBatch.mask, SyntheticBenchmark.masks)
    flat = fit_frames(*args, config=config, mapper=mapper, person_mask=d.masks[idx])
    assert flat.history["texture"] == seen.history["texture"]


def _prior_fit_case(d, body, steps, warmup):
    """A 3-frame fit with the adversarial prior: the positional args, the pool, the config."""
    idx = d.indices("test")[:3]
    real = RealPoseSampler(random_poses(32, torch.Generator().manual_seed(1)))
    config = FitConfig(steps=steps, weights=LossWeights(adversarial=0.1),
                       discriminator_warmup=warmup, real_batch=4)
    args = (body, d.images[idx], d.keypoints[idx], d.confidence[idx], d.groups("clip")[idx],
            list(range(24)))
    return args, real, config


def test_fit_is_deterministic_given_the_generator(tiny_benchmark, synthetic_body_and_layout):
    body, _ = synthetic_body_and_layout
    args, real, config = _prior_fit_case(tiny_benchmark, body, steps=2, warmup=1)
    runs = []
    for _ in range(2):
        torch.rand(7)  # the global random state differs between the calls
        runs.append(fit_frames(*args, config=config, real=real,
                               generator=torch.Generator().manual_seed(3)))
    assert torch.equal(runs[0].rot6d, runs[1].rot6d)
    assert runs[0].history == runs[1].history


def test_mean_real_pose_is_the_default_start(tiny_benchmark, synthetic_body_and_layout):
    """init from mean_real_pose + the same generator is the fit without init, step by step."""
    from scipy.spatial.transform import Rotation

    body, _ = synthetic_body_and_layout
    args, real, config = _prior_fit_case(tiny_benchmark, body, steps=3, warmup=2)
    kp, conf = args[2], args[3]
    default = fit_frames(*args, config=config, real=real,
                         generator=torch.Generator().manual_seed(3))
    generator = torch.Generator().manual_seed(3)
    drawn = real.sample(512, generator=generator.clone_state(), dtype=torch.float32,
                        device="cpu").rotmats
    mean = mean_real_pose(real, generator)
    # the identity root, then per joint the chordal mean of the 512 drawn poses (scipy's)
    assert mean.shape == (24, 3, 3) and torch.equal(mean[0], torch.eye(3))
    for j in range(23):
        reference = Rotation.from_matrix(drawn[:, j].double().numpy()).mean().as_matrix()
        np.testing.assert_allclose(mean[1 + j].numpy(), reference, atol=1e-5)
    init = initial_parameters(body, kp, conf, list(range(24)), mean)
    explicit = fit_frames(*args, config=config, real=real, init=init, generator=generator)
    assert torch.equal(default.rot6d, explicit.rot6d)
    assert default.history == explicit.history
    # and a different start is a different fit (the comparison can fail)
    other = fit_frames(*args, config=config, real=real, init=initial_parameters(
        body, kp, conf, list(range(24))), generator=torch.Generator().manual_seed(3))
    assert not torch.equal(default.rot6d, other.rot6d)


@pytest.mark.parametrize("value", [math.nan, math.inf])
def test_missing_keypoints_may_hold_anything_in_the_fit(synthetic_body_and_layout, value):
    # the reproducer: a NaN keypoint of confidence 0 (documented as allowed) made the
    # initial camera NaN, and fit_frames stopped at step 0 "non-finite"
    body, _ = synthetic_body_and_layout
    g = torch.Generator().manual_seed(3)
    images = torch.rand(2, 3, 32, 32, generator=g)
    keypoints = 0.5 * torch.rand(2, 24, 2, generator=g) - 0.25
    confidence = torch.ones(2, 24)
    confidence[1, 5] = 0.0
    zeroed, held = keypoints.clone(), keypoints.clone()
    zeroed[1, 5] = 0.0
    held[1, 5] = value
    clean = initial_parameters(body, zeroed, confidence, list(range(24)))
    for got, want in zip(initial_parameters(body, held, confidence, list(range(24))), clean):
        assert torch.equal(got, want)
    group = torch.zeros(2, dtype=torch.long)
    config = FitConfig(steps=3)
    fitted = fit_frames(body, images, held, confidence, group, list(range(24)), config=config)
    expected = fit_frames(body, images, zeroed, confidence, group, list(range(24)),
                          config=config)
    assert torch.equal(fitted.rot6d, expected.rot6d) and torch.equal(fitted.camera,
                                                                       expected.camera)


def test_initial_parameters_check_the_keypoints_that_count(synthetic_body_and_layout):
    body, _ = synthetic_body_and_layout
    keypoints, confidence = torch.zeros(1, 24, 2), torch.ones(1, 24)
    keypoints[0, 3, 1] = math.nan
    with pytest.raises(ValueError, match=r"^keypoints: expected finite values where the "
                       r"confidence is > 0"):
        initial_parameters(body, keypoints, confidence, list(range(24)))
    confidence[0, 3] = -1.0
    with pytest.raises(ValueError, match=r"^confidence: expected values in \[0.0, inf\]"):
        initial_parameters(body, keypoints, confidence, list(range(24)))


def test_keypoints_in_pixels_are_refused_before_fitting(tiny_benchmark,
                                                       synthetic_body_and_layout):
    # the fit's keypoint term runs with the value checks off (its inputs checked once at
    # the start), so pixel keypoints were fitted as they came: a loss of thousands
    body, _ = synthetic_body_and_layout
    images = tiny_benchmark.images[:2]
    pixels = (tiny_benchmark.keypoints[:2] + 1) * 32 - 0.5  # the 64-pixel images' pixels
    confidence, group = torch.ones(2, 24), torch.zeros(2, dtype=torch.long)
    message = r"^keypoints: expected normalised image coordinates .*pixels_to_normalized"
    with pytest.raises(ValueError, match=message):
        fit_frames(body, images, pixels, confidence, group, list(range(24)),
                   config=FitConfig(steps=1))
    with pytest.raises(ValueError, match=message):
        initial_parameters(body, pixels, confidence, list(range(24)))


def _view_rotations(count: int) -> torch.Tensor:
    """World-to-camera rotations of ``count`` views turning about the vertical axis."""
    yaw = torch.arange(count, dtype=torch.float32) * (math.pi / 2)
    return axis_angle_to_rotmat(torch.stack([torch.zeros(count), yaw,
                                             torch.zeros(count)], -1))


def test_fit_reads_extrinsics_as_transforms_or_rotations(tiny_benchmark,
                                                         synthetic_body_and_layout):
    # PoseSample keeps a view's extrinsics as a 4 x 4 transform; the fit takes that or
    # its rotation, and under weak perspective the translation changes nothing.
    body, _ = synthetic_body_and_layout
    d = tiny_benchmark
    idx = d.indices("test")[:3]
    rotation = _view_rotations(3)
    transform = torch.eye(4).repeat(3, 1, 1)
    transform[:, :3, :3] = rotation
    transform[:, :3, 3] = torch.tensor([[0.3, -1.0, 4.0], [2.0, 0.5, -3.0], [0.0, 0.0, 7.0]])
    config = FitConfig(steps=3, weights=LossWeights(keypoints=1.0, mesh=1.0))
    args = (body, d.images[idx], d.keypoints[idx], d.confidence[idx],
            torch.zeros(3, dtype=torch.int64), list(range(24)))
    from_rotation = fit_frames(*args, config=config, extrinsics=rotation)
    from_transform = fit_frames(*args, config=config, extrinsics=transform)
    canonical = fit_frames(*args, config=config)
    assert from_transform.history == from_rotation.history
    assert torch.equal(from_transform.rot6d, from_rotation.rot6d)
    # the extrinsics reach the mesh term: the posed meshes of three turned views
    # disagree where the canonical meshes agree
    assert from_rotation.history["mesh"][0] > canonical.history["mesh"][0]


def test_fit_refuses_extrinsics_that_are_no_transforms(tiny_benchmark,
                                                       synthetic_body_and_layout):
    body, _ = synthetic_body_and_layout
    d = tiny_benchmark
    idx = d.indices("test")[:2]
    args = (body, d.images[idx], d.keypoints[idx], d.confidence[idx],
            torch.zeros(2, dtype=torch.int64), list(range(24)))
    config = FitConfig(steps=1, weights=LossWeights(keypoints=1.0, mesh=1.0))
    with pytest.raises(ValueError, match=r"extrinsics: expected shape \(B, 4, 4\).*\(B, 3, 3\)"
                                         r".*got \(2, 3, 4\)"):
        fit_frames(*args, config=config, extrinsics=torch.eye(4)[:3].repeat(2, 1, 1))
    projection = torch.eye(4).repeat(2, 1, 1)
    projection[1, 3, 2] = 1.0  # a projection matrix's last row, not a rigid transform's
    with pytest.raises(ValueError, match=r"extrinsics: .*last row is \(0, 0, 0, 1\).*frame 1"):
        fit_frames(*args, config=config, extrinsics=projection)


@pytest.mark.parametrize("pool_shapes", [False, True])
def test_fit_prior_leaves_the_shape_score_out_without_real_shapes(
        tiny_benchmark, synthetic_body_and_layout, pool_shapes):
    # A pool without shapes has no real shape to learn from: the prior then scores the
    # poses only, so the adversarial term alone never moves the betas.
    body, _ = synthetic_body_and_layout
    args, real, config = _prior_fit_case(tiny_benchmark, body, steps=3, warmup=2)
    if pool_shapes:
        real = RealPoseSampler(random_poses(32, torch.Generator().manual_seed(1)),
                               torch.randn(32, body.num_betas,
                                           generator=torch.Generator().manual_seed(2)))
    config = FitConfig(steps=3, weights=LossWeights(keypoints=0.0, adversarial=1.0),
                       discriminator_warmup=2, real_batch=4)
    init = initial_parameters(body, args[2], args[3], args[5])
    fitted = fit_frames(*args, config=config, real=real, init=init,
                        generator=torch.Generator().manual_seed(3))
    assert torch.equal(fitted.betas, init[1]) is not pool_shapes
    assert not torch.equal(fitted.rot6d, init[0])  # the poses are scored either way
