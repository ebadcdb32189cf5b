"""Silhouette (foreground/background) and part segmentation scores (paper §4, Table 4)."""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import Any

import torch
from torchmetrics import Metric

from kornia_tpose.core.check import check_same_device, check_shape, check_tensor

__all__ = [
    "SegmentationAccuracy",
    "SegmentationCounts",
    "SegmentationF1",
    "SegmentationMetric",
    "SegmentationScores",
    "foreground_scores",
    "segmentation_counts",
    "segmentation_scores",
    "segmentation_scores_from_counts",
]


@dataclass
class SegmentationCounts:
    """Pixel counts accumulated over label images.

    Attributes:
        tp: ``(C,)`` int64, pixels of class ``c`` in both prediction and target.
        fp: ``(C,)`` int64, pixels predicted ``c`` whose target is another class.
        fn: ``(C,)`` int64, pixels of target ``c`` predicted as another class.
        correct: int64 scalar, pixels whose labels agree.
        total: int64 scalar, pixels counted for the accuracy.
    """

    tp: torch.Tensor
    fp: torch.Tensor
    fn: torch.Tensor
    correct: torch.Tensor
    total: torch.Tensor

    def __add__(self, other: SegmentationCounts) -> SegmentationCounts:
        return SegmentationCounts(
            self.tp + other.tp,
            self.fp + other.fp,
            self.fn + other.fn,
            self.correct + other.correct,
            self.total + other.total,
        )


@dataclass
class SegmentationScores:
    """Accuracy and F1 scores.

    Attributes:
        accuracy: the fraction of counted pixels whose labels agree (float64 scalar).
        f1: the mean of ``per_class_f1`` over the classes present (float64 scalar).
        per_class_f1: ``(C,)`` ``2 tp / (2 tp + fp + fn)`` per class, NaN for a class
            absent from both prediction and target.
    """

    accuracy: torch.Tensor
    f1: torch.Tensor
    per_class_f1: torch.Tensor


#: How the metric classes name their state in device errors.
_STATE = "the metric's state (move the metric with metric.to(device))"


def _check_labels(
    pred: torch.Tensor, target: torch.Tensor, num_classes: int, ignore_index: int | None
) -> None:
    for name, x in (("pred", pred), ("target", target)):
        check_tensor(x, name)
        if x.is_floating_point() or x.is_complex() or x.dtype == torch.bool:
            raise TypeError(f"{name}: expected an integer label image, got {x.dtype}")
    dims = check_shape(pred, ["B", "H", "W"], "pred")
    check_shape(target, ["B", "H", "W"], "target", dims)
    check_same_device({"pred": pred, "target": target})
    if num_classes < 2:
        raise ValueError(
            f"num_classes: expected at least 2 (background and one class), got {num_classes}"
        )
    if pred.numel() and (int(pred.min()) < 0 or int(pred.max()) >= num_classes):
        low, high = int(pred.min()), int(pred.max())
        raise ValueError(f"pred: expected labels in [0, {num_classes}), got [{low}, {high}]")
    valid = target if ignore_index is None else target[target != ignore_index]
    if valid.numel() and (int(valid.min()) < 0 or int(valid.max()) >= num_classes):
        raise ValueError(
            f"target: expected labels in [0, {num_classes})"
            + ("" if ignore_index is None else f" or {ignore_index} (ignored)")
            + f", got [{int(valid.min())}, {int(valid.max())}]"
        )


def _check_ignored(ignored_as_background: bool, count_ignored_as_correct: bool) -> None:
    if ignored_as_background and count_ignored_as_correct:
        raise ValueError(
            "ignored_as_background, count_ignored_as_correct: expected at most one of the "
            "two conventions for ignored pixels, got both"
        )


