"""Explicit pose inputs: axis-angle, rotation matrices or 6D, never guessed from the shape."""

from __future__ import annotations

from typing import Literal

import torch

from kornia_tpose.core.check import (
    ShapeError,
    check_choice,
    check_finite,
    check_floating,
    check_rotation,
    check_shape,
)
from kornia_tpose.geometry.rotations import (
    Rot6dLayout,
    axis_angle_to_rotmat,
    rot6d_to_rotmat,
    rotmat_to_rot6d,
)

__all__ = [
    "PoseType",
    "POSE_TYPES",
    "check_model_input",
    "identity_pose",
    "pad_betas",
    "pose_to_rotmat",
    "prepare_body_inputs",
    "smplx_pose_to_rotmat",
]

PoseType = Literal["axis_angle", "rotmat", "rot6d"]
POSE_TYPES = ("axis_angle", "rotmat", "rot6d")
_LAYOUTS = ("interleaved", "columns")
_TRAILING = {"axis_angle": [3], "rotmat": [3, 3], "rot6d": [6]}


def pose_to_rotmat(
    pose: torch.Tensor,
    pose_type: PoseType,
    num_joints: int,
    name: str = "pose",
    rot6d_layout: Rot6dLayout = "interleaved",
    *,
    dtype: torch.dtype | None = None,
) -> torch.Tensor:
    """Convert a pose of ``num_joints`` rotations to rotation matrices ``(B, J, 3, 3)``.

    Args:
        pose: ``(B, J, 3)`` axis-angle, ``(B, J, 3, 3)`` rotation matrices or
            ``(B, J, 6)`` 6D rotations, as named by ``pose_type``. A flat
            ``(B, J * 3)`` / ``(B, J * 6)`` / ``(B, J * 9)`` tensor is accepted too.
        pose_type: ``"axis_angle"``, ``"rotmat"`` or ``"rot6d"``.
        num_joints: the number of rotations ``J`` expected.
        name: the argument's name in error messages.
        rot6d_layout: the 6D layout (see :mod:`kornia_tpose.geometry.rotations`).
        dtype: the dtype of the result (``pose``'s when ``None``): a body model under
            ``torch.autocast`` converts the pose in its own dtype (see
            :mod:`kornia_tpose.core.precision`). Axis-angle and 6D poses are cast
            first and converted in ``dtype``; rotation matrices are checked in their
            own precision (a bfloat16 rotation is one only within bfloat16's
            tolerance), then cast.

    Raises:
        ValueError: on an unknown ``pose_type``, or an unknown ``rot6d_layout`` with
            ``"rot6d"`` (named ``rot6d_layout``).
        ValueCheckError: with ``pose_type="rotmat"``, on matrices that are not
            rotations (``R^T R = I`` and ``det R = 1`` within 1e-3; the message gives
            the largest deviation); with ``pose_type="rot6d"``, on 6D rotations whose two
            3-vectors are zero or parallel (see
            :func:`~kornia_tpose.geometry.rotations.rot6d_to_rotmat`); on non-finite
            values (value checks, see :mod:`kornia_tpose.core.check`).
    """
    check_choice(pose_type, POSE_TYPES, "pose_type")
    if pose_type == "rot6d":
        check_choice(rot6d_layout, _LAYOUTS, "rot6d_layout")
    check_floating(pose, name)
    trailing = _TRAILING[pose_type]
    width = {"axis_angle": 3, "rotmat": 9, "rot6d": 6}[pose_type]
    if pose.dim() == 2 and pose.shape[1] == num_joints * width:
        pose = pose.reshape(pose.shape[0], num_joints, *trailing)
    check_shape(pose, ["B", num_joints, *trailing], f"{name} (pose_type={pose_type!r})")
    if pose_type != "rotmat" and dtype is not None:
        pose = pose.to(dtype)
    if pose_type == "axis_angle":
        check_finite(pose, f"{name} (pose_type='axis_angle')")
        return axis_angle_to_rotmat(pose)
    if pose_type == "rot6d":
        check_finite(pose, f"{name} (pose_type='rot6d')")
        # refuses zero or parallel 3-vectors (a value check), naming the caller's pose
        return rot6d_to_rotmat(pose, layout=rot6d_layout, name=f"{name} (pose_type='rot6d')")
    # Value check: a zero or scaled matrix is not a rotation (skinning would shear).
    check_rotation(pose, f"{name} (pose_type='rotmat')")
    return pose if dtype is None else pose.to(dtype)


