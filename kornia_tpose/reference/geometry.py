"""Reference checks of the geometry layer: the camera against OpenCV, rotations against scipy."""

from __future__ import annotations

import math

import numpy as np
import torch

from kornia_tpose.geometry.camera import WeakPerspectiveCamera
from kornia_tpose.geometry.rotations import (
    axis_angle_to_rotmat,
    rot6d_to_rotmat,
    rotmat_to_axis_angle,
    rotmat_to_rot6d,
)
from kornia_tpose.reference.registry import CheckResult, reference_check

__all__ = ["check_camera_vs_opencv", "check_rotations_vs_scipy"]

_CAMERA_TOL = 1e-9
_ROTATION_TOL = 1e-10


def _random_rotation(gen: torch.Generator) -> torch.Tensor:
    axis = torch.randn(3, generator=gen, dtype=torch.float64)
    angle = torch.rand(1, generator=gen, dtype=torch.float64) * math.pi
    return axis_angle_to_rotmat(axis / axis.norm() * angle)


@reference_check("camera_vs_opencv", cases=20, requires=("cv2",))
def check_camera_vs_opencv(seed: int, cases: int) -> CheckResult:
    """The perspective conversion of the weak-perspective camera against ``cv2.projectPoints``.

    Each case draws a camera (scale, translation, rotation), an image size, a focal
    length and a body-sized point cloud, converts the camera with
    :meth:`~kornia_tpose.geometry.camera.WeakPerspectiveCamera.to_pinhole` and measures, in
    pixels (float64):
    kornia's ``PinholeCamera.project`` against ``cv2.projectPoints`` for the same
    camera; the weak-perspective projection against ``cv2.projectPoints`` for points
    on the body's plane (where the two cameras coincide); and the camera recovered
    by :meth:`~kornia_tpose.geometry.camera.WeakPerspectiveCamera.from_pinhole` against the
    original. The figure is
    the worst error over all cases.
    """
    import cv2

    gen = torch.Generator().manual_seed(seed)
    worst, worst_what = 0.0, ""
    for case in range(cases):
        height, width = (int(v) for v in torch.randint(64, 640, (2,), generator=gen))
        size = (height, height) if case % 2 == 0 else (height, width)
        focal = float(200 + 5000 * torch.rand(1, generator=gen, dtype=torch.float64))
        rotation = _random_rotation(gen)[None]
        scale = 0.5 + torch.rand(1, generator=gen, dtype=torch.float64)
        translation = 0.3 * torch.randn(1, 2, generator=gen, dtype=torch.float64)
        camera = WeakPerspectiveCamera(scale, translation, rotation)
        extent = torch.tensor([0.6, 1.8, 0.4], dtype=torch.float64)
        points = (torch.rand(1, 200, 3, generator=gen, dtype=torch.float64) - 0.5) * extent
        on_plane = points @ rotation[0].T
        on_plane[..., 2] = 0
        on_plane = on_plane @ rotation[0]

        pinhole = camera.to_pinhole(focal, size)
        k = pinhole.camera_matrix[0].numpy()
        rvec, _ = cv2.Rodrigues(pinhole.rotation_matrix[0].numpy())
        tvec = pinhole.translation_vector[0].numpy()

        def opencv(p: torch.Tensor, k=k, rvec=rvec, tvec=tvec) -> np.ndarray:
            return cv2.projectPoints(p[0].numpy(), rvec, tvec, k, None)[0][:, 0]

        errors = {
            "kornia pinhole vs cv2": np.abs(pinhole.project(points)[0].numpy() - opencv(points)),
            "weak perspective vs cv2 on the body plane": np.abs(
                camera.project_pixels(on_plane, size)[0].numpy() - opencv(on_plane)
            ),
        }
        back = WeakPerspectiveCamera.from_pinhole(pinhole)
        errors["from_pinhole round trip (pixels)"] = np.abs(
            back.project_pixels(points, size)[0].numpy()
            - camera.project_pixels(points, size)[0].numpy()
        )
        for what, err in errors.items():
            if float(err.max()) > worst:
                worst, worst_what = float(err.max()), f"{what} (case {case}, image {size})"
    return CheckResult(
        name="camera_vs_opencv",
        cases=cases,
        agreement=worst,
        tolerance=f"<= {_CAMERA_TOL:g}",
        passed=worst <= _CAMERA_TOL,
        metric="max pixel error (float64)",
        detail=f"worst: {worst_what}" if worst_what else "",
    )


@reference_check("rotations_vs_scipy", cases=20, requires=("scipy",))
def check_rotations_vs_scipy(seed: int, cases: int) -> CheckResult:
    """Rotation conversions against ``scipy.spatial.transform.Rotation`` (float64).

    Each case draws 64 rotations (including angles below 1e-4 rad, where the Taylor
    branch is used, and angles near pi) and compares ``axis_angle_to_rotmat`` with
    ``Rotation.from_rotvec``, ``rotmat_to_axis_angle`` with ``Rotation.as_rotvec``
    (as rotations, since the axis sign is free at pi), and the 6D decoding of scipy's
    two first columns packed by hand in both layouts. The figure is the worst
    absolute matrix-entry error.
    """
    from scipy.spatial.transform import Rotation

    gen = torch.Generator().manual_seed(seed)
    worst, worst_what = 0.0, ""
    for case in range(cases):
        axis = torch.randn(64, 3, generator=gen, dtype=torch.float64)
        axis = axis / axis.norm(dim=-1, keepdim=True)
        angle = torch.rand(64, 1, generator=gen, dtype=torch.float64) * math.pi
        angle[:8] = angle[:8] * 1e-4
        angle[8:16] = math.pi - angle[8:16] * 1e-3
        aa = axis * angle
        expected = Rotation.from_rotvec(aa.numpy()).as_matrix()
        rotmat = axis_angle_to_rotmat(aa)
        back = Rotation.from_rotvec(rotmat_to_axis_angle(rotmat).numpy()).as_matrix()
        columns = torch.from_numpy(expected[:, :, :2])
        interleaved = columns.reshape(64, 6)
        stacked = columns.transpose(1, 2).reshape(64, 6)
        errors = {
            "axis_angle_to_rotmat": np.abs(rotmat.numpy() - expected),
            "rotmat_to_axis_angle": np.abs(back - expected),
            "rot6d interleaved": np.abs(rot6d_to_rotmat(interleaved).numpy() - expected),
            "rot6d columns": np.abs(rot6d_to_rotmat(stacked, "columns").numpy() - expected),
            "rotmat_to_rot6d columns": np.abs(
                rotmat_to_rot6d(torch.from_numpy(expected), "columns").numpy() - stacked.numpy()
            ),
        }
        for what, err in errors.items():
            if float(err.max()) > worst:
                worst, worst_what = float(err.max()), f"{what} (case {case})"
    return CheckResult(
        name="rotations_vs_scipy",
        cases=cases,
        agreement=worst,
        tolerance=f"<= {_ROTATION_TOL:g}",
        passed=worst <= _ROTATION_TOL,
        metric="max abs matrix error (float64)",
        detail=f"worst: {worst_what}" if worst_what else "",
    )
