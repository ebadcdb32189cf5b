"""Full-supervision terms for labelled samples: SMPL parameters, 3D joints, vertices."""

from __future__ import annotations

import torch
from torch import nn

from kornia_tpose.body.joints import SMPL_ROOT
from kornia_tpose.core.check import (
    ValueCheckError,
    check_finite,
    check_floating,
    check_range,
    check_rotation,
    check_same_device,
    check_shape,
    check_tensor,
    value_checks_enabled,
)
from kornia_tpose.core.display import settings_repr
from kornia_tpose.losses.penalties import Penalty, apply_penalty, check_penalty
from kornia_tpose.losses.reduction import Reduction, check_reduction, reduce_loss
from kornia_tpose.metrics.mpjpe import Root, center_on_root, root_indices

__all__ = [
    "Joints3dLoss",
    "SMPLParameterLoss",
    "VertexLoss",
    "joints3d_loss",
    "smpl_parameter_loss",
    "vertex_loss",
]


def _labelled(
    mask: torch.Tensor | None, batch_size: int, like: torch.Tensor, like_name: str
) -> torch.Tensor:
    """The ``(B,)`` bool mask of labelled samples (all when ``mask`` is ``None``).

    ``mask`` must be on the device of ``like``, the argument ``like_name``.
    """
    if mask is None:
        return torch.ones(batch_size, dtype=torch.bool, device=like.device)
    check_tensor(mask, "mask")
    check_shape(mask, ["B"], "mask", {"B": batch_size})
    check_same_device({like_name: like, "mask": mask})
    if mask.dtype == torch.bool:
        return mask
    if mask.is_complex():
        raise TypeError(f"mask: expected a bool (or 0/1) tensor, got {mask.dtype}")
    if value_checks_enabled():
        bad = (mask != 0) & (mask != 1)  # NaN included
        if bool(bad.any()):
            first = int(bad.nonzero()[0, 0])
            raise ValueCheckError(
                f"mask: expected bool or 0/1 values (labelled or not), got {int(bad.sum())} "
                f"other value(s) (the first, {mask[first].item()}, at index {first})"
            )
    return mask != 0


def _masked_mean(
    pred: torch.Tensor,
    target: torch.Tensor,
    labelled: torch.Tensor,
    penalty: Penalty,
    eps: float,
    weight: torch.Tensor | None = None,
    reduction: Reduction = "mean",
) -> torch.Tensor:
    """Mean penalty over the elements of the labelled samples (0 when there is none).

    Unlabelled samples never enter the computation: their target is replaced by the
    detached prediction (a zero residual), so that whatever stands in their target
    (zeros, NaN) has no effect on the value or the gradient. ``weight`` (broadcast to
    the residual) weighs the elements, e.g. per-joint confidences. ``reduction="none"``:
    ``(B,)``, each sample's own weighted mean (0 for an unlabelled one).
    """
    shape = (-1,) + (1,) * (pred.dim() - 1)
    keep = labelled.reshape(shape)
    if weight is not None:
        keep = keep & (weight > 0)
    # Selected, not multiplied: a NaN where keep is False reaches neither the value
    # nor the gradient.
    residual = apply_penalty(torch.where(keep, pred - target, 0.0), penalty, eps)
    weights = keep.to(pred.dtype).expand_as(residual)
    if weight is not None:
        weights = weights * torch.where(keep, weight, 0.0).expand_as(residual)
    return reduce_loss(weights * residual, reduction, weight=weights)


