"""Mean per-joint position errors: MPJPE, PA-MPJPE and N-MPJPE, in millimetres."""

from __future__ import annotations

import operator
from collections.abc import Iterable, Sequence
from typing import Any, Literal

import numpy as np
import torch

from kornia_tpose.core.check import (
    ShapeError,
    check_choice,
    check_finite,
    check_floating,
    check_range,
    check_same_device,
    check_shape,
    check_tensor,
)
from kornia_tpose.core.display import settings_repr
from kornia_tpose.metrics.procrustes import _centroid, _unit_scale, procrustes_align, scale_align
from kornia_tpose.metrics.state import ExactStateMetric

__all__ = [
    "JointError",
    "MPJPE",
    "NMPJPE",
    "PAMPJPE",
    "center_on_root",
    "mpjpe",
    "n_mpjpe",
    "pa_mpjpe",
    "root_indices",
]

Root = int | Sequence[int] | None
Reduction = Literal["mean", "none"]
Alignment = Literal["none", "procrustes", "scale"]

#: How the metric classes name their state in device errors.
_STATE = "the metric's state (move the metric with metric.to(device))"


def _index(value: object) -> int | None:
    """``value`` as an ``int`` when it is an integer index, else ``None``.

    An ``int``, a numpy integer or a one-element integer array or tensor; never a bool
    (``True`` would be taken as a mask, or as joint 1).
    """
    if isinstance(value, (bool, np.bool_)):
        return None
    if isinstance(value, torch.Tensor) and value.dtype == torch.bool:
        return None
    if isinstance(value, np.ndarray) and value.dtype == np.bool_:
        return None
    try:
        return operator.index(value)
    except TypeError:
        return None


def _indices(value: object) -> list[int] | None:
    """The indices of a collection of integer indices (list, tuple, 1-D array), or ``None``."""
    if isinstance(value, (str, bytes)) or not isinstance(value, Iterable):
        return None
    try:
        index = [_index(v) for v in value]
    except TypeError:  # a 0-d array or tensor is not iterable after all
        return None
    return None if any(i is None for i in index) else index


def root_indices(root: object) -> list[int] | None:
    """Check the type of ``root`` (see :func:`center_on_root`); its indices, ``None`` for none.

    For the layers that take a ``root`` argument (the metrics, the 3D-joint loss): the
    indices can only be range-checked against the joints (:func:`center_on_root`).

    Args:
        root: a joint index (an ``int`` or numpy integer, not a bool), a non-empty
            sequence of them, or ``None``.

    Returns:
        The indices as a list of ``int``, or ``None`` for ``root=None``.

    Raises:
        ValueError: naming ``root`` when it is not a joint index, a non-empty
            sequence of them or ``None``.

    Example:
        >>> root_indices(0), root_indices((2, 3)), root_indices(None)
        ([0], [2, 3], None)
    """
    if root is None:
        return None
    single = _index(root)
    if single is not None:
        return [single]
    index = _indices(root)
    if not index:  # not integers, or empty
        raise ValueError(
            f"root: expected a joint index (an int, not a bool), a non-empty sequence of "
            f"joint indices or None, got {root!r}"
        )
    return index


def _joint_indices(joints: object) -> list[int] | None:
    """Check the type of a ``joints`` subset; its indices (not range-checked), or ``None``."""
    if joints is None:
        return None
    index = _indices(joints)
    if index is None:
        raise TypeError(f"joints: expected a sequence of int joint indices (not bools), got "
                        f"{joints!r}")
    if not index:
        raise ValueError("joints: expected a non-empty joint subset (or None for all), "
                         "got []")
    return index