def identity_pose(
    batch: int,
    num_joints: int,
    pose_type: PoseType,
    rot6d_layout: Rot6dLayout = "interleaved",
    *,
    dtype: torch.dtype = torch.float32,
    device: torch.device | str | None = None,
) -> torch.Tensor:
    """``num_joints`` identity rotations ``(B, J, ...)`` in the representation named.

    Zeros ``(B, J, 3)`` for ``"axis_angle"``, identity matrices ``(B, J, 3, 3)`` for
    ``"rotmat"`` and ``(1, 0, 0, 1, 0, 0)`` (``"interleaved"``) or
    ``(1, 0, 0, 0, 1, 0)`` (``"columns"``) for ``"rot6d"``.

    Args:
        batch: the batch size ``B``.
        num_joints: the number of rotations ``J``.
        pose_type: ``"axis_angle"``, ``"rotmat"`` or ``"rot6d"``.
        rot6d_layout: the 6D layout, ``"interleaved"`` or ``"columns"`` (used with
            ``"rot6d"`` only).
        dtype: the floating dtype of the result.
        device: the device of the result; the default device when ``None``.

    Returns:
        A new ``(B, J, 3)``, ``(B, J, 3, 3)`` or ``(B, J, 6)`` tensor.

    Raises:
        ValueError: on an unknown ``pose_type``, or an unknown ``rot6d_layout`` with
            ``"rot6d"``.
        TypeError: when ``dtype`` is not a floating-point dtype.

    Example:
        >>> identity_pose(1, 1, "rot6d", "columns")
        tensor([[[1., 0., 0., 0., 1., 0.]]])
    """
    check_choice(pose_type, POSE_TYPES, "pose_type")
    if pose_type == "rot6d":
        check_choice(rot6d_layout, _LAYOUTS, "rot6d_layout")
    if not isinstance(dtype, torch.dtype) or not dtype.is_floating_point:
        raise TypeError(f"dtype: expected a floating-point torch.dtype, got {dtype!r}")
    eye = torch.eye(3, dtype=dtype, device=device).expand(batch, num_joints, 3, 3)
    if pose_type == "rotmat":
        return eye.clone()
    if pose_type == "rot6d":
        return rotmat_to_rot6d(eye, rot6d_layout).clone()
    return torch.zeros(batch, num_joints, 3, dtype=dtype, device=device)


def _smplx_part(
    part: torch.Tensor, name: str, count: int, pose_type: PoseType, rot6d_layout: Rot6dLayout,
    reference: torch.Tensor, cast_inputs: bool,
) -> torch.Tensor:
    """One of smplx's pose keywords as ``count`` rotation matrices ``(B, count, 3, 3)``."""
    check_model_input(part, name, reference, any_dtype=cast_inputs)
    trailing = _TRAILING[pose_type]
    if count == 1 and part.dim() == 1 + len(trailing) and list(part.shape[1:]) == trailing:
        part = part.unsqueeze(1)  # smplx's (B, 3) axis-angle or a (B, 3, 3) matrix
    return pose_to_rotmat(part, pose_type, count, name, rot6d_layout,
                          dtype=reference.dtype if cast_inputs else None)


