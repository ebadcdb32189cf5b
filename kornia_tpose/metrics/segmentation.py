"""Silhouette (foreground/background) and part segmentation scores (paper §4, Table 4)."""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import Any

import torch

from kornia_tpose.core.check import check_same_device, check_shape, check_tensor, is_index
from kornia_tpose.core.display import dataclass_repr, settings_repr
from kornia_tpose.metrics.state import ExactStateMetric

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

    __repr__ = dataclass_repr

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

    __repr__ = dataclass_repr

    accuracy: torch.Tensor
    f1: torch.Tensor
    per_class_f1: torch.Tensor


#: How the metric classes name their state in device errors.
_STATE = "the metric's state (move the metric with metric.to(device))"


def _integer(value: object) -> int | None:
    """``value`` as an ``int`` if it is an index (:func:`~kornia_tpose.core.check.is_index`)."""
    return int(value) if is_index(value) else None


def _check_num_classes(num_classes: object) -> int:
    value = _integer(num_classes)
    if value is None or value < 2:
        raise ValueError(
            f"num_classes: expected an int >= 2 (background and one class), got {num_classes!r}"
        )
    return value


def _check_ignore_index(ignore_index: object) -> int | None:
    if ignore_index is None:
        return None
    value = _integer(ignore_index)
    if value is None or not -(2**63) <= value < 2**63:  # compared with int64 labels
        raise ValueError(
            f"ignore_index: expected an int (a target label to ignore) or None, got "
            f"{ignore_index!r}"
        )
    return value


def _check_label_images(pred: object, target: object) -> tuple[torch.Tensor, torch.Tensor]:
    """Check the types and shapes of two label images; return them as int64."""
    for name, x in (("pred", pred), ("target", target)):
        check_tensor(x, name)
        if x.is_floating_point() or x.is_complex() or x.dtype == torch.bool:
            raise TypeError(f"{name}: expected an integer label image, got {x.dtype}")
    dims = check_shape(pred, ["B", "H", "W"], "pred")
    check_shape(target, ["B", "H", "W"], "target", dims)
    check_same_device({"pred": pred, "target": target})
    # int64 from here on: labels of a narrower type would wrap in the confusion codes
    # (target * C + pred) and in the comparisons with ignore_index.
    return pred.to(torch.int64), target.to(torch.int64)


def _check_label_range(
    x: torch.Tensor, name: str, num_classes: int | None, ignore_index: int | None
) -> None:
    """Labels in ``[0, num_classes)`` (``>= 0`` for ``None``), or ``ignore_index``."""
    valid = x if ignore_index is None else x[x != ignore_index]
    if not valid.numel():
        return
    low, high = (int(v) for v in torch.aminmax(valid))
    if low < 0 or (num_classes is not None and high >= num_classes):
        span = ("labels >= 0 (0 the background, > 0 the foreground)" if num_classes is None
                else f"labels in [0, {num_classes})")
        ignored = "" if ignore_index is None else f" or {ignore_index} (ignored)"
        raise ValueError(f"{name}: expected {span}{ignored}, got [{low}, {high}]")


