import math

import pytest
import torch

from kornia_tpose.core.check import ShapeError
from kornia_tpose.metrics import (
    SegmentationMetric,
    foreground_scores,
    segmentation_counts,
    segmentation_scores,
)
from tests.metrics.pixel_loops import loop_counts


def _spin_accuracy(pred, target, ignore):
    # SPIN's eval.py, per image: ignored target pixels become background, then every
    # pixel of the image is compared
    correct = total = 0
    for p_img, t_img in zip(pred.tolist(), target.tolist()):
        for p_row, t_row in zip(p_img, t_img):
            for p, t in zip(p_row, t_row):
                t = 0 if t == ignore else t
                correct += p == t
                total += 1
    return correct, total


@pytest.mark.parametrize("foreground", [False, True])
def test_ignored_as_background_is_spins_accuracy(foreground, device):
    g = torch.Generator().manual_seed(3)
    target = torch.randint(0, 7, (3, 8, 10), generator=g)
    pred = torch.randint(0, 7, (3, 8, 10), generator=g)
    target[0, :3] = 255
    target[2, :, 4:] = 255
    pred[2, :, 7:] = 0  # some background predictions over the ignored band
    args = (pred.to(device), target.to(device))
    if foreground:
        scores = foreground_scores(*args, ignore_index=255, ignored_as_background=True)
        correct, total = _spin_accuracy((pred > 0).long(), (target > 0).long()
                                        .masked_fill(target == 255, 255), 255)
    else:
        scores = segmentation_scores(*args, 7, ignore_index=255, ignored_as_background=True)
        correct, total = _spin_accuracy(pred, target, 255)
    assert total == target.numel()
    assert float(scores.accuracy) == correct / total
    # the per-class counts leave the ignored pixels out, as SPIN's do
    plain = (foreground_scores(*args, ignore_index=255) if foreground else
             segmentation_scores(*args, 7, ignore_index=255))
    torch.testing.assert_close(scores.per_class_f1, plain.per_class_f1, equal_nan=True)
    assert float(scores.accuracy) != float(plain.accuracy)


def test_ignored_pixel_conventions_are_exclusive():
    x = torch.zeros(1, 2, 2, dtype=torch.int64)
    with pytest.raises(ValueError, match="^ignored_as_background, count_ignored_as_correct: "
                                         "expected at most one"):
        segmentation_scores(x, x, 7, ignore_index=255, ignored_as_background=True,
                            count_ignored_as_correct=True)
    with pytest.raises(ValueError, match="expected at most one"):
        SegmentationMetric(ignore_index=255, ignored_as_background=True,
                           count_ignored_as_correct=True)


@pytest.mark.parametrize("ignore", [None, 255])
@pytest.mark.parametrize("ignored_correct", [False, True])
def test_counts_match_pixel_loop(ignore, ignored_correct, device):
    g = torch.Generator().manual_seed(0)
    target = torch.randint(0, 7, (2, 9, 11), generator=g)
    pred = torch.randint(0, 7, (2, 9, 11), generator=g)
    if ignore is not None:
        target[0, :3] = ignore
    counts = segmentation_counts(
        pred.to(device), target.to(device), 7, ignore_index=ignore,
        count_ignored_as_correct=ignored_correct,
    )
    tp, fp, fn, correct, total = loop_counts(pred, target, 7, ignore, ignored_correct)
    assert counts.tp.tolist() == tp and counts.fp.tolist() == fp and counts.fn.tolist() == fn
    assert int(counts.correct) == correct and int(counts.total) == total


def test_convention_f1_mean_includes_background_and_skips_absent_classes():
    target = torch.tensor([[[0, 0, 1, 1], [0, 0, 2, 2]]])
    pred = torch.tensor([[[0, 1, 1, 1], [0, 0, 2, 0]]])
    scores = segmentation_scores(pred, target, num_classes=4)  # class 3 is absent
    bg = 2 * 3 / (2 * 3 + 1 + 1)
    c1 = 2 * 2 / (2 * 2 + 1 + 0)
    c2 = 2 * 1 / (2 * 1 + 0 + 1)
    torch.testing.assert_close(scores.per_class_f1[:3].tolist(), [bg, c1, c2])
    assert math.isnan(float(scores.per_class_f1[3]))
    torch.testing.assert_close(float(scores.f1), (bg + c1 + c2) / 3)
    torch.testing.assert_close(float(scores.accuracy), 6 / 8)


def test_foreground_scores_binarise_parts():
    target = torch.tensor([[[0, 3, 3], [0, 0, 5]]])
    pred = torch.tensor([[[1, 2, 0], [0, 0, 6]]])
    fg = foreground_scores(pred, target)
    # background: tp 2, fp 1, fn 1; foreground: tp 2, fp 1, fn 1
    torch.testing.assert_close(float(fg.f1), 4 / 6)
    torch.testing.assert_close(float(fg.accuracy), 4 / 6)


def test_accumulating_metric_sums_counts_over_batches():
    g = torch.Generator().manual_seed(1)
    preds = [torch.randint(0, 7, (k + 1, 5, 6), generator=g) for k in range(3)]
    targets = [torch.randint(0, 7, (k + 1, 5, 6), generator=g) for k in range(3)]
    for foreground in (False, True):
        metric = SegmentationMetric(foreground=foreground)
        for p, t in zip(preds, targets):
            metric.update(p, t)
        flat_p = torch.cat([p.flatten(0, 1) for p in preds])[None]
        flat_t = torch.cat([t.flatten(0, 1) for t in targets])[None]
        whole = (foreground_scores if foreground else segmentation_scores)(flat_p, flat_t)
        got = metric.compute()
        torch.testing.assert_close(got.accuracy, whole.accuracy)
        torch.testing.assert_close(got.f1, whole.f1)
        metric.reset()
        with pytest.raises(ValueError, match="compute: expected at least one counted pixel"):
            metric.compute()


def test_bad_input():
    labels = torch.zeros(1, 4, 4, dtype=torch.long)
    with pytest.raises(ShapeError, match="target"):
        segmentation_scores(labels, torch.zeros(1, 4, 5, dtype=torch.long))
    with pytest.raises(TypeError, match="pred"):
        segmentation_scores(labels.float(), labels)
    with pytest.raises(ValueError, match="pred"):
        segmentation_scores(labels + 7, labels)
    with pytest.raises(ValueError, match="target"):
        segmentation_scores(labels, labels + 255)
    with pytest.raises(ValueError, match="num_classes"):
        SegmentationMetric(num_classes=3, foreground=True)