def segmentation_counts(
    pred: torch.Tensor,
    target: torch.Tensor,
    num_classes: int = 7,
    *,
    ignore_index: int | None = None,
    ignored_as_background: bool = False,
    count_ignored_as_correct: bool = False,
) -> SegmentationCounts:
    """Count true positives, false positives and false negatives per class.

    Convention:
        Label images are ``(B, H, W)`` integers, ``0`` the background and
        ``1 .. C - 1`` the parts (6 parts for the LSP evaluation: ``num_classes=7``).
        Pixels whose target is ``ignore_index`` are left out of the per-class counts.
        For the accuracy they are left out too, unless one of two conventions says
        otherwise:

        * ``ignored_as_background``: SPIN's LSP evaluation code's (its ``eval.py``
          sets ignored target pixels to the background before comparing):
          every ignored pixel is counted, and it is correct where the prediction is
          background (``0``);
        * ``count_ignored_as_correct``: every ignored pixel is counted as correct,
          whatever the prediction.

    Args:
        pred: ``(B, H, W)`` predicted labels in ``[0, num_classes)``.
        target: ``(B, H, W)`` ground-truth labels (or ``ignore_index``).
        num_classes: ``C``, background included.
        ignore_index: a target label to ignore, or ``None``.
        ignored_as_background: see above.
        count_ignored_as_correct: see above.

    Returns:
        The :class:`SegmentationCounts` of the batch.

    Raises:
        ValueError: when both conventions are asked for.
    """
    _check_labels(pred, target, num_classes, ignore_index)
    _check_ignored(ignored_as_background, count_ignored_as_correct)
    valid = torch.ones_like(target, dtype=torch.bool)
    if ignore_index is not None:
        valid = target != ignore_index
    codes = target[valid] * num_classes + pred[valid]
    confusion = torch.bincount(codes, minlength=num_classes * num_classes)
    confusion = confusion.reshape(num_classes, num_classes).to(torch.int64)
    tp = confusion.diagonal()
    correct = tp.sum()
    total = valid.sum().to(torch.int64)
    if ignored_as_background or count_ignored_as_correct:
        ignored = ~valid
        total = total + ignored.sum().to(torch.int64)
        if ignored_as_background:
            correct = correct + (pred[ignored] == 0).sum().to(torch.int64)
        else:
            correct = correct + ignored.sum().to(torch.int64)
    return SegmentationCounts(
        tp=tp.clone(),
        fp=confusion.sum(dim=0) - tp,
        fn=confusion.sum(dim=1) - tp,
        correct=correct,
        total=total,
    )


def segmentation_scores_from_counts(counts: SegmentationCounts) -> SegmentationScores:
    """Accuracy and F1 from accumulated counts.

    Convention:
        ``per_class_f1[c] = 2 tp / (2 tp + fp + fn)`` from the counts summed over the
        whole data set (not averaged per image); ``f1`` is their mean over the
        classes **including the background** (the UP-3D / SPIN / TexturePose
        convention: the foreground-background F1 averages the two classes, the part
        F1 the seven), skipping classes absent from both prediction and target.

    When no pixel is counted the scores are undefined, and they are never reported
    as a number that could pass for a score (torchmetrics' ``MulticlassF1Score`` and
    ``MulticlassAccuracy`` return their ``zero_division`` value, 0, there, without a
    warning):

    * no pixel at all (empty label images, or every target pixel ``ignore_index``):
      a ``ValueError``;
    * every target pixel ``ignore_index`` with ``ignored_as_background`` or
      ``count_ignored_as_correct`` (the ignored pixels are counted for the accuracy
      only): ``accuracy`` is what that convention gives (the share of background
      predictions, or 1), ``f1`` and ``per_class_f1`` are NaN, with a
      ``UserWarning`` saying why.

    Raises:
        ValueError: when no pixel was counted (empty input, or every target pixel
            ignored): the scores would be NaN.
    """
    counted = counts.tp + counts.fp + counts.fn
    if int(counts.total) <= 0 and int(counted.sum()) == 0:
        raise ValueError(
            "counts: expected at least one counted pixel, got none (empty label images, "
            "or every target pixel is ignore_index)"
        )
    device = counts.tp.device
    tp, fp, fn = (x.to(torch.float64) for x in (counts.tp, counts.fp, counts.fn))
    denominator = 2 * tp + fp + fn
    present = denominator > 0
    per_class = torch.where(present, 2 * tp / torch.where(present, denominator, 1.0), torch.nan)
    if bool(present.any()):
        f1 = per_class[present].mean()
    else:
        warnings.warn(
            "segmentation F1: every target pixel is ignore_index, so no pixel of any class "
            "was counted and the F1 is undefined: NaN (the accuracy counts the ignored "
            "pixels by the convention asked for)",
            UserWarning,
            stacklevel=2,
        )
        f1 = torch.tensor(torch.nan, dtype=torch.float64, device=device)
    if int(counts.total) > 0:
        accuracy = counts.correct.to(torch.float64) / counts.total.to(torch.float64)
    else:
        accuracy = torch.tensor(torch.nan, dtype=torch.float64, device=device)
    return SegmentationScores(accuracy=accuracy, f1=f1, per_class_f1=per_class)