def _check_labels(
    pred: object, target: object, num_classes: object, ignore_index: object
) -> tuple[torch.Tensor, torch.Tensor, int, int | None]:
    """Check the label images and the arguments; return the int64 images and the ints."""
    pred, target = _check_label_images(pred, target)
    num_classes = _check_num_classes(num_classes)
    ignore_index = _check_ignore_index(ignore_index)
    _check_label_range(pred, "pred", num_classes, None)
    _check_label_range(target, "target", num_classes, ignore_index)
    return pred, target, num_classes, ignore_index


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
        Label images are ``(B, H, W)`` integers of any integer dtype (``uint8``,
        ``int8`` ... ``int64``; counted in ``int64``, so every dtype gives the same
        counts), ``0`` the background and ``1 .. C - 1`` the parts (6 parts for the
        LSP evaluation: ``num_classes=7``).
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
        num_classes: ``C``, background included: an ``int >= 2`` (a numpy integer
            too; not a bool).
        ignore_index: a target label to ignore (an ``int``, negative ones too), or
            ``None``.
        ignored_as_background: see above.
        count_ignored_as_correct: see above.

    Returns:
        The :class:`SegmentationCounts` of the batch.

    Raises:
        TypeError: when ``pred`` or ``target`` is not an integer tensor (float, complex
            and bool label images are refused).
        ShapeError: when they are not both ``(B, H, W)`` of one shape.
        ValueError: when a label is out of range, ``num_classes`` is not an ``int >= 2``,
            ``ignore_index`` not an ``int`` or ``None``, both conventions are asked
            for, or ``target`` is on another device than ``pred``.
    """
    pred, target, num_classes, ignore_index = _check_labels(
        pred, target, num_classes, ignore_index
    )
    _check_ignored(ignored_as_background, count_ignored_as_correct)
    cells = num_classes * num_classes
    codes = target * num_classes + pred  # int64: no wrap-around
    valid = torch.ones_like(target, dtype=torch.bool)
    if ignore_index is not None:
        valid = target != ignore_index
        # ignored pixels go to one extra bin, cut off below (cheaper than selecting
        # the valid pixels, which copies them)
        codes = torch.where(valid, codes, cells)
    confusion = torch.bincount(codes.flatten(), minlength=cells + 1)[:cells]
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

    Args:
        counts: the pixel counts, e.g. summed :func:`segmentation_counts`.

    Returns:
        The :class:`SegmentationScores`.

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

    Args:
        pred: ``(B, H, W)`` predicted labels in ``[0, num_classes)``.
        target: ``(B, H, W)`` ground-truth labels (or ``ignore_index``).
        num_classes: ``C``, background included, an ``int >= 2``.
        ignore_index: a target label to ignore, or ``None``.
        ignored_as_background: see :func:`segmentation_counts`.
        count_ignored_as_correct: see :func:`segmentation_counts`.

    Returns:
        The :class:`SegmentationScores` of the batch.

    Raises:
        TypeError: when ``pred`` or ``target`` is not an integer tensor.
        ShapeError: when they are not both ``(B, H, W)`` of one shape.
        ValueError: on empty label images (or every target pixel ignored, unless
            ``ignored_as_background`` or ``count_ignored_as_correct``: then the F1 is
            NaN, with a warning), and as :func:`segmentation_counts` on a label out of
            range, a bad ``num_classes`` or ``ignore_index``, both conventions, or
            ``target`` on another device than ``pred``.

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


#: The target code of ignored pixels once binarised: neither background (0) nor
#: foreground (1), so that an ``ignore_index`` of 0 or 1 cannot take other labels along.
_IGNORED = -1


def _to_foreground(
    pred: object, target: object, ignore_index: object
) -> tuple[torch.Tensor, torch.Tensor, int | None]:
    """Binarise checked label images: 0 background, 1 foreground, :data:`_IGNORED`.

    Returns the binarised images and the ignore index to count them with. Labels are
    checked before they are thresholded (an integer type, ``>= 0`` or ``ignore_index``):
    a float or negative label would otherwise pass as background or foreground.
    """
    pred, target = _check_label_images(pred, target)
    ignore_index = _check_ignore_index(ignore_index)
    _check_label_range(pred, "pred", None, None)
    _check_label_range(target, "target", None, ignore_index)
    target_fg = (target > 0).to(torch.int64)
    if ignore_index is None:
        return (pred > 0).to(torch.int64), target_fg, None
    target_fg = torch.where(target == ignore_index, _IGNORED, target_fg)
    return (pred > 0).to(torch.int64), target_fg, _IGNORED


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

    ``pred`` and ``target`` are ``(B, H, W)`` integer label images (any integer dtype)
    with labels ``>= 0``; a target pixel equal to ``ignore_index`` (an ``int`` or
    ``None``) is ignored, whatever its value (``ignore_index=1`` ignores the pixels
    labelled 1, not the other foreground labels). The labels are checked before they
    are thresholded: float, bool or negative labels are refused, not binarised. The
    other arguments are those of :func:`segmentation_counts`.

    Args:
        pred: ``(B, H, W)`` predicted labels, ``>= 0``.
        target: ``(B, H, W)`` ground-truth labels, ``>= 0`` (or ``ignore_index``).
        ignore_index: a target label to ignore, or ``None``.
        ignored_as_background: see :func:`segmentation_counts`.
        count_ignored_as_correct: see :func:`segmentation_counts`.

    Returns:
        The :class:`SegmentationScores` of the two classes.

    Raises:
        TypeError: on a label image that is not an integer tensor.
        ShapeError: when ``pred`` and ``target`` are not both ``(B, H, W)`` of one
            shape.
        ValueError: on a negative label (other than ``ignore_index``) or an
            ``ignore_index`` that is not an ``int``; and as
            :func:`segmentation_scores`.

    Example:
        >>> import torch
        >>> pred, target = torch.tensor([[[0, 3], [0, 0]]]), torch.tensor([[[0, 1], [2, 0]]])
        >>> scores = foreground_scores(pred, target)
        >>> float(scores.accuracy), round(float(scores.f1), 4)
        (0.75, 0.7333)
    """
    pred_fg, target_fg, ignore_fg = _to_foreground(pred, target, ignore_index)
    return segmentation_scores(
        pred_fg,
        target_fg,
        2,
        ignore_index=ignore_fg,
        ignored_as_background=ignored_as_background,
        count_ignored_as_correct=count_ignored_as_correct,
    )


