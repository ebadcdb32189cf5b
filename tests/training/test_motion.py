import math

import numpy as np
import pytest
import torch

from kornia_tpose.geometry.rotations import axis_angle_to_rotmat
from kornia_tpose.training.synthetic.motion import MOTIONS, generate_clip, random_poses


def _g(seed=0):
    return torch.Generator().manual_seed(seed)


@pytest.mark.parametrize("motion", MOTIONS)
def test_clip_shapes_and_determinism(motion):
    a = generate_clip(6, _g(3), motion=motion)
    b = generate_clip(6, _g(3), motion=motion)
    assert a.pose.shape == (6, 24, 3) and a.global_orient.shape == (6, 3)
    assert torch.equal(a.pose, b.pose)
    assert torch.isfinite(a.pose).all()
    assert not torch.equal(a.pose, generate_clip(6, _g(4), motion=motion).pose)


def test_convention_root_is_flip_times_yaw():
    clip = generate_clip(4, _g(1), noise=0.0)
    flip = axis_angle_to_rotmat(torch.tensor([math.pi, 0.0, 0.0]))
    expected = flip @ axis_angle_to_rotmat(clip.body_pose[:, 0])
    torch.testing.assert_close(axis_angle_to_rotmat(clip.global_orient), expected,
                               atol=1e-5, rtol=0)
    # the body root is a pure yaw (rotation about the body's y axis)
    assert clip.body_pose[:, 0, [0, 2]].abs().max() < 1e-6
    assert torch.equal(clip.pose[:, 1:], clip.body_pose[:, 1:])


def test_convention_walk_moves_legs_front_and_back_and_knees_bend_backwards():
    clip = generate_clip(40, _g(2), motion="walk", noise=0.0)
    down = torch.tensor([0.0, -1.0, 0.0])
    left_leg = axis_angle_to_rotmat(clip.body_pose[:, 1]) @ down
    right_leg = axis_angle_to_rotmat(clip.body_pose[:, 2]) @ down
    # z forward: over a walk cycle each leg goes both in front of and behind the body,
    # and the two legs are in opposite phase
    assert left_leg[:, 2].max() > 0.2 and left_leg[:, 2].min() < -0.2
    assert (left_leg[:, 2] * right_leg[:, 2]).max() <= 1e-6
    shin = axis_angle_to_rotmat(clip.body_pose[:, 4]) @ down
    assert (shin[:, 2] <= 1e-6).all()  # the knee never bends forwards


def test_joint_limits_hold_with_noise():
    for seed in range(5):
        pose = generate_clip(10, _g(seed), noise=0.3).body_pose
        # unlisted joints (e.g. the wrists 20/21): three Euler angles within +-0.15,
        # so the rotation angle is at most 0.45
        assert pose[:, 20].norm(dim=-1).max() <= 0.45 + 1e-5
        # knees: x angle within [0, 2.2], the others within +-0.15
        assert (pose[:, 4].norm(dim=-1) <= 2.2 + 0.3 + 1e-5).all()


def test_random_poses():
    poses = random_poses(13, _g(0), clip_length=4)
    assert poses.shape == (13, 24, 3)
    assert torch.equal(poses, random_poses(13, _g(0), clip_length=4))


def test_bad_arguments():
    with pytest.raises(ValueError, match="motion"):
        generate_clip(3, _g(), motion="dance")
    with pytest.raises(ValueError, match="num_frames"):
        generate_clip(0, _g())
    with pytest.raises(ValueError, match="count"):
        random_poses(0, _g())


def test_clips_keep_turning_across_half_a_turn():
    # the yaw grows by the clip's rate every frame, also where it crosses +-pi (it was
    # clamped there, so one clip in seven froze at the back view)
    from scipy.spatial.transform import Rotation

    generator = torch.Generator().manual_seed(0)
    crossed = 0
    for _ in range(60):
        clip = generate_clip(8, generator)
        body = Rotation.from_rotvec(clip.body_pose[:, 0].double().numpy()).as_matrix()
        yaw = np.arctan2(body[:, 0, 2], body[:, 0, 0])  # R_y(yaw)
        steps = np.angle(np.exp(1j * np.diff(yaw)))  # wrapped to (-pi, pi]
        np.testing.assert_allclose(steps, steps[0], atol=1e-5)
        crossed += int(np.any(np.abs(np.diff(yaw)) > np.pi))
    assert crossed >= 3  # clips that cross the back view were among them
