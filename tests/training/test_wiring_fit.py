"""fit_frames' wiring, value by value: the keypoint joints, the blurred images on the
steps that reuse the visibility, and the visibility's refresh, each against a known
answer or a second run that computes the same quantity from scratch."""

import pytest
import torch

from kornia_tpose.geometry.camera import WeakPerspectiveCamera
from kornia_tpose.geometry.rotations import axis_angle_to_rotmat, rotmat_to_rot6d
from kornia_tpose.losses.composite import LossWeights
from kornia_tpose.texture import TextureMapper
from kornia_tpose.training.fitting.fit import FitConfig, fit_frames, initial_parameters


def _frames(data):
    index = data.indices("test")[:3]
    return (data.images[index], data.keypoints[index], data.confidence[index],
            data.groups("clip")[index], index)


def test_keypoint_joints_select_the_body_joints_of_the_keypoints(
        tiny_benchmark, synthetic_body_and_layout):
    """The synthetic keypoints are the body's joints projected by our camera, without
    noise: from the truth, a subset of them with their joints costs 0."""
    body, _ = synthetic_body_and_layout
    d = tiny_benchmark
    images, kp, conf, group, index = _frames(d)
    truth = (rotmat_to_rot6d(axis_angle_to_rotmat(d.pose[index])), d.betas[index],
             d.camera[index])
    joints = [12, 3, 20, 7, 16, 0, 22]
    config = FitConfig(steps=1, lr=0.0, weights=LossWeights(keypoints=1.0))
    fit = fit_frames(body, images, kp[:, joints], conf[:, joints], group, joints,
                     config=config, init=truth)
    assert fit.history["keypoints"][0] < 1e-8
    other = fit_frames(body, images, kp[:, joints], conf[:, joints], group,
                       list(range(len(joints))), config=config, init=truth)
    assert other.history["keypoints"][0] > 1e-3  # the scene tells the joints apart


def test_steps_that_reuse_the_visibility_sample_the_same_blurred_images(
        tiny_benchmark, synthetic_body_and_layout, synthetic_paths):
    """With a zero learning rate nothing moves, so every step's texture term is the same:
    the steps between two visibility updates sample the same (blurred) images."""
    body, _ = synthetic_body_and_layout
    images, kp, conf, group, _ = _frames(tiny_benchmark)
    mapper = TextureMapper.from_obj(synthetic_paths.obj, 16)
    config = FitConfig(steps=3, lr=0.0, weights=LossWeights(keypoints=1.0, texture=1.0),
                       texture_blur=1.5, visibility_every=3)
    fit = fit_frames(body, images, kp, conf, group, list(range(24)), config=config,
                     mapper=mapper)
    first, *later = fit.history["texture"]
    assert first > 1e-3
    for value in later:
        assert abs(value - first) < 1e-6 * first
    # the unblurred images would give another value: the check has power
    sharp = fit_frames(body, images, kp, conf, group, list(range(24)), mapper=mapper,
                       config=FitConfig(steps=1, lr=0.0, texture_blur=0.0,
                                        weights=LossWeights(keypoints=1.0, texture=1.0)))
    assert abs(sharp.history["texture"][0] - first) > 1e-3 * first


def test_the_visibility_is_recomputed_every_visibility_every_steps(
        tiny_benchmark, synthetic_body_and_layout, synthetic_paths):
    """Step 2 of a run with ``visibility_every=2`` computes a fresh visibility: its texture
    term equals that of a run started from the parameters reached after two steps."""
    body, _ = synthetic_body_and_layout
    images, kp, conf, group, _ = _frames(tiny_benchmark)
    mapper = TextureMapper.from_obj(synthetic_paths.obj, 16)
    joints = list(range(24))
    init = initial_parameters(body, kp, conf, joints)

    def run(steps, start):
        config = FitConfig(steps=steps, lr=0.05, visibility_every=2,
                           weights=LossWeights(keypoints=1.0, texture=1.0))
        return fit_frames(body, images, kp, conf, group, joints, config=config, mapper=mapper,
                          init=start)

    three = run(3, init)
    two = run(2, init)
    fresh = run(1, (two.rot6d, two.betas, two.camera))
    assert abs(three.history["texture"][2] - fresh.history["texture"][0]) < 1e-6
    # the visibility did change over the two steps (it depends on the geometry only)

    def visibility(rot6d, betas, camera):
        verts = body(pose=rot6d, betas=betas, pose_type="rot6d").vertices
        return mapper(images, verts, WeakPerspectiveCamera.from_vector(camera)).visibility

    assert not torch.equal(visibility(*init), visibility(two.rot6d, two.betas, two.camera))