def segmentation_scores(
    pred: torch.Tensor,
    target: torch.Tensor,
    num_classes: int = 7,
    *,
    ignore_index: int | None = None,
    ignored_as_background: bool = False,
    count_ignored_as_correct: bool = False,
) -> SegmentationScores:
    """Part segmentation accuracy and F1 of a batch of label images.

    See :func:`segmentation_counts` for the arguments and
    :func:`segmentation_scores_from_counts` for the definitions.

    Raises:
        ValueError: on empty label images (or every target pixel ignored, unless
            ``ignored_as_background`` or ``count_ignored_as_correct``: then the F1 is
            NaN, with a warning).

    Example:
        >>> import torch
        >>> target = torch.tensor([[[0, 1], [2, 2]]])
        >>> pred = torch.tensor([[[0, 1], [2, 1]]])
        >>> scores = segmentation_scores(pred, target, num_classes=3)
        >>> float(scores.accuracy), scores.per_class_f1.tolist()
        (0.75, [1.0, 0.6666666666666666, 0.6666666666666666])
    """
    return segmentation_scores_from_counts(
        segmentation_counts(
            pred,
            target,
            num_classes,
            ignore_index=ignore_index,
            ignored_as_background=ignored_as_background,
            count_ignored_as_correct=count_ignored_as_correct,
        )
    )


def _to_foreground(
    pred: torch.Tensor, target: torch.Tensor, ignore_index: int | None
) -> tuple[torch.Tensor, torch.Tensor]:
    check_tensor(pred, "pred")
    check_tensor(target, "target")
    target_fg = (target > 0).to(torch.int64)
    if ignore_index is not None:
        target_fg = torch.where(target == ignore_index, ignore_index, target_fg)
    return (pred > 0).to(torch.int64), target_fg


def foreground_scores(
    pred: torch.Tensor,
    target: torch.Tensor,
    *,
    ignore_index: int | None = None,
    ignored_as_background: bool = False,
    count_ignored_as_correct: bool = False,
) -> SegmentationScores:
    """Foreground/background (silhouette) accuracy and F1.

    Every label ``> 0`` is foreground; the F1 is the mean of the background and
    foreground F1 scores (see :func:`segmentation_scores_from_counts`). Part label
    images can be passed directly.

    Example:
        >>> import torch
        >>> pred, target = torch.tensor([[[0, 3], [0, 0]]]), torch.tensor([[[0, 1], [2, 0]]])
        >>> scores = foreground_scores(pred, target)
        >>> float(scores.accuracy), round(float(scores.f1), 4)
        (0.75, 0.7333)
    """
    pred_fg, target_fg = _to_foreground(pred, target, ignore_index)
    return segmentation_scores(
        pred_fg,
        target_fg,
        2,
        ignore_index=ignore_index,
        ignored_as_background=ignored_as_background,
        count_ignored_as_correct=count_ignored_as_correct,
    )


class _SegmentationCounter(Metric):
    """The pixel counts of :func:`segmentation_counts`, accumulated as torchmetrics state."""

    is_differentiable = False
    higher_is_better = True
    full_state_update = False

    tp: torch.Tensor
    fp: torch.Tensor
    fn: torch.Tensor
    correct: torch.Tensor
    total: torch.Tensor

    def __init__(
        self,
        num_classes: int = 7,
        *,
        foreground: bool = False,
        ignore_index: int | None = None,
        ignored_as_background: bool = False,
        count_ignored_as_correct: bool = False,
        **kwargs: Any,
    ) -> None:
        super().__init__(**kwargs)
        _check_ignored(ignored_as_background, count_ignored_as_correct)
        if foreground and num_classes != 7:
            raise ValueError(
                f"num_classes: foreground=True scores two classes; got num_classes={num_classes}"
            )
        if num_classes < 2:
            raise ValueError(
                f"num_classes: expected at least 2 (background and one class), got {num_classes}"
            )
        self.num_classes = 2 if foreground else num_classes
        self.foreground = foreground
        self.ignore_index = ignore_index
        self.ignored_as_background = ignored_as_background
        self.count_ignored_as_correct = count_ignored_as_correct
        for name in ("tp", "fp", "fn"):
            self.add_state(name, torch.zeros(self.num_classes, dtype=torch.int64),
                           dist_reduce_fx="sum")
        for name in ("correct", "total"):
            self.add_state(name, torch.zeros((), dtype=torch.int64), dist_reduce_fx="sum")

    def update(self, pred: torch.Tensor, target: torch.Tensor) -> None:
        """Add a batch of ``(B, H, W)`` predicted and target label images.

        The images must be on the metric's device (``metric.to(pred.device)``).
        """
        if self.foreground:
            pred, target = _to_foreground(pred, target, self.ignore_index)
        counts = segmentation_counts(
            pred,
            target,
            self.num_classes,
            ignore_index=self.ignore_index,
            ignored_as_background=self.ignored_as_background,
            count_ignored_as_correct=self.count_ignored_as_correct,
        )
        check_same_device({_STATE: self.tp, "pred": pred})
        self.tp += counts.tp
        self.fp += counts.fp
        self.fn += counts.fn
        self.correct += counts.correct
        self.total += counts.total

    @property
    def counts(self) -> SegmentationCounts:
        """The pixel counts accumulated so far (this process's, outside :meth:`compute`)."""
        return SegmentationCounts(self.tp, self.fp, self.fn, self.correct, self.total)

    def _scores(self) -> SegmentationScores:
        try:
            return segmentation_scores_from_counts(self.counts)
        except ValueError:
            raise ValueError(
                f"{type(self).__name__}.compute: expected at least one counted pixel, got none "
                "(call update with non-empty label images, not all ignore_index, first)"
            ) from None