def smplx_pose_to_rotmat(
    reference: torch.Tensor,
    *,
    global_orient: torch.Tensor | None,
    body_pose: torch.Tensor | None,
    pose_type: PoseType,
    rot6d_layout: Rot6dLayout,
    num_joints: int,
    cast_inputs: bool = False,
) -> torch.Tensor:
    """The ``global_orient`` and ``body_pose`` of smplx as one pose ``(B, J, 3, 3)``.

    Args:
        reference: a buffer of the model (its dtype and device are the inputs').
        global_orient: the root rotation: ``(B, 3)`` or ``(B, 1, 3)`` axis-angle,
            ``(B, 3, 3)``, ``(B, 1, 3, 3)`` or ``(B, 9)`` rotation matrices, ``(B, 6)``
            or ``(B, 1, 6)`` 6D, as named by ``pose_type``; the identity when ``None``
            (as in smplx).
        body_pose: the ``J - 1`` other joints: ``(B, J - 1, ...)`` per joint as
            above, or flat ``(B, (J - 1) * D)`` (smplx's ``(B, 69)`` axis-angle); the
            identity when ``None``.
        pose_type: the representation of both.
        rot6d_layout: the 6D layout for ``pose_type="rot6d"``.
        num_joints: the model's number of joints ``J``.
        cast_inputs: accept any floating dtype and cast to ``reference``'s (under
            ``torch.autocast``, see :func:`prepare_body_inputs`).

    Returns:
        ``(B, J, 3, 3)`` rotation matrices, the root first; the identity for a part
        that is ``None``.

    Raises:
        ValueError: when both ``global_orient`` and ``body_pose`` are ``None``; on an
            unknown ``rot6d_layout`` with ``"rot6d"``; when a part is on another
            device than ``reference``.
        TypeError: when a part is not floating point or (without ``cast_inputs``) not
            of ``reference``'s dtype.
        ShapeError: when a part has the wrong shape, or the two batch sizes differ.
        ValueCheckError: on non-finite values or invalid rotations (value checks, see
            :func:`pose_to_rotmat`).
    """
    if global_orient is None and body_pose is None:
        raise ValueError("pose: expected pose (all joints, the root first) or smplx's "
                         "global_orient and/or body_pose, got none of them")
    given = {
        name: _smplx_part(part, name, count, pose_type, rot6d_layout, reference, cast_inputs)
        for part, name, count in ((global_orient, "global_orient", 1),
                                  (body_pose, "body_pose", num_joints - 1))
        if part is not None
    }
    batch = next(iter(given.values())).shape[0]
    if len(given) == 2 and given["body_pose"].shape[0] != batch:
        raise ShapeError(f"body_pose: expected the batch size of global_orient ({batch}), "
                         f"got {given['body_pose'].shape[0]}")
    eye = torch.eye(3, dtype=reference.dtype, device=reference.device)
    root = given.get("global_orient", eye.expand(batch, 1, 3, 3))
    rest = given.get("body_pose", eye.expand(batch, num_joints - 1, 3, 3))
    return torch.cat([root, rest], dim=1)


def check_model_input(
    x: torch.Tensor, name: str, reference: torch.Tensor, *, any_dtype: bool = False
) -> None:
    """Raise unless ``x`` is floating point with ``reference``'s dtype and device.

    Body models take inputs in their own dtype and on their own device (no silent
    casts); ``reference`` is one of the model's buffers. ``any_dtype=True`` accepts
    any floating dtype (on the model's device): under ``torch.autocast`` the model
    casts its inputs to its own dtype (see :mod:`kornia_tpose.core.precision`).

    Args:
        x: the input tensor.
        name: the argument's name, used in the message.
        reference: a buffer of the model, whose dtype and device ``x`` must have.
        any_dtype: accept any floating dtype.

    Raises:
        TypeError: when ``x`` is not a floating-point tensor, or (without
            ``any_dtype``) not of ``reference``'s dtype.
        ValueError: when ``x`` is on another device than ``reference``.
    """
    check_floating(x, name)
    if x.dtype != reference.dtype and not any_dtype:
        raise TypeError(
            f"{name}: expected dtype {reference.dtype} (the model's; convert the model with "
            f".to(dtype) or the input), got {x.dtype}"
        )
    if x.device != reference.device:
        raise ValueError(
            f"{name}: expected a tensor on {reference.device} (the model's), got one on "
            f"{x.device}"
        )