def test_texture_start_runs_the_first_steps_without_the_texture_term(
        tiny_benchmark, synthetic_body_and_layout, synthetic_paths):
    """Before ``texture_start`` the fit is the fit without texture, step for step; from it
    on, the texture term counts, with a visibility computed at that step: its first value
    equals that of a run started there with texture from step 0."""
    body, _ = synthetic_body_and_layout
    images, kp, conf, group, _ = _frames(tiny_benchmark)
    mapper = TextureMapper.from_obj(synthetic_paths.obj, 16)
    joints = list(range(24))
    init = initial_parameters(body, kp, conf, joints)

    def run(steps, weights, start=0, init=init):
        config = FitConfig(steps=steps, lr=0.05, visibility_every=4, texture_start=start,
                           weights=weights)
        return fit_frames(body, images, kp, conf, group, joints, config=config, mapper=mapper,
                          init=init)

    with_texture = LossWeights(keypoints=1.0, texture=1.0)
    late = run(4, with_texture, start=2)
    plain = run(2, LossWeights(keypoints=1.0))
    assert late.history["keypoints"][:2] == plain.history["keypoints"]
    fresh = run(1, with_texture, init=(plain.rot6d, plain.betas, plain.camera))
    assert abs(late.history["texture"][2] - fresh.history["texture"][0]) < 1e-6
    assert fresh.history["texture"][0] > 1e-3
    # from step 0 the texture term changes the first steps: the check has power
    early = run(2, with_texture)
    assert early.history["keypoints"][1] != plain.history["keypoints"][1]


def test_fit_config_refuses_negative_counts():
    import pytest

    for name in ("steps", "texture_start", "visibility_every"):
        with pytest.raises(ValueError, match=f"FitConfig.{name}"):
            FitConfig(**{name: -1})
    with pytest.raises(ValueError, match="FitConfig.steps"):
        FitConfig(steps=2.5)


def test_the_silhouette_term_compares_the_strided_projected_vertices_with_each_frames_mask(
        tiny_benchmark, synthetic_body_and_layout):
    """From the truth with a zero learning rate, the silhouette term of the first step is
    the mean over the frames of the slow loop's value on that frame's own mask, for the
    vertices ``silhouette_points`` selects; a frame given another frame's mask, or all
    vertices, give other values (the check has power)."""
    from kornia_tpose.losses.silhouette import silhouette_loss_naive

    body, _ = synthetic_body_and_layout
    d = tiny_benchmark
    images, kp, conf, group, index = _frames(d)
    truth = (rotmat_to_rot6d(axis_angle_to_rotmat(d.pose[index])), d.betas[index],
             d.camera[index])
    masks = d.masks[index][:, None]
    count = int(body.faces.max()) + 1
    stride = -(-count // 300)

    def first_step(person_mask, points):
        config = FitConfig(steps=1, lr=0.0, silhouette_points=points,
                           weights=LossWeights(keypoints=1.0, silhouette=1.0))
        return fit_frames(body, images, kp, conf, group, list(range(24)), config=config,
                          init=truth, person_mask=person_mask).history["silhouette"][0]

    with torch.no_grad():
        vertices = body(pose=truth[0], betas=truth[1], pose_type="rot6d").vertices
        points = WeakPerspectiveCamera.from_vector(truth[2]).project(vertices[:, ::stride])
        expected = float(silhouette_loss_naive(points.double(), masks))
    assert first_step(masks, 300) == pytest.approx(expected, rel=1e-5)
    assert abs(first_step(masks.flip(0), 300) - expected) > 0.1 * expected
    assert abs(first_step(masks, 0) - expected) > 1e-3 * expected


def test_the_silhouette_term_needs_person_masks(tiny_benchmark, synthetic_body_and_layout):
    body, _ = synthetic_body_and_layout
    images, kp, conf, group, _ = _frames(tiny_benchmark)
    config = FitConfig(steps=1, weights=LossWeights(keypoints=1.0, silhouette=1.0))
    with pytest.raises(ValueError, match="person_mask: required"):
        fit_frames(body, images, kp, conf, group, list(range(24)), config=config)