def smpl_parameter_loss(
    pred_rotmats: torch.Tensor,
    gt_rotmats: torch.Tensor,
    pred_betas: torch.Tensor,
    gt_betas: torch.Tensor,
    mask: torch.Tensor | None = None,
    *,
    betas_weight: float = 1.0,
    penalty: Penalty = "l2",
    eps: float = 1e-3,
    reduction: Reduction = "mean",
) -> torch.Tensor:
    """SMPL parameter loss on rotation matrices and betas, over labelled samples only.

    ``L = mean rho(R_pred - R_gt) + betas_weight * mean rho(beta_pred - beta_gt)``,
    each mean running over the elements (``J * 9`` and ``K``) of the labelled samples.
    Ground-truth poses in another representation convert with
    :func:`kornia_tpose.body.pose.pose_to_rotmat`.

    With ``reduction="none"`` the result is ``(B,)``: each sample's loss alone,
    ``L_b = mean_b rho(R_pred - R_gt) + betas_weight * mean_b rho(beta_pred - beta_gt)``
    over its own ``J * 9`` and ``K`` elements (its value as a batch of one; ``0`` for
    an unlabelled sample). Every labelled sample has as many elements, so the mean is
    the plain mean of ``L_b`` over the labelled samples.

    Args:
        pred_rotmats: ``(B, J, 3, 3)`` predicted rotations (the root included or not,
            as long as ``gt_rotmats`` matches).
        gt_rotmats: ``(B, J, 3, 3)`` ground-truth rotations.
        pred_betas: ``(B, K)`` predicted betas.
        gt_betas: ``(B, K)`` ground-truth betas.
        mask: ``(B,)`` bool (or 0/1) labelled samples; ``None`` means all. Unlabelled
            samples contribute nothing (their targets may hold anything); no labelled
            sample gives ``0`` with a zero gradient.
        betas_weight: the weight of the betas term.
        penalty: ``"l2"`` (squared, default), ``"l1"`` or ``"charbonnier"``.
        eps: the Charbonnier width.
        reduction: ``"mean"`` (the scalar above) or ``"none"``: ``(B,)`` per sample.

    Returns:
        A scalar tensor, or ``(B,)`` with ``reduction="none"``.

    Raises:
        ValueError: on a ``reduction`` or ``penalty`` not listed above, an ``eps`` that
            is not finite and > 0 with ``"charbonnier"``, or ``gt_rotmats``,
            ``pred_betas``, ``gt_betas`` or ``mask`` on another device than
            ``pred_rotmats``.
        TypeError: when ``pred_rotmats`` is not a floating-point tensor, the other
            tensors not of its dtype, or on
            a ``mask`` that is not a tensor or is complex.
        ShapeError: when the rotations are not ``(B, J, 3, 3)``, the betas not
            ``(B, K)`` or ``mask`` not ``(B,)``, with the same ``B``, ``J`` and ``K``.
        ValueCheckError: on NaN or infinite values in a labelled sample, ground-truth
            matrices of a labelled sample that are not rotations (a zero matrix), or a
            ``mask`` holding values other than 0 and 1 (value checks, see
            :mod:`kornia_tpose.core.check`).

    Example:
        >>> import torch
        >>> rot = torch.eye(3).repeat(2, 24, 1, 1)
        >>> gt_betas = torch.tensor([[1.0] * 10, [float("nan")] * 10])  # sample 1 unlabelled
        >>> smpl_parameter_loss(rot, rot, torch.zeros(2, 10), gt_betas, torch.tensor([1, 0]))
        tensor(1.)
        >>> smpl_parameter_loss(rot, rot, torch.zeros(2, 10), gt_betas, torch.tensor([1, 0]),
        ...                     reduction="none")
        tensor([1., 0.])
    """
    check_reduction(reduction)
    check_floating(pred_rotmats, "pred_rotmats")
    dims = check_shape(pred_rotmats, ["B", "J", 3, 3], "pred_rotmats")
    check_floating(gt_rotmats, "gt_rotmats", pred_rotmats.dtype)
    check_shape(gt_rotmats, ["B", "J", 3, 3], "gt_rotmats", dims)
    check_floating(pred_betas, "pred_betas", pred_rotmats.dtype)
    check_shape(pred_betas, ["B", "K"], "pred_betas", dims)
    check_floating(gt_betas, "gt_betas", pred_rotmats.dtype)
    check_shape(gt_betas, ["B", "K"], "gt_betas", dims)
    check_same_device({"pred_rotmats": pred_rotmats, "gt_rotmats": gt_rotmats,
                       "pred_betas": pred_betas, "gt_betas": gt_betas})
    labelled = _labelled(mask, dims["B"], pred_rotmats, "pred_rotmats")
    # Value checks on the labelled samples only (the others' targets may hold anything).
    what, rows = "on the labelled samples (mask)", labelled[:, None, None, None]
    for name, value in (("pred_rotmats", pred_rotmats), ("gt_rotmats", gt_rotmats)):
        check_finite(value, name, rows, what)
    for name, value in (("pred_betas", pred_betas), ("gt_betas", gt_betas)):
        check_finite(value, name, labelled[:, None], what)
    if value_checks_enabled():  # a zero matrix is no rotation label
        eye = torch.eye(3, dtype=gt_rotmats.dtype, device=gt_rotmats.device)
        check_rotation(torch.where(rows, gt_rotmats.detach(), eye), "gt_rotmats")
    pose = _masked_mean(pred_rotmats, gt_rotmats, labelled, penalty, eps, reduction=reduction)
    betas = _masked_mean(pred_betas, gt_betas, labelled, penalty, eps, reduction=reduction)
    return pose + betas_weight * betas