class SegmentationMetric(_SegmentationCounter):
    """Segmentation scores accumulated over batches (a :class:`torchmetrics.Metric`).

    Sums the pixel counts of :func:`segmentation_counts` over batches and scores them
    with :func:`segmentation_scores_from_counts`: the scores of the whole data set,
    not a mean of per-batch scores. The state (``tp``, ``fp``, ``fn``: ``(C,)``;
    ``correct``, ``total``: scalars; all int64) stays on the metric's device and is
    summed across processes (``dist_reduce_fx="sum"``) when :meth:`compute` runs under
    ``torch.distributed``.

    :meth:`compute` returns every score as a :class:`SegmentationScores`; to log one
    score with Lightning's ``self.log(name, metric)`` (which needs a scalar), use
    :class:`SegmentationAccuracy` or :class:`SegmentationF1`, which keep the same
    state and return one tensor.

    Args:
        num_classes: ``C`` (7 for the 6-part LSP evaluation); with
            ``foreground=True`` the two classes background and foreground are scored
            and ``num_classes`` must be left at its default.
        foreground: score foreground/background (every label ``> 0`` is foreground)
            instead of the parts.
        ignore_index: a target label to ignore, or ``None``.
        ignored_as_background: SPIN's LSP accuracy (see
            :func:`segmentation_counts`).
        count_ignored_as_correct: see :func:`segmentation_counts`.
        kwargs: torchmetrics' options (``dist_sync_on_step``, ``process_group``,
            ...); an unknown keyword is an error.

    Raises:
        ValueError: from :meth:`compute` when no pixel was counted (no update, only
            empty label images, or every target pixel ``ignore_index`` without
            ``ignored_as_background`` or ``count_ignored_as_correct``). With one of
            those and every target pixel ignored, the accuracy is what the convention
            gives and the F1 NaN with a warning (see
            :func:`segmentation_scores_from_counts`); both at once: a ``ValueError``
            at construction.

    Example:
        >>> import torch
        >>> metric = SegmentationMetric(num_classes=3)
        >>> metric.update(torch.tensor([[[0, 1]]]), torch.tensor([[[0, 1]]]))
        >>> metric.update(torch.tensor([[[2, 2]]]), torch.tensor([[[2, 1]]]))
        >>> float(metric.compute().accuracy)
        0.75
    """

    def compute(self) -> SegmentationScores:
        """The scores over every pixel seen (every process's)."""
        return self._scores()


class SegmentationAccuracy(_SegmentationCounter):
    """The accuracy of :class:`SegmentationMetric` as one tensor (for ``self.log``).

    Same arguments, state and errors as :class:`SegmentationMetric`.

    Example:
        >>> import torch
        >>> metric = SegmentationAccuracy(foreground=True)
        >>> metric.update(torch.tensor([[[0, 3], [0, 0]]]), torch.tensor([[[0, 1], [2, 0]]]))
        >>> metric.compute()
        tensor(0.7500, dtype=torch.float64)
    """

    def compute(self) -> torch.Tensor:
        """The fraction of counted pixels whose labels agree (float64 scalar)."""
        return self._scores().accuracy


class SegmentationF1(_SegmentationCounter):
    """The mean F1 of :class:`SegmentationMetric` as one tensor (for ``self.log``).

    Same arguments, state and errors as :class:`SegmentationMetric`.

    Example:
        >>> import torch
        >>> metric = SegmentationF1(num_classes=3)
        >>> metric.update(torch.tensor([[[0, 1], [2, 1]]]), torch.tensor([[[0, 1], [2, 2]]]))
        >>> round(float(metric.compute()), 4)
        0.7778
    """

    def compute(self) -> torch.Tensor:
        """The F1 averaged over the classes present (float64 scalar)."""
        return self._scores().f1