class _SegmentationCounter(ExactStateMetric):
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
        num_classes = _check_num_classes(num_classes)
        ignore_index = _check_ignore_index(ignore_index)
        if foreground and num_classes != 7:
            raise ValueError(
                f"num_classes: foreground=True scores two classes; got num_classes={num_classes}"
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
        self._add_update_key(self.num_classes, foreground, ignore_index, ignored_as_background,
                             count_ignored_as_correct)

    def extra_repr(self) -> str:
        """The settings shown by ``print(metric)`` (``num_classes`` unless ``foreground``)."""
        classes = {} if self.foreground else {"num_classes": self.num_classes}
        return settings_repr(
            **classes, foreground=self.foreground, ignore_index=self.ignore_index,
            ignored_as_background=self.ignored_as_background,
            count_ignored_as_correct=self.count_ignored_as_correct,
        )

    def update(self, pred: torch.Tensor, target: torch.Tensor) -> None:
        """Add a batch of ``(B, H, W)`` predicted and target label images.

        The images must be on the metric's device (``metric.to(pred.device)``).

        Args:
            pred: ``(B, H, W)`` predicted labels.
            target: ``(B, H, W)`` ground-truth labels (or ``ignore_index``).

        Raises:
            TypeError: when ``pred`` or ``target`` is not an integer tensor.
            ShapeError: when they are not both ``(B, H, W)`` of one shape.
            ValueError: on a label out of range (``[0, num_classes)``, or ``>= 0``
                with ``foreground``; ``ignore_index`` allowed in ``target``), or
                images on another device than each other or the metric.
        """
        ignore_index = self.ignore_index
        if self.foreground:
            pred, target, ignore_index = _to_foreground(pred, target, ignore_index)
        counts = segmentation_counts(
            pred,
            target,
            self.num_classes,
            ignore_index=ignore_index,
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
            if self._forwarding:  # the value of a batch without a counted pixel
                nan = torch.full((), torch.nan, dtype=torch.float64, device=self.tp.device)
                return SegmentationScores(accuracy=nan, f1=nan.clone(),
                                          per_class_f1=torch.full_like(self.tp, torch.nan,
                                                                       dtype=torch.float64))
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
        num_classes: ``C`` (7 for the 6-part LSP evaluation), an ``int >= 2``; with
            ``foreground=True`` the two classes background and foreground are scored
            and ``num_classes`` must be left at its default.
        foreground: score foreground/background (every label ``> 0`` is foreground;
            labels are checked as by :func:`foreground_scores`) instead of the parts.
        ignore_index: a target label to ignore (an ``int``), or ``None``.
        ignored_as_background: SPIN's LSP accuracy (see
            :func:`segmentation_counts`).
        count_ignored_as_correct: see :func:`segmentation_counts`.
        kwargs: torchmetrics' options (``dist_sync_on_step``, ``process_group``,
            ...); an unknown keyword is an error.

    Raises:
        ValueError: at construction, when ``num_classes`` is not an ``int >= 2`` (or
            not the default with ``foreground``) or ``ignore_index`` not an ``int`` or
            ``None``; from ``update``, as
            :func:`segmentation_counts` (or :func:`foreground_scores`) on bad label
            images; from :meth:`compute` when no pixel was counted (no update, only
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
        """The scores over every pixel seen (every process's).

        Raises:
            ValueError: when no pixel was counted (see the class).
        """
        return self._scores()


class SegmentationAccuracy(_SegmentationCounter):
    """The accuracy of :class:`SegmentationMetric` as one tensor (for ``self.log``).

    Same arguments, state and errors as :class:`SegmentationMetric`.

    Args:
        num_classes: ``C``, an ``int >= 2``; left at its default with ``foreground``.
        foreground: score foreground/background instead of the parts.
        ignore_index: a target label to ignore (an ``int``), or ``None``.
        ignored_as_background: SPIN's LSP accuracy (see :func:`segmentation_counts`).
        count_ignored_as_correct: see :func:`segmentation_counts`.
        kwargs: torchmetrics' options; an unknown keyword is an error.

    Raises:
        ValueError: at construction, on a ``num_classes`` that is not an ``int >= 2``
            (or not the default with ``foreground``), an ``ignore_index`` that is not
            an ``int`` or ``None``, both conventions for ignored pixels, or an unknown
            keyword in ``kwargs``.

    Example:
        >>> import torch
        >>> metric = SegmentationAccuracy(foreground=True)
        >>> metric.update(torch.tensor([[[0, 3], [0, 0]]]), torch.tensor([[[0, 1], [2, 0]]]))
        >>> metric.compute()
        tensor(0.7500, dtype=torch.float64)
    """

    def compute(self) -> torch.Tensor:
        """The fraction of counted pixels whose labels agree (float64 scalar).

        Raises:
            ValueError: when no pixel was counted (see :class:`SegmentationMetric`).
        """
        return self._scores().accuracy


class SegmentationF1(_SegmentationCounter):
    """The mean F1 of :class:`SegmentationMetric` as one tensor (for ``self.log``).

    Same arguments, state and errors as :class:`SegmentationMetric`.

    Args:
        num_classes: ``C``, an ``int >= 2``; left at its default with ``foreground``.
        foreground: score foreground/background instead of the parts.
        ignore_index: a target label to ignore (an ``int``), or ``None``.
        ignored_as_background: SPIN's LSP accuracy (see :func:`segmentation_counts`).
        count_ignored_as_correct: see :func:`segmentation_counts`.
        kwargs: torchmetrics' options; an unknown keyword is an error.

    Raises:
        ValueError: at construction, on a ``num_classes`` that is not an ``int >= 2``
            (or not the default with ``foreground``), an ``ignore_index`` that is not
            an ``int`` or ``None``, both conventions for ignored pixels, or an unknown
            keyword in ``kwargs``.

    Example:
        >>> import torch
        >>> metric = SegmentationF1(num_classes=3)
        >>> metric.update(torch.tensor([[[0, 1], [2, 1]]]), torch.tensor([[[0, 1], [2, 2]]]))
        >>> round(float(metric.compute()), 4)
        0.7778
    """

    def compute(self) -> torch.Tensor:
        """The F1 averaged over the classes present (float64 scalar).

        Raises:
            ValueError: when no pixel was counted (see :class:`SegmentationMetric`).
        """
        return self._scores().f1
