"""A small procedural generator of plausible SMPL poses and motion clips.

No motion-capture data can be downloaded, so the synthetic benchmark animates its
people with a few parametric motions (walking, arm swing, bending, squatting) with
random amplitudes, phases and speeds, inside per-joint angle limits, plus a slow
turn of the whole body. Each clip is a sequence of axis-angle poses over the 24 SMPL
joints.

Convention:
    Joint order is SMPL's (0 pelvis, 1/2 left/right hip, 3 spine1, 4/5 knees,
    6 spine2, 7/8 ankles, 9 spine3, 10/11 feet, 12 neck, 13/14 collars, 15 head,
    16/17 shoulders, 18/19 elbows, 20/21 wrists, 22/23 hands). Joint rotations are
    axis-angle in the body frame of the rest pose (y up, x towards the body's left,
    z forward), composed as ``R_x R_y R_z``: a negative rotation about x swings a leg
    (or a lowered arm) forward, a positive one bends a knee backwards; rotations about
    z lower the arms from the T-pose. The global orientation returned is in the OpenCV camera
    frame: ``R_x(pi) @ R_y(yaw)``, so yaw 0 faces the camera upright.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from kornia_tpose.core.check import check_positive
from kornia_tpose.geometry.rotations import axis_angle_to_rotmat, rotmat_to_axis_angle

__all__ = ["MOTIONS", "MotionClip", "generate_clip", "random_poses", "JOINT_LIMITS"]

MOTIONS = ("walk", "arm_swing", "bend", "squat")

# (joint, axis) -> (low, high) radians; everything not listed stays within +-0.15.
JOINT_LIMITS: dict[tuple[int, int], tuple[float, float]] = {
    (1, 0): (-1.4, 0.6), (2, 0): (-1.4, 0.6),  # hip flexion (negative = forward)
    (1, 2): (-0.2, 0.6), (2, 2): (-0.6, 0.2),  # hip abduction
    (4, 0): (0.0, 2.2), (5, 0): (0.0, 2.2),  # knees bend backwards only
    (7, 0): (-0.5, 0.5), (8, 0): (-0.5, 0.5),  # ankles
    (3, 0): (-0.3, 0.7), (6, 0): (-0.3, 0.6), (9, 0): (-0.3, 0.5),  # spine flexion
    (3, 1): (-0.3, 0.3), (6, 1): (-0.3, 0.3), (9, 1): (-0.3, 0.3),  # spine twist
    (12, 0): (-0.4, 0.5), (15, 0): (-0.4, 0.4), (15, 1): (-0.6, 0.6),  # neck, head
    (16, 2): (-1.5, 0.4), (17, 2): (-0.4, 1.5),  # shoulders: lower the arms
    (16, 0): (-1.4, 0.7), (17, 0): (-1.4, 0.7),  # shoulders: swing (negative = forward)
    (18, 1): (-2.2, 0.0), (19, 1): (0.0, 2.2),  # elbows bend forwards only
}
_DEFAULT_LIMIT = 0.15


@dataclass
class MotionClip:
    """One generated clip.

    Attributes:
        body_pose: ``(T, 24, 3)`` axis-angle in the body frame (root = the turn only,
            ``R_y(yaw)``).
        global_orient: ``(T, 3)`` axis-angle root rotation in the camera frame,
            ``R_x(pi) @ R_y(yaw)``.
        pose: ``(T, 24, 3)`` ``body_pose`` with ``global_orient`` as joint 0: what a
            body model takes to render the clip in the camera frame.
        motion: the motion's name.
    """

    body_pose: torch.Tensor
    global_orient: torch.Tensor
    pose: torch.Tensor
    motion: str


def _clamp_to_limits(angles: torch.Tensor) -> torch.Tensor:
    low = torch.full((24, 3), -_DEFAULT_LIMIT, dtype=angles.dtype)
    high = torch.full((24, 3), _DEFAULT_LIMIT, dtype=angles.dtype)
    low[0], high[0] = -math.inf, math.inf  # the root turns freely (its yaw only)
    for (joint, axis), (lo, hi) in JOINT_LIMITS.items():
        low[joint, axis], high[joint, axis] = lo, hi
    return torch.maximum(torch.minimum(angles, high), low)


def _uniform(g: torch.Generator, low: float, high: float) -> float:
    return low + (high - low) * float(torch.rand((), generator=g, dtype=torch.float64))


def _motion_angles(motion: str, phase: torch.Tensor, g: torch.Generator) -> torch.Tensor:
    """Per-joint Euler-like angles ``(T, 24, 3)`` of one motion along ``phase`` (T,)."""
    t = phase.shape[0]
    a = torch.zeros(t, 24, 3, dtype=torch.float64)
    s, c = torch.sin(phase), torch.cos(phase)
    lower = _uniform(g, 1.0, 1.4)  # arms lowered from the T-pose
    a[:, 16, 2], a[:, 17, 2] = -lower, lower
    if motion == "walk":
        hip, knee, arm = _uniform(g, 0.3, 0.6), _uniform(g, 0.4, 0.9), _uniform(g, 0.3, 0.6)
        a[:, 1, 0], a[:, 2, 0] = -hip * s, hip * s
        a[:, 4, 0] = knee * torch.relu(c)
        a[:, 5, 0] = knee * torch.relu(-c)
        a[:, 16, 0], a[:, 17, 0] = arm * s, -arm * s
        a[:, 18, 1], a[:, 19, 1] = -0.4 - 0.2 * s, 0.4 - 0.2 * s
        a[:, 3, 1] = 0.1 * s
    elif motion == "arm_swing":
        amp = _uniform(g, 0.5, 1.0)
        a[:, 16, 0] = -amp * (0.5 + 0.5 * s)
        a[:, 17, 0] = -amp * (0.5 - 0.5 * s)
        a[:, 16, 2] = -lower + 0.5 * (0.5 + 0.5 * c)
        a[:, 17, 2] = lower - 0.5 * (0.5 - 0.5 * c)
        a[:, 18, 1], a[:, 19, 1] = -amp * (0.5 + 0.5 * c), amp * (0.5 - 0.5 * c)
        a[:, 15, 1] = 0.4 * s
    elif motion == "bend":
        amp = _uniform(g, 0.3, 0.6) * (0.5 - 0.5 * c)
        a[:, 3, 0], a[:, 6, 0], a[:, 9, 0] = amp, amp, 0.8 * amp
        a[:, 1, 0], a[:, 2, 0] = -0.6 * amp, -0.6 * amp
        a[:, 16, 0], a[:, 17, 0] = -1.5 * amp, -1.5 * amp
        a[:, 12, 0] = 0.5 * amp
    elif motion == "squat":
        amp = _uniform(g, 0.4, 1.0) * (0.5 - 0.5 * c)
        a[:, 1, 0], a[:, 2, 0] = -amp, -amp
        a[:, 4, 0], a[:, 5, 0] = 1.8 * amp, 1.8 * amp
        a[:, 7, 0], a[:, 8, 0] = -0.4 * amp, -0.4 * amp
        a[:, 3, 0] = 0.3 * amp
        a[:, 16, 0], a[:, 17, 0] = -amp, -amp
    else:
        raise ValueError(f"motion: expected one of {list(MOTIONS)}, got {motion!r}")
    return a


def _euler_to_axis_angle(angles: torch.Tensor) -> torch.Tensor:
    """Compose ``R_x(a_x) R_y(a_y) R_z(a_z)`` per joint and return axis-angle."""
    eye = torch.zeros_like(angles)
    rx = axis_angle_to_rotmat(torch.stack([angles[..., 0], eye[..., 0], eye[..., 0]], -1))
    ry = axis_angle_to_rotmat(torch.stack([eye[..., 0], angles[..., 1], eye[..., 0]], -1))
    rz = axis_angle_to_rotmat(torch.stack([eye[..., 0], eye[..., 0], angles[..., 2]], -1))
    return rotmat_to_axis_angle(rx @ ry @ rz)


def generate_clip(
    num_frames: int,
    generator: torch.Generator,
    motion: str | None = None,
    turn: float = 0.35,
    noise: float = 0.05,
) -> MotionClip:
    """Generate one clip of ``num_frames`` frames of a random (or the named) motion.

    Args:
        num_frames: clip length ``T``.
        generator: the random source (deterministic by its seed).
        motion: one of ``MOTIONS``; drawn at random when ``None``.
        turn: largest yaw change between consecutive frames (radians); the yaw also
            starts at a random angle, so clips show the person from all sides.
        noise: standard deviation of per-joint angle jitter (radians).

    Returns:
        The :class:`MotionClip`: ``(T, 24, 3)`` axis-angle poses (body frame, and with
        the root in the camera frame), and the motion's name.

    Raises:
        ValueError: naming ``num_frames``, when it is not an integer >= 1 (a Python or
            numpy integer, not a bool); naming ``motion``, when it is not one of
            ``MOTIONS``.

    Example:
        >>> clip = generate_clip(5, torch.Generator().manual_seed(0), motion="walk")
        >>> clip.pose.shape, clip.motion
        (torch.Size([5, 24, 3]), 'walk')
    """
    num_frames = check_positive(num_frames, "num_frames", "an integer >= 1", integer=True)
    g = generator
    if motion is None:
        motion = MOTIONS[int(torch.randint(len(MOTIONS), (1,), generator=g))]
    speed = _uniform(g, 0.35, 0.8)
    phase = _uniform(g, 0.0, 2 * math.pi) + speed * torch.arange(num_frames, dtype=torch.float64)
    angles = _motion_angles(motion, phase, g)
    angles = angles + noise * torch.randn(angles.shape, generator=g, dtype=torch.float64)
    yaw0 = _uniform(g, -math.pi, math.pi)
    yaw_rate = _uniform(g, -turn, turn)
    angles[:, 0] = 0.0
    angles[:, 0, 1] = yaw0 + yaw_rate * torch.arange(num_frames, dtype=torch.float64)
    angles = _clamp_to_limits(angles)
    body_pose = _euler_to_axis_angle(angles)
    flip = axis_angle_to_rotmat(torch.tensor([math.pi, 0.0, 0.0], dtype=torch.float64))
    root = flip @ axis_angle_to_rotmat(body_pose[:, 0])
    global_orient = rotmat_to_axis_angle(root)
    pose = body_pose.clone()
    pose[:, 0] = global_orient
    return MotionClip(body_pose.float(), global_orient.float(), pose.float(), motion)


def random_poses(count: int, generator: torch.Generator, clip_length: int = 8) -> torch.Tensor:
    """Draw ``count`` poses ``(count, 24, 3)`` (camera-frame root) from random clips.

    The "independent dataset of 3D poses" of the adversarial prior: frames of
    random clips, shuffled.

    Args:
        count: the number of poses, at least 1.
        generator: the random source (deterministic by its seed).
        clip_length: the frames of each clip the poses are drawn from, at least 1.

    Returns:
        ``(count, 24, 3)`` axis-angle poses, the root in the camera frame.

    Raises:
        ValueError: naming ``count`` or ``clip_length``, when it is not an integer >= 1
            (a Python or numpy integer, not a bool).
    """
    count = check_positive(count, "count", "an integer >= 1", integer=True)
    clip_length = check_positive(clip_length, "clip_length", "an integer >= 1", integer=True)
    clips = [generate_clip(clip_length, generator).pose for _ in range(-(-count // clip_length))]
    poses = torch.cat(clips)
    order = torch.randperm(poses.shape[0], generator=generator)
    return poses[order[:count]]


def real_pose_pool(num_betas: int, count: int = 2000, seed: int = 0,
                   beta_std: float = 0.8):
    """The adversarial prior's pool of "real" samples: :func:`random_poses` and betas.

    ``count`` poses and ``(count, num_betas)`` betas drawn with standard deviation
    ``beta_std``, from one generator seeded with ``10_000 + seed`` (so a pool never
    shares its draws with the data of the same seed).

    Returns:
        A :class:`~kornia_tpose.training.prior.real_poses.RealPoseSampler`.
    """
    from kornia_tpose.training.prior.real_poses import RealPoseSampler

    generator = torch.Generator().manual_seed(10_000 + seed)
    poses = random_poses(count, generator)
    betas = beta_std * torch.randn(count, num_betas, generator=generator)
    return RealPoseSampler(poses, betas)