def center_on_root(points: torch.Tensor, root: Root) -> torch.Tensor:
    """Subtract the root joint (or the mean of several joints) from every joint.

    Convention:
        ``root`` is a joint index (``0``, the pelvis of the Human3.6M-17 order), a
        sequence of indices whose mean is the root (``(2, 3)``, the hips of the
        LSP-14 order: the mid-hip pelvis of HMR's evaluation; SPIN's evaluation
        centres the Human3.6M-17 joints on ``0`` before taking the 14), or ``None``
        (no centring). An index is an ``int`` or a numpy integer (not a bool, which
        would be taken as a mask), in ``[-J, J)``.

    Args:
        points: ``(B, J, 3)`` joints.
        root: see above.

    Returns:
        ``(B, J, 3)`` joints relative to the root.

    Raises:
        ValueError: when ``root`` is of another type (a bool, a float, a string, an
            empty sequence, ...) or an index is out of range.

    Example:
        >>> import torch
        >>> center_on_root(torch.tensor([[[1.0, 0, 0], [3.0, 0, 0]]]), (0, 1))
        tensor([[[-1.,  0.,  0.],
                 [ 1.,  0.,  0.]]])
    """
    return _center(points, root_indices(root), root)


def _center(points: torch.Tensor, index: list[int] | None, root: object) -> torch.Tensor:
    """:func:`center_on_root` with the indices of ``root`` already read."""
    if index is None:
        return points
    joints = points.shape[-2]
    if any(not -joints <= r < joints for r in index):
        raise ValueError(f"root: expected joint indices in [0, {joints}), got {root!r}")
    return points - _centroid(points[..., index, :])  # exact where the root joints coincide


def _check_confidence(confidence: object, pred: torch.Tensor, dims: dict[str, int]) -> None:
    """Check ``confidence`` but for its values: ``(B, J)``, real, on ``pred``'s device."""
    check_tensor(confidence, "confidence")
    if confidence.is_complex():
        raise TypeError(f"confidence: expected a real tensor (floating-point, integer or "
                        f"bool), got {confidence.dtype}")
    check_shape(confidence, ["B", "J"], "confidence", dict(dims))
    check_same_device({"pred": pred, "confidence": confidence})