def prepare_body_inputs(
    reference: torch.Tensor,
    *,
    pose: torch.Tensor | None,
    betas: torch.Tensor | None,
    transl: torch.Tensor | None,
    pose_type: PoseType,
    rot6d_layout: Rot6dLayout,
    num_joints: int,
    num_betas: int,
    global_orient: torch.Tensor | None = None,
    body_pose: torch.Tensor | None = None,
    cast_inputs: bool = False,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
    """Check a body model's forward inputs and bring them to one form.

    Args:
        reference: a buffer of the model (its dtype and device are the inputs').
        pose: the pose in the form named by ``pose_type`` (see :func:`pose_to_rotmat`),
            or ``None`` when ``global_orient`` / ``body_pose`` give it.
        betas: ``(B, K)`` with ``K <= num_betas``, or ``None`` for the mean shape.
        transl: ``(B, 3)`` or ``None``.
        pose_type: ``"axis_angle"``, ``"rotmat"`` or ``"rot6d"``.
        rot6d_layout: the 6D layout for ``pose_type="rot6d"``.
        num_joints: the model's number of joints ``J``.
        num_betas: the model's number of shape coefficients.
        global_orient: smplx's root rotation, instead of ``pose`` (see
            :func:`smplx_pose_to_rotmat`).
        body_pose: smplx's other joints, instead of ``pose``.
        cast_inputs: what a body model passes under ``torch.autocast`` (see
            :class:`~kornia_tpose.core.precision.own_precision`): floating inputs of
            any dtype on the model's device are accepted and cast to ``reference``'s
            dtype (checked as :func:`pose_to_rotmat` says). ``False`` (outside
            autocast): an input of another dtype is refused by name.

    Returns:
        ``rotmats (B, J, 3, 3)``, ``betas (B, K)`` (``K = num_betas`` zeros when
        ``betas`` is ``None``; not padded otherwise) and ``transl``.

    Raises:
        ValueError: on an unknown ``pose_type`` or (with ``"rot6d"``) ``rot6d_layout``;
            when ``pose`` is given with ``global_orient`` or ``body_pose``, or none of
            them is given; when an input is on another device than the model.
        TypeError: when an input is not floating point or (outside ``torch.autocast``)
            not of the model's dtype.
        ShapeError: when an input has the wrong shape (``pose`` not ``(B, J, ...)`` as
            ``pose_type`` names it, ``betas`` not ``(B, K)`` with ``K <= num_betas``,
            ``transl`` not ``(B, 3)``) or the batch sizes differ.
        ValueCheckError: on non-finite values, rotation matrices that are not
            rotations or 6D rotations whose two 3-vectors are zero or parallel (value
            checks, see :mod:`kornia_tpose.core.check`).
    """
    check_choice(pose_type, POSE_TYPES, "pose_type")
    if pose is not None:
        if global_orient is not None or body_pose is not None:
            raise ValueError("pose: give either pose (all joints) or smplx's global_orient / "
                             "body_pose, not both")
        check_model_input(pose, "pose", reference, any_dtype=cast_inputs)
        rotmats = pose_to_rotmat(pose, pose_type, num_joints, "pose", rot6d_layout,
                                 dtype=reference.dtype if cast_inputs else None)
    else:
        rotmats = smplx_pose_to_rotmat(
            reference, global_orient=global_orient, body_pose=body_pose,
            pose_type=pose_type, rot6d_layout=rot6d_layout, num_joints=num_joints,
            cast_inputs=cast_inputs)
    batch = rotmats.shape[0]
    dims = {"B": batch}
    if betas is None:
        betas = rotmats.new_zeros(batch, num_betas)
    else:
        check_model_input(betas, "betas", reference, any_dtype=cast_inputs)
        if cast_inputs:
            betas = betas.to(reference.dtype)
        check_shape(betas, ["B", "K"], "betas", dims)
        if dims["K"] > num_betas:
            raise ShapeError(
                f"betas: expected shape (B={batch}, K<={num_betas}), got {tuple(betas.shape)}"
            )
        check_finite(betas, "betas")
    if transl is not None:
        check_model_input(transl, "transl", reference, any_dtype=cast_inputs)
        if cast_inputs:
            transl = transl.to(reference.dtype)
        check_shape(transl, ["B", 3], "transl", dims)
        check_finite(transl, "transl")
    return rotmats, betas, transl


def pad_betas(betas: torch.Tensor, num_betas: int) -> torch.Tensor:
    """Zero-pad ``(B, K)`` shape coefficients to ``(B, num_betas)``.

    Args:
        betas: ``(B, K)`` shape coefficients.
        num_betas: the number of coefficients wanted.

    Returns:
        ``(B, num_betas)``: ``betas`` itself when ``K >= num_betas`` (not truncated),
        otherwise a new tensor with zeros appended.
    """
    missing = num_betas - betas.shape[1]
    if missing <= 0:
        return betas
    return torch.cat([betas, betas.new_zeros(betas.shape[0], missing)], dim=1)