def joints3d_loss(
    pred_joints: torch.Tensor,
    gt_joints: torch.Tensor,
    mask: torch.Tensor | None = None,
    confidence: torch.Tensor | None = None,
    *,
    root: Root = SMPL_ROOT,
    penalty: Penalty = "l1",
    eps: float = 1e-3,
    reduction: Reduction = "mean",
) -> torch.Tensor:
    """3D joint loss after pelvis alignment, over labelled samples only.

    Both joint sets are centred on their own root (:func:`kornia_tpose.metrics.center_on_root`).
    The default ``0`` is the pelvis of the SMPL-24 order, the joints the body models
    return and the training compares (it is also the Human3.6M-17 pelvis), and the
    root the training's validation MPJPE uses (``TexturePoseConfig.joints_root``);
    pass ``(2, 3)`` (:data:`~kornia_tpose.body.joints.LSP14_ROOT`, the mid-hip of
    the LSP-14 order, SPIN's) for LSP-14 joints, ``None`` for no alignment),
    then ``L = sum c_bj rho(X_pred - X_gt)_bjd / (3 sum c_bj)`` over the labelled
    samples ``b``, joints ``j`` and coordinates ``d``, with per-joint confidences
    ``c`` (1 when not given; 0 marks a missing joint).

    With ``reduction="none"`` the result is ``(B,)``: each sample's loss alone,
    ``L_b = sum c_bj rho(.)_bjd / (3 sum_j c_bj)`` (its value as a batch of one; ``0``
    for an unlabelled sample or one without confidence). The mean is their weighted
    mean ``sum_b W_b L_b / sum_b W_b`` with ``W_b = sum_j c_bj`` over the labelled
    samples (``W_b = 0`` for the others).

    Args:
        pred_joints: ``(B, J, 3)`` predicted joints (metres).
        gt_joints: ``(B, J, 3)`` ground truth, or ``(B, J, 4)`` with the confidence as
            the last column (SPIN style; then ``confidence`` must be ``None``).
        mask: ``(B,)`` labelled samples, ``None`` for all.
        confidence: ``(B, J)`` per-joint confidences, or ``None``.
        root: the root joint(s) to centre on (see above).
        penalty: ``"l1"`` (default), ``"l2"`` (squared) or ``"charbonnier"``.
        eps: the Charbonnier width (metres).
        reduction: ``"mean"`` (the scalar above) or ``"none"``: ``(B,)`` per sample.

    Returns:
        A scalar tensor, or ``(B,)`` with ``reduction="none"``.

    Raises:
        ValueError: on a ``reduction`` or ``penalty`` not listed above, an ``eps`` that
            is not finite and > 0 with ``"charbonnier"``, a ``confidence`` given with
            ``(B, J, 4)`` ground truth, a ``root`` that is not a joint index, a
            non-empty sequence of them or ``None``, or out of range, or ``gt_joints``,
            ``mask`` or ``confidence`` on another device than ``pred_joints``.
        TypeError: when ``pred_joints`` is not a floating-point tensor, ``gt_joints``
            or ``confidence`` not of its dtype, or on
            a ``mask`` that is not a tensor or is complex.
        ShapeError: when ``pred_joints`` is not ``(B, J, 3)``, ``gt_joints`` not
            ``(B, J, 3)`` or ``(B, J, 4)``, ``confidence`` not ``(B, J)`` or ``mask``
            not ``(B,)``.
        ValueCheckError: on negative or non-finite confidences, NaN or infinite joints
            that count (labelled, confidence > 0, or a root joint), or a ``mask``
            holding values other than 0 and 1 (value checks, see
            :mod:`kornia_tpose.core.check`).

    Example:
        >>> import torch
        >>> gt = torch.zeros(1, 4, 3)
        >>> pred = gt.clone()
        >>> pred[0, 0, 0] = 0.3  # one coordinate of one joint off by 0.3
        >>> joints3d_loss(pred, gt, root=None)
        tensor(0.0250)
    """
    check_reduction(reduction)
    check_floating(pred_joints, "pred_joints")
    dims = check_shape(pred_joints, ["B", "J", 3], "pred_joints")
    check_floating(gt_joints, "gt_joints", pred_joints.dtype)
    if gt_joints.dim() == 3 and gt_joints.shape[-1] == 4:
        if confidence is not None:
            raise ValueError(
                "confidence: gt_joints of shape (B, J, 4) already hold the confidence in "
                "their last column; pass confidence=None or gt_joints of shape (B, J, 3)"
            )
        check_shape(gt_joints, ["B", "J", 4], "gt_joints", dims)
        gt_joints, confidence = gt_joints[..., :3], gt_joints[..., 3]
    check_shape(gt_joints, ["B", "J", 3], "gt_joints (or (B, J, 4) with confidence)", dims)
    if confidence is not None:
        check_floating(confidence, "confidence", pred_joints.dtype)
        check_shape(confidence, ["B", "J"], "confidence", dims)
        confidence = confidence.detach()[..., None]
    check_same_device({"pred_joints": pred_joints, "gt_joints": gt_joints,
                       "confidence": confidence})
    labelled = _labelled(mask, dims["B"], pred_joints, "pred_joints")
    if confidence is not None:
        check_range(confidence, "confidence", 0.0, None)
    # Value checks on what enters the loss: the joints of labelled samples with a
    # positive confidence, and their root joints (the centring reads them).
    used = labelled[:, None].expand(-1, dims["J"])
    if confidence is not None:
        used = used & (confidence[..., 0] > 0)
    index = root_indices(root)
    if index is not None:
        if all(-dims["J"] <= r < dims["J"] for r in index):
            used = used.clone()
            used[:, index] |= labelled[:, None]
    what = "on the labelled joints (mask, confidence > 0, root)"
    check_finite(pred_joints, "pred_joints", used[..., None], what)
    check_finite(gt_joints, "gt_joints", used[..., None], what)
    pred = center_on_root(pred_joints, root)
    gt = center_on_root(gt_joints, root)
    return _masked_mean(pred, gt, labelled, penalty, eps, confidence, reduction)