def _prepare(
    pred: torch.Tensor,
    target: torch.Tensor,
    root: Root,
    joints: Sequence[int] | None,
    confidence: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
    """The checked, centred joints of the subset, and the ``(B, K)`` mask of the scored ones.

    The mask is ``None`` without ``confidence``.
    """
    check_floating(pred, "pred")
    dims = check_shape(pred, ["B", "J", 3], "pred")
    check_floating(target, "target", pred.dtype)
    check_shape(target, ["B", "J", 3], "target", dims)
    check_same_device({"pred": pred, "target": target})
    if confidence is not None:
        _check_confidence(confidence, pred, dims)
    if dims["J"] == 0:
        raise ShapeError(f"pred: expected at least one joint (J >= 1), got shape "
                         f"{tuple(pred.shape)}")
    root_index = root_indices(root)  # the type now, the range in center_on_root
    index_list = _joint_indices(joints)
    if index_list is not None and any(not -dims["J"] <= j < dims["J"] for j in index_list):
        raise ValueError(f"joints: expected joint indices in [0, {dims['J']}), got "
                         f"{index_list}")
    check_finite(pred, "pred")  # value checks: see kornia_tpose.core.check
    if confidence is None:
        check_finite(target, "target")
        mask = None
    else:
        check_finite(confidence, "confidence")
        check_range(confidence, "confidence", low=0.0)
        mask = confidence > 0
        check_finite(target, "target", where=mask[..., None],
                     what="where the confidence is positive")
    pred = _center(pred, root_index, root)
    target = _center(target, root_index, root)
    if index_list is not None:
        index = torch.as_tensor(index_list, dtype=torch.long, device=pred.device)
        pred, target = pred[:, index], target[:, index]
    if mask is not None:
        subset = mask if index_list is None else mask[:, index]
        if root_index is not None:  # a scored sample must have its root (all of them)
            lacking = subset.any(1) & ~mask[:, root_index].all(1)
            if bool(lacking.any()):
                samples = torch.nonzero(lacking).flatten().tolist()
                raise ValueError(
                    f"confidence: samples {samples[:5]} have confidence 0 at the root "
                    f"joint(s) {root!r}, which both sets are centred on; give such a "
                    "sample confidence 0 at every joint (it is then not scored), or use "
                    "root=None")
        mask = subset
    return pred, target, mask


def _aligned_errors(pred: torch.Tensor, target: torch.Tensor, alignment: Alignment
                    ) -> torch.Tensor:
    """The ``(B,)`` per-sample errors (mm) of prepared joints."""
    if alignment == "procrustes":
        pred = procrustes_align(pred, target).aligned
    elif alignment == "scale":
        pred = scale_align(pred, target)
    # Per sample, on both sets divided by a power of two (exact; see _unit_scale), so
    # that the squares of very large or very small differences neither overflow nor
    # underflow; multiplied back after.
    unit = torch.maximum(_unit_scale(pred), _unit_scale(target))
    pred, target = pred / unit, target / unit
    per_sample = 1000.0 * torch.linalg.vector_norm(pred - target, dim=-1).mean(dim=-1)
    return per_sample * unit[:, 0, 0]


def _masked_errors(pred: torch.Tensor, target: torch.Tensor, alignment: Alignment,
                   mask: torch.Tensor) -> torch.Tensor:
    """The ``(B,)`` per-sample errors (mm) on each sample's ``(B, K)`` scored joints.

    NaN for a sample without a scored joint. The samples that share a pattern of
    scored joints are scored together, on those joints only (the alignment too);
    where every joint is scored, the computation is the unmasked one, bit for bit.
    """
    if bool(mask.all()):
        return _aligned_errors(pred, target, alignment)
    result = torch.full(pred.shape[:1], torch.nan, dtype=pred.dtype, device=pred.device)
    scored = mask.any(1)
    if not bool(scored.any()):
        return result
    rows = torch.nonzero(scored).flatten()
    patterns, group = torch.unique(mask[rows], dim=0, return_inverse=True)
    orders, values = [], []
    for number, pattern in enumerate(patterns):
        members = rows[group == number]
        columns = torch.nonzero(pattern).flatten()
        values.append(_aligned_errors(pred[members][:, columns], target[members][:, columns],
                                      alignment))
        orders.append(members)
    return result.index_put((torch.cat(orders),), torch.cat(values))


def _joint_errors(
    pred: torch.Tensor,
    target: torch.Tensor,
    alignment: Alignment,
    root: Root,
    joints: Sequence[int] | None,
    confidence: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor | None]:
    """The ``(B,)`` per-sample errors and the ``(B,)`` mask of the scored samples (or ``None``)."""
    pred, target, mask = _prepare(pred, target, root, joints, confidence)
    if mask is None:
        return _aligned_errors(pred, target, alignment), None
    return _masked_errors(pred, target, alignment, mask), mask.any(1)


def _joint_error(
    pred: torch.Tensor,
    target: torch.Tensor,
    alignment: Alignment,
    root: Root,
    joints: Sequence[int] | None,
    reduction: Reduction,
    confidence: torch.Tensor | None = None,
) -> torch.Tensor:
    check_choice(reduction, ("mean", "none"), "reduction")
    if reduction == "mean" and isinstance(pred, torch.Tensor) and pred.ndim == 3 \
            and pred.shape[0] == 0:
        raise ShapeError(
            f"pred: expected at least one sample (B >= 1) for reduction='mean' (the mean "
            f"of an empty batch is undefined), got shape {tuple(pred.shape)}"
        )
    per_sample, scored = _joint_errors(pred, target, alignment, root, joints, confidence)
    if reduction == "none":
        return per_sample
    if scored is None:
        return per_sample.mean()
    if not bool(scored.any()):
        raise ValueError(
            "confidence: expected at least one sample with a scored joint (confidence > 0 "
            "among the joints evaluated) for reduction='mean' (the mean of no sample is "
            "undefined), got none; reduction='none' gives NaN for such samples"
        )
    return per_sample[scored].mean()


def mpjpe(
    pred: torch.Tensor,
    target: torch.Tensor,
    *,
    root: Root = None,
    joints: Sequence[int] | None = None,
    reduction: Reduction = "mean",
    confidence: torch.Tensor | None = None,
) -> torch.Tensor:
    """Mean per-joint position error, in millimetres.

    ``1000 * mean_j ||pred_j - target_j||`` per sample (inputs in metres), after
    centring both on their ``root`` (see :func:`center_on_root`) and then keeping the
    ``joints`` subset. The paper's evaluation on the 14 LSP joints of 17 Human3.6M
    joints is the one-liner
    ``pa_mpjpe(pred, gt, joints=kornia_tpose.body.joints.H36M_TO_LSP14)`` (or
    ``mpjpe(pred, gt, root=0, joints=H36M_TO_LSP14)``, centred on the H36M pelvis).

    With ``confidence`` (per-joint labels, as SPIN's ``S``), each sample is scored on
    its own joints: the mean over those of the ``joints`` subset whose confidence is
    ``> 0``, after centring on the root as without it (the root joints must then be
    scored: a sample with a scored joint and confidence 0 at a root joint is an error);
    a sample with no scored joint is not scored (not counted in the mean). The
    values of ``target`` at the joints not scored are ignored (they may be NaN).
    ``confidence`` of ones gives the result without it, bit for bit.

    Args:
        pred: ``(B, J, 3)`` predicted joints, metres.
        target: ``(B, J, 3)`` ground-truth joints, metres.
        root: the root joint(s) to centre on, or ``None``: an ``int`` (a numpy
            integer too, not a bool) or a non-empty sequence of them (see
            :func:`center_on_root`).
        joints: the joint subset to evaluate (a sequence of ``int`` indices, not
            bools), or ``None`` for all.
        reduction: ``"mean"`` over the batch (the scored samples with
            ``confidence``), or ``"none"`` for ``(B,)`` (NaN for a sample that is not
            scored).
        confidence: optional ``(B, J)`` per-joint confidences (any real dtype, bool
            too; finite, ``>= 0``; SPIN's last column of ``S``): a joint is scored
            where its confidence is ``> 0``, the values are not used as weights. See
            :ref:`joint-confidence`.

    Raises:
        ShapeError: on ``pred`` that is not ``(B, J, 3)``, ``target`` not of its
            shape, ``confidence`` not ``(B, J)``, an empty batch with
            ``reduction="mean"`` (``"none"`` gives ``(0,)``) or no joint.
        ValueError: on a ``reduction`` other than ``"mean"`` and ``"none"``, an empty
            or out-of-range ``joints`` subset, a ``root`` of another type (a bool, a
            float, ...) or out of range, ``target`` or ``confidence`` on another
            device than ``pred``, a scored sample whose root joint(s) have
            confidence 0, or no scored sample with ``reduction="mean"``.
        TypeError: on ``pred`` that is not a floating-point tensor, ``target`` not of
            its dtype, ``confidence`` not a real tensor, or ``joints`` that are not
            integer indices.
        ValueCheckError: on non-finite joints (with ``confidence``, ``target`` only
            where it is positive) or a non-finite or negative ``confidence`` (value
            checks, see :mod:`kornia_tpose.core.check`).

    Example:
        >>> import torch
        >>> target = torch.tensor([[[0.0, 0.0, 0.01], [0.0, 0.03, 0.0]]])
        >>> mpjpe(torch.zeros(1, 2, 3), target)
        tensor(20.)
        >>> mpjpe(torch.zeros(1, 2, 3), target, confidence=torch.tensor([[1.0, 0.0]]))
        tensor(10.)
    """
    return _joint_error(pred, target, "none", root, joints, reduction, confidence)


def pa_mpjpe(
    pred: torch.Tensor,
    target: torch.Tensor,
    *,
    root: Root = None,
    joints: Sequence[int] | None = None,
    reduction: Reduction = "mean",
    confidence: torch.Tensor | None = None,
) -> torch.Tensor:
    """Reconstruction error (PA-MPJPE), in millimetres.

    :func:`mpjpe` after aligning each predicted pose to its target with the optimal
    similarity transform (scale, rotation, translation;
    :func:`~kornia_tpose.metrics.procrustes.procrustes_align`). Root centring does
    not change it (the alignment has a translation) but is accepted for symmetry
    (with ``confidence``, a root joint of confidence 0 is still an error: leave
    ``root=None``). With ``confidence`` (see :func:`mpjpe`), each sample's alignment
    is fitted on its scored joints only, and its error is their mean.

    Args:
        pred: ``(B, J, 3)`` predicted joints, metres.
        target: ``(B, J, 3)`` ground-truth joints, metres.
        root: the root joint(s) to centre on, or ``None`` (see :func:`mpjpe`).
        joints: the joint subset to evaluate, or ``None`` for all.
        reduction: ``"mean"`` over the batch (the scored samples with
            ``confidence``), or ``"none"`` for ``(B,)`` (NaN for a sample that is not
            scored).
        confidence: optional ``(B, J)`` per-joint confidences (any real dtype, bool
            too; finite, ``>= 0``; SPIN's last column of ``S``): a joint is scored
            where its confidence is ``> 0``, the values are not used as weights. See
            :ref:`joint-confidence`.

    Raises:
        ShapeError: on ``pred`` that is not ``(B, J, 3)`` with at least one joint,
            ``target`` not of its shape, ``confidence`` not ``(B, J)``, or an empty
            batch with ``reduction="mean"``.
        ValueError: as :func:`mpjpe`: on a ``reduction`` other than ``"mean"`` and
            ``"none"``, an empty or out-of-range ``joints`` subset, a ``root`` of
            another type or out of range, ``target`` or ``confidence`` on another
            device than ``pred``, a scored sample whose root joint(s) have
            confidence 0, or no scored sample with ``reduction="mean"``.
        TypeError: on ``pred`` that is not a floating-point tensor, ``target`` not of
            its dtype, ``confidence`` not a real tensor, or ``joints`` that are not
            integer indices.
        ValueCheckError: on non-finite joints (with ``confidence``, ``target`` only
            where it is positive) or a non-finite or negative ``confidence`` (value
            checks, see :mod:`kornia_tpose.core.check`).

    Example:
        >>> import torch
        >>> target = torch.randn(2, 14, 3, dtype=torch.float64)
        >>> float(pa_mpjpe(3.0 * target + 1.0, target)) < 1e-9
        True
    """
    return _joint_error(pred, target, "procrustes", root, joints, reduction, confidence)


def n_mpjpe(
    pred: torch.Tensor,
    target: torch.Tensor,
    *,
    root: Root = None,
    joints: Sequence[int] | None = None,
    reduction: Reduction = "mean",
    confidence: torch.Tensor | None = None,
) -> torch.Tensor:
    """Scale-normalised MPJPE (N-MPJPE, Rhodin et al. 2018), in millimetres.

    :func:`mpjpe` after scaling each (root-centred) prediction by its optimal
    least-squares scale ``s = <pred, target> / <pred, pred>``
    (:func:`~kornia_tpose.metrics.procrustes.scale_align`); no rotation nor
    translation. With ``confidence`` (see :func:`mpjpe`), the scale is fitted on each
    sample's scored joints only.

    Args:
        pred: ``(B, J, 3)`` predicted joints, metres.
        target: ``(B, J, 3)`` ground-truth joints, metres.
        root: the root joint(s) to centre on, or ``None`` (see :func:`mpjpe`).
        joints: the joint subset to evaluate, or ``None`` for all.
        reduction: ``"mean"`` over the batch (the scored samples with
            ``confidence``), or ``"none"`` for ``(B,)`` (NaN for a sample that is not
            scored).
        confidence: optional ``(B, J)`` per-joint confidences (any real dtype, bool
            too; finite, ``>= 0``; SPIN's last column of ``S``): a joint is scored
            where its confidence is ``> 0``, the values are not used as weights. See
            :ref:`joint-confidence`.

    Raises:
        ShapeError: on ``pred`` that is not ``(B, J, 3)`` with at least one joint,
            ``target`` not of its shape, ``confidence`` not ``(B, J)``, or an empty
            batch with ``reduction="mean"``.
        ValueError: as :func:`mpjpe`: on a ``reduction`` other than ``"mean"`` and
            ``"none"``, an empty or out-of-range ``joints`` subset, a ``root`` of
            another type or out of range, ``target`` or ``confidence`` on another
            device than ``pred``, a scored sample whose root joint(s) have
            confidence 0, or no scored sample with ``reduction="mean"``.
        TypeError: on ``pred`` that is not a floating-point tensor, ``target`` not of
            its dtype, ``confidence`` not a real tensor, or ``joints`` that are not
            integer indices.
        ValueCheckError: on non-finite joints (with ``confidence``, ``target`` only
            where it is positive) or a non-finite or negative ``confidence`` (value
            checks, see :mod:`kornia_tpose.core.check`).

    Example:
        >>> import torch
        >>> target = torch.randn(2, 14, 3, dtype=torch.float64)
        >>> float(n_mpjpe(0.5 * target, target)) < 1e-9
        True
    """
    return _joint_error(pred, target, "scale", root, joints, reduction, confidence)


class JointError(ExactStateMetric):
    """Joint-error metric accumulated over batches (a :class:`torchmetrics.Metric`).

    Accumulates the per-sample errors of :func:`mpjpe` (``alignment="none"``),
    :func:`pa_mpjpe` (``"procrustes"``) or :func:`n_mpjpe` (``"scale"``) over
    batches, without gradient, and returns their mean in millimetres: the error of
    the concatenated batches, whatever their sizes. With per-joint labels,
    ``update(pred, target, confidence)`` scores each sample on its joints of positive
    confidence and does not count a sample without one (see :func:`mpjpe`).

    The state is two tensors that stay on the metric's device (``metric.to(device)``;
    no copy to the host per batch): ``total``, the float64 sum of the per-sample
    errors (mm), and ``count``, the int64 number of samples. Both are summed across
    processes (``dist_reduce_fx="sum"``) when :meth:`compute` runs under
    ``torch.distributed``, so every rank gets the error over the whole data set. In a
    Lightning module, keep the metric as an attribute, call ``update`` (or the metric
    itself) in ``validation_step`` and log the metric object:
    ``self.log("val/pa_mpjpe", self.val_pa_mpjpe)``; Lightning computes, syncs and
    resets it at the end of the epoch.

    Args:
        alignment: ``"none"``, ``"procrustes"`` or ``"scale"``.
        root: the root joint(s), see :func:`center_on_root`.
        joints: the joint subset, or ``None``.
        kwargs: torchmetrics' options (``dist_sync_on_step``, ``process_group``,
            ``sync_on_compute``, ...); an unknown keyword is an error.

    Raises:
        ValueError: at construction, on an ``alignment`` not listed above, a ``root``
            of another type than :func:`center_on_root` accepts, an empty ``joints``
            subset (the indices' range is checked by :meth:`update`, when the joints
            arrive) or an unknown keyword in ``kwargs``; from
            :meth:`compute` before any sample was seen (torchmetrics' own metrics
            return 0 or NaN there; an error cannot be mistaken for a score).
        TypeError: at construction, on ``joints`` that are not integer indices.

    Example:
        >>> import torch
        >>> metric = MPJPE()
        >>> metric.update(torch.zeros(2, 3, 3), torch.full((2, 3, 3), 0.01))
        >>> metric.update(torch.zeros(1, 3, 3), torch.zeros(1, 3, 3))
        >>> round(float(metric.compute()), 4)
        11.547
    """

    is_differentiable = False
    higher_is_better = False
    full_state_update = False

    total: torch.Tensor
    count: torch.Tensor

    def __init__(
        self,
        alignment: Alignment = "none",
        *,
        root: Root = None,
        joints: Sequence[int] | None = None,
        **kwargs: Any,
    ) -> None:
        super().__init__(**kwargs)
        check_choice(alignment, ("none", "procrustes", "scale"), "alignment")
        # The types now; the indices' range when the joints arrive (update).
        root_index = root_indices(root)
        self.alignment = alignment
        if root_index is not None:
            root = root_index[0] if _index(root) is not None else tuple(root_index)
        self.root = root
        self.joints = _joint_indices(joints)
        self.add_state("total", torch.zeros((), dtype=torch.float64), dist_reduce_fx="sum")
        self.add_state("count", torch.zeros((), dtype=torch.int64), dist_reduce_fx="sum")
        self._add_update_key(self.alignment, self.root, self.joints)

    def extra_repr(self) -> str:
        """The settings shown by ``print(metric)`` (the alignment when it is an argument)."""
        fixed = isinstance(self, (MPJPE, PAMPJPE, NMPJPE))
        alignment = {} if fixed else {"alignment": self.alignment}
        return settings_repr(**alignment, root=self.root, joints=self.joints)

    def update(self, pred: torch.Tensor, target: torch.Tensor,
               confidence: torch.Tensor | None = None) -> None:
        """Add a batch of ``(B, J, 3)`` predictions and targets (metres).

        The inputs must be on the metric's device (``metric.to(pred.device)``).

        Args:
            pred: ``(B, J, 3)`` predicted joints, metres.
            target: ``(B, J, 3)`` ground-truth joints, metres.
            confidence: optional ``(B, J)`` per-joint confidences: a joint is scored
                where it is ``> 0`` (not a weight); each sample's error is the mean
                over its scored joints (the alignment fitted on them), and a sample
                without one is not counted (see :func:`mpjpe`).

        Raises:
            ShapeError: on ``pred`` that is not ``(B, J, 3)`` with at least one joint,
                ``target`` not of its shape, or ``confidence`` not ``(B, J)``.
            ValueError: on ``root`` or ``joints`` indices out of range of the joints,
                inputs on another device than each other or the metric, or a scored
                sample whose root joint(s) have confidence 0.
            TypeError: on ``pred`` that is not a floating-point tensor, ``target``
                not of its dtype, or ``confidence`` not a real tensor.
            ValueCheckError: on non-finite joints (with ``confidence``, ``target``
                only where it is positive) or a non-finite or negative
                ``confidence`` (value checks).
        """
        errors, scored = _joint_errors(pred, target, self.alignment, self.root, self.joints,
                                       confidence)
        check_same_device({_STATE: self.total, "pred": pred})
        if scored is not None:
            errors = errors[scored]
        self.total += errors.detach().sum(dtype=torch.float64)
        self.count += errors.shape[0]

    def compute(self) -> torch.Tensor:
        """The mean error over every sample seen (every process's), in millimetres.

        Raises:
            ValueError: before any sample was seen (no update, or only empty batches;
                the value of an empty batch in ``metric(pred, target)`` is NaN).
        """
        if int(self.count) == 0:
            if self._forwarding:  # the value of an empty batch (see forward)
                return torch.full((), torch.nan, dtype=torch.float64, device=self.total.device)
            raise ValueError(
                f"{type(self).__name__}.compute: expected at least one sample, got none "
                "(call update with a non-empty batch first)"
            )
        return self.total / self.count


class MPJPE(JointError):
    """Accumulating :func:`mpjpe`; see :class:`JointError`.

    Args:
        root: the root joint(s), see :func:`center_on_root`.
        joints: the joint subset, or ``None``.
        kwargs: torchmetrics' options; an unknown keyword is an error.

    Raises:
        ValueError: on a ``root`` of another type than :func:`center_on_root`
            accepts, an empty ``joints`` subset, or an unknown keyword in ``kwargs``.
        TypeError: on ``joints`` that are not integer indices.
    """

    def __init__(
        self, *, root: Root = None, joints: Sequence[int] | None = None, **kwargs: Any
    ) -> None:
        super().__init__("none", root=root, joints=joints, **kwargs)


class PAMPJPE(JointError):
    """Accumulating :func:`pa_mpjpe` (reconstruction error); see :class:`JointError`.

    Args:
        root: the root joint(s), see :func:`center_on_root`.
        joints: the joint subset, or ``None``.
        kwargs: torchmetrics' options; an unknown keyword is an error.

    Raises:
        ValueError: on a ``root`` of another type than :func:`center_on_root`
            accepts, an empty ``joints`` subset, or an unknown keyword in ``kwargs``.
        TypeError: on ``joints`` that are not integer indices.
    """

    def __init__(
        self, *, root: Root = None, joints: Sequence[int] | None = None, **kwargs: Any
    ) -> None:
        super().__init__("procrustes", root=root, joints=joints, **kwargs)


class NMPJPE(JointError):
    """Accumulating :func:`n_mpjpe`; see :class:`JointError`.

    Args:
        root: the root joint(s), see :func:`center_on_root`.
        joints: the joint subset, or ``None``.
        kwargs: torchmetrics' options; an unknown keyword is an error.

    Raises:
        ValueError: on a ``root`` of another type than :func:`center_on_root`
            accepts, an empty ``joints`` subset, or an unknown keyword in ``kwargs``.
        TypeError: on ``joints`` that are not integer indices.
    """

    def __init__(
        self, *, root: Root = None, joints: Sequence[int] | None = None, **kwargs: Any
    ) -> None:
        super().__init__("scale", root=root, joints=joints, **kwargs)
