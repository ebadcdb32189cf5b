"""How a body's output fills the loss inputs, the same way for fitting and training.

:func:`~kornia_tpose.training.fitting.fit.fit_frames` (and its depth search) and
:class:`~kornia_tpose.training.lightning.module.TexturePoseModule` compose the same
:class:`~kornia_tpose.losses.composite.TexturePoseLoss` terms from a body's output; the
fields that depend on a convention, rather than on what each data source holds, are
filled here once (:func:`body_loss_inputs`). Each caller then adds what only it has
(texture maps, the adversarial prior's scores, 3D labels).

Convention:
    The mesh-consistency term compares, without extrinsics, the *canonical* meshes
    (``out.canonical_vertices``: no global rotation, no translation), and with the views'
    world-to-camera rotations the *posed* meshes about their root joint
    (``out.vertices - out.joints[:, :1]``: the global rotation turns the body about its
    root joint), which the term turns into the first view's frame
    (:func:`~kornia_tpose.losses.mesh_consistency.meshes_in_first_view`); a
    weak-perspective mesh has no depth, so only the rotations are used. The keypoint
    term compares the joints named by ``keypoint_joints`` (all when ``None``) projected
    by ``camera``; the silhouette term the projections of the ``outline`` vertices; the
    camera-scale term the cameras' scales.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch

from kornia_tpose.geometry.camera import WeakPerspectiveCamera
from kornia_tpose.losses.composite import LossInputs
from kornia_tpose.losses.silhouette import SilhouetteTarget

__all__ = ["body_loss_inputs"]


def body_loss_inputs(
    out,
    camera: WeakPerspectiveCamera,
    *,
    group: torch.Tensor,
    betas: torch.Tensor,
    extrinsics_rotation: torch.Tensor | None = None,
    keypoints: torch.Tensor | None = None,
    keypoint_confidence: torch.Tensor | None = None,
    keypoint_joints: Sequence[int] | None = None,
    silhouette: SilhouetteTarget | None = None,
    outline: torch.Tensor | None = None,
) -> LossInputs:
    """The :class:`~kornia_tpose.losses.composite.LossInputs` a body output fills.

    The shape terms' group and betas, the camera-scale term's scales, the
    mesh-consistency meshes (and the views' rotations), the keypoint term's joints and
    camera when ``keypoints`` are given, the silhouette term's projected vertices when
    ``silhouette`` is given; see the module's convention. The other fields are left
    ``None`` for the caller.

    Args:
        out: the body's output (:class:`~kornia_tpose.body.output.BodyOutput`) for the
            ``B`` images.
        camera: the ``B`` images' weak-perspective cameras (the predicted or fitted ones).
        group: ``(B,)`` the clip (or instant) of each image.
        betas: ``(B, K)`` the shape coefficients ``out`` was posed with.
        extrinsics_rotation: ``(B, 3, 3)`` world-to-camera rotations of calibrated views,
            or ``None``.
        keypoints: ``(B, J, 2)`` observed 2D keypoints, or ``None`` (no keypoint term).
        keypoint_confidence: ``(B, J)`` their confidences.
        keypoint_joints: which of the body's joints the keypoints are (all when ``None``).
        silhouette: the person masks' target, or ``None`` (no silhouette term).
        outline: ``(P,)`` the vertices the silhouette term projects (required with
            ``silhouette``).

    Raises:
        ValueError: ``silhouette`` without ``outline``.
    """
    inputs = LossInputs(group=group, betas=betas, mesh_vertices=out.canonical_vertices,
                        camera_scale=camera.scale)
    if extrinsics_rotation is not None:
        inputs.mesh_vertices = out.vertices - out.joints[:, :1]
        inputs.extrinsics_rotation = extrinsics_rotation
    if keypoints is not None:
        joints = out.joints
        if keypoint_joints is not None:
            joints = joints[:, list(keypoint_joints)]
        inputs.joints, inputs.camera = joints, camera
        inputs.keypoints, inputs.keypoint_confidence = keypoints, keypoint_confidence
    if silhouette is not None:
        if outline is None:
            raise ValueError("outline: expected the (P,) vertex ids the silhouette term "
                             "projects, got None with a silhouette target")
        inputs.projected_vertices = camera.project(out.vertices.index_select(1, outline))
        inputs.silhouette = silhouette
    return inputs