def vertex_loss(
    pred_vertices: torch.Tensor,
    gt_vertices: torch.Tensor,
    mask: torch.Tensor | None = None,
    *,
    penalty: Penalty = "l1",
    eps: float = 1e-3,
    reduction: Reduction = "mean",
) -> torch.Tensor:
    """Per-vertex loss ``mean rho(V_pred - V_gt)`` over labelled samples only.

    The mean runs over the labelled samples, the vertices and the coordinates; no
    labelled sample gives ``0`` with a zero gradient. No alignment is applied: pass
    both meshes in the same frame (e.g. canonical vertices, or both root-centred).

    With ``reduction="none"`` the result is ``(B,)``: each sample's mean over its
    ``N * 3`` elements (its value as a batch of one; ``0`` for an unlabelled sample).
    Every labelled sample has as many elements, so the mean is the plain mean of these
    values over the labelled samples.

    Args:
        pred_vertices: ``(B, N, 3)`` predicted vertices (metres).
        gt_vertices: ``(B, N, 3)`` ground-truth vertices.
        mask: ``(B,)`` bool (or 0/1) labelled samples, ``None`` for all.
        penalty: ``"l1"`` (default), ``"l2"`` (squared) or ``"charbonnier"``.
        eps: the Charbonnier width (metres).
        reduction: ``"mean"`` (the scalar above) or ``"none"``: ``(B,)`` per sample.

    Returns:
        A scalar tensor, or ``(B,)`` with ``reduction="none"``.

    Raises:
        ValueError: on a ``reduction`` or ``penalty`` not listed above, an ``eps`` that
            is not finite and > 0 with ``"charbonnier"``, or tensors on different
            devices.
        TypeError: when ``pred_vertices`` is not a floating-point tensor,
            ``gt_vertices`` not of its dtype, or on
            a ``mask`` that is not a tensor or is complex.
        ShapeError: when the vertices are not both ``(B, N, 3)`` or ``mask`` is not
            ``(B,)``.
        ValueCheckError: on NaN or infinite vertices in a labelled sample, or a ``mask``
            holding values other than 0 and 1 (value checks).

    Example:
        >>> import torch
        >>> labelled = torch.tensor([True, False])
        >>> vertex_loss(torch.zeros(2, 5, 3), torch.full((2, 5, 3), 0.1), labelled)
        tensor(0.1000)
        >>> vertex_loss(torch.zeros(2, 5, 3), torch.full((2, 5, 3), 0.1), labelled,
        ...             reduction="none")
        tensor([0.1000, 0.0000])
    """
    check_reduction(reduction)
    check_floating(pred_vertices, "pred_vertices")
    dims = check_shape(pred_vertices, ["B", "N", 3], "pred_vertices")
    check_floating(gt_vertices, "gt_vertices", pred_vertices.dtype)
    check_shape(gt_vertices, ["B", "N", 3], "gt_vertices", dims)
    check_same_device({"pred_vertices": pred_vertices, "gt_vertices": gt_vertices})
    labelled = _labelled(mask, dims["B"], pred_vertices, "pred_vertices")
    what = "on the labelled samples (mask)"
    check_finite(pred_vertices, "pred_vertices", labelled[:, None, None], what)
    check_finite(gt_vertices, "gt_vertices", labelled[:, None, None], what)
    return _masked_mean(pred_vertices, gt_vertices, labelled, penalty, eps, reduction=reduction)


class SMPLParameterLoss(nn.Module):
    """Module form of :func:`smpl_parameter_loss`; stores only its options.

    Args:
        betas_weight: the weight of the betas term.
        penalty: ``"l2"`` (squared, default), ``"l1"`` or ``"charbonnier"``.
        eps: the Charbonnier width.
        reduction: ``"mean"`` (default) or ``"none"``.

    Raises:
        ValueError: when ``penalty`` or ``reduction`` is not one of these, or ``eps``
            is not finite and > 0 with ``"charbonnier"``.
    """

    def __init__(
        self, *, betas_weight: float = 1.0, penalty: Penalty = "l2", eps: float = 1e-3,
        reduction: Reduction = "mean",
    ) -> None:
        super().__init__()
        check_penalty(penalty, eps)
        check_reduction(reduction)
        self.betas_weight = betas_weight
        self.penalty = penalty
        self.eps = eps
        self.reduction = reduction

    def extra_repr(self) -> str:
        """The settings shown by ``print(module)``."""
        return settings_repr(betas_weight=self.betas_weight, penalty=self.penalty, eps=self.eps,
                             reduction=self.reduction)

    def forward(
        self,
        pred_rotmats: torch.Tensor,
        gt_rotmats: torch.Tensor,
        pred_betas: torch.Tensor,
        gt_betas: torch.Tensor,
        mask: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """See :func:`smpl_parameter_loss`.

        Args:
            pred_rotmats: ``(B, J, 3, 3)`` predicted rotations.
            gt_rotmats: ``(B, J, 3, 3)`` ground-truth rotations.
            pred_betas: ``(B, K)`` predicted betas.
            gt_betas: ``(B, K)`` ground-truth betas.
            mask: ``(B,)`` bool (or 0/1) labelled samples; ``None`` means all.

        Raises:
            ValueError: on ``gt_rotmats``, ``pred_betas``, ``gt_betas`` or ``mask`` on
                another device than ``pred_rotmats``.
            TypeError: when ``pred_rotmats`` is not a floating-point tensor, the other
                tensors not of its dtype, or on
                a ``mask`` that is not a tensor or is complex.
            ShapeError: on shapes other than the above (with one ``B``, ``J``, ``K``).
            ValueCheckError: on NaN or infinite values in a labelled sample, labelled
                ground-truth matrices that are not rotations, or a ``mask`` holding
                values other than 0 and 1 (value checks).
        """
        return smpl_parameter_loss(
            pred_rotmats,
            gt_rotmats,
            pred_betas,
            gt_betas,
            mask,
            betas_weight=self.betas_weight,
            penalty=self.penalty,
            eps=self.eps,
            reduction=self.reduction,
        )


class Joints3dLoss(nn.Module):
    """Module form of :func:`joints3d_loss`; stores only its options.

    Args:
        root: the root joint(s) to centre on (see :func:`joints3d_loss`).
        penalty: ``"l1"`` (default), ``"l2"`` (squared) or ``"charbonnier"``.
        eps: the Charbonnier width (metres).
        reduction: ``"mean"`` (default) or ``"none"``.

    Raises:
        ValueError: when ``root`` is not a joint index, a non-empty sequence of them
            or ``None`` (its range is checked when the joints arrive), ``penalty`` or
            ``reduction`` is not one of these, or ``eps`` is not finite and > 0 with
            ``"charbonnier"``.
    """

    def __init__(self, *, root: Root = SMPL_ROOT, penalty: Penalty = "l1", eps: float = 1e-3,
                 reduction: Reduction = "mean"):
        super().__init__()
        root_indices(root)  # its type now; its range when the joints arrive
        check_penalty(penalty, eps)
        check_reduction(reduction)
        self.root = root
        self.penalty = penalty
        self.eps = eps
        self.reduction = reduction

    def extra_repr(self) -> str:
        """The settings shown by ``print(module)``."""
        return settings_repr(root=self.root, penalty=self.penalty, eps=self.eps,
                             reduction=self.reduction)

    def forward(
        self,
        pred_joints: torch.Tensor,
        gt_joints: torch.Tensor,
        mask: torch.Tensor | None = None,
        confidence: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """See :func:`joints3d_loss`.

        Args:
            pred_joints: ``(B, J, 3)`` predicted joints (metres).
            gt_joints: ``(B, J, 3)`` ground truth, or ``(B, J, 4)`` with the
                confidence as the last column.
            mask: ``(B,)`` labelled samples, ``None`` for all.
            confidence: ``(B, J)`` per-joint confidences, or ``None``.

        Raises:
            ValueError: on a ``confidence`` given with ``(B, J, 4)`` ground truth, a
                ``root`` out of range of the joints, or ``gt_joints``, ``mask`` or
                ``confidence`` on another device than ``pred_joints``.
            TypeError: when ``pred_joints`` is not a floating-point tensor,
                ``gt_joints`` or ``confidence`` not of its dtype, or on
                a ``mask`` that is not a tensor or is complex.
            ShapeError: on shapes other than the above.
            ValueCheckError: on negative or non-finite confidences, NaN or infinite
                joints that count, or a ``mask`` holding values other than 0 and 1
                (value checks).
        """
        return joints3d_loss(
            pred_joints,
            gt_joints,
            mask,
            confidence,
            root=self.root,
            penalty=self.penalty,
            eps=self.eps,
            reduction=self.reduction,
        )


class VertexLoss(nn.Module):
    """Module form of :func:`vertex_loss`; stores only its options.

    Args:
        penalty: ``"l1"`` (default), ``"l2"`` (squared) or ``"charbonnier"``.
        eps: the Charbonnier width (metres).
        reduction: ``"mean"`` (default) or ``"none"``.

    Raises:
        ValueError: when ``penalty`` or ``reduction`` is not one of these, or ``eps``
            is not finite and > 0 with ``"charbonnier"``.
    """

    def __init__(self, *, penalty: Penalty = "l1", eps: float = 1e-3,
                 reduction: Reduction = "mean") -> None:
        super().__init__()
        check_penalty(penalty, eps)
        check_reduction(reduction)
        self.penalty = penalty
        self.eps = eps
        self.reduction = reduction

    def extra_repr(self) -> str:
        """The settings shown by ``print(module)``."""
        return settings_repr(penalty=self.penalty, eps=self.eps, reduction=self.reduction)

    def forward(
        self,
        pred_vertices: torch.Tensor,
        gt_vertices: torch.Tensor,
        mask: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """See :func:`vertex_loss`.

        Args:
            pred_vertices: ``(B, N, 3)`` predicted vertices (metres).
            gt_vertices: ``(B, N, 3)`` ground-truth vertices.
            mask: ``(B,)`` bool (or 0/1) labelled samples, ``None`` for all.

        Raises:
            ValueError: on tensors on different devices.
            TypeError: when ``pred_vertices`` is not a floating-point tensor,
                ``gt_vertices`` not of its dtype, or on a ``mask`` that is not a
                tensor or is complex.
            ShapeError: when the vertices are not both ``(B, N, 3)`` or ``mask`` is
                not ``(B,)``.
            ValueCheckError: on NaN or infinite vertices in a labelled sample, or a
                ``mask`` holding values other than 0 and 1 (value checks).
        """
        return vertex_loss(
            pred_vertices, gt_vertices, mask, penalty=self.penalty, eps=self.eps,
            reduction=self.reduction,
        )
