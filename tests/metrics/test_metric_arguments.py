"""Bad arguments of the metrics: label dtypes, num_classes, ignore_index, root, joints.

Each bad value gets an error that names the argument and says what came; the values
that are accepted give what a plain loop over the pixels or joints gives.
"""

import math
import re

import numpy as np
import pytest
import torch

from kornia_tpose.metrics import (
    MPJPE,
    NMPJPE,
    PAMPJPE,
    SegmentationAccuracy,
    SegmentationF1,
    SegmentationMetric,
    center_on_root,
    foreground_scores,
    mpjpe,
    n_mpjpe,
    pa_mpjpe,
    segmentation_counts,
    segmentation_scores,
)
from tests.metrics.pixel_loops import loop_counts

SEGMENTATION_CLASSES = [SegmentationMetric, SegmentationAccuracy, SegmentationF1]
JOINT_ERRORS = [mpjpe, pa_mpjpe, n_mpjpe]
JOINT_CLASSES = [MPJPE, PAMPJPE, NMPJPE]


# ---- references ------------------------------------------------------------------------


def _as_lists(counts):
    return (counts.tp.tolist(), counts.fp.tolist(), counts.fn.tolist(), int(counts.correct),
            int(counts.total))


def _loop_accuracy(pred, target, ignore=None):
    pairs = [(p, t) for p_img, t_img in zip(pred.tolist(), target.tolist())
             for p_row, t_row in zip(p_img, t_img) for p, t in zip(p_row, t_row)
             if ignore is None or t != ignore]
    return sum(p == t for p, t in pairs) / len(pairs)


# ---- 1. label dtypes -------------------------------------------------------------------

# (dtype, num_classes, ignore_index): the largest code target * C + pred is beyond the
# dtype's range for every dtype but int32 / int64 (their overflow would need C > 46340).
DTYPE_CASES = [
    (torch.uint8, 20, 255),
    (torch.int8, 20, -1),
    (torch.int8, 12, None),
    (torch.int16, 200, -7),
    (torch.int32, 30, 99),
    (torch.int64, 30, None),
]


@pytest.mark.parametrize(("dtype", "classes", "ignore"), DTYPE_CASES)
def test_every_integer_dtype_counts_like_the_pixel_loop(dtype, classes, ignore):
    g = torch.Generator().manual_seed(classes)
    target = torch.randint(0, classes, (2, 7, 9), generator=g)
    pred = torch.randint(0, classes, (2, 7, 9), generator=g)
    target[0, 0, :] = classes - 1  # the largest code, (C - 1) * C + (C - 1), occurs
    pred[0, 0, :] = classes - 1
    if ignore is not None:
        target[1, :2] = ignore
    expected = loop_counts(pred, target, classes, ignore)
    narrow = segmentation_counts(pred.to(dtype), target.to(dtype), classes, ignore_index=ignore)
    wide = segmentation_counts(pred, target, classes, ignore_index=ignore)
    assert _as_lists(narrow) == expected
    assert _as_lists(wide) == expected
    scores = segmentation_scores(pred.to(dtype), target.to(dtype), classes, ignore_index=ignore)
    assert float(scores.accuracy) == _loop_accuracy(pred, target, ignore)


@pytest.mark.parametrize("dtype", [torch.uint8, torch.int8, torch.int16])
def test_the_reported_uint8_case_is_exact(dtype):
    labels = torch.full((1, 1, 1), 19, dtype=dtype)
    assert float(segmentation_scores(labels, labels, num_classes=20).accuracy) == 1.0
    metric = SegmentationAccuracy(num_classes=20)
    metric.update(labels, labels)
    assert float(metric.compute()) == 1.0


def test_an_ignore_index_beyond_the_label_dtype_does_not_wrap():
    # uint8 compared with 256 or -1 would wrap to 0 or 255
    target = torch.tensor([[[0, 1], [1, 0]]], dtype=torch.uint8)
    pred = torch.tensor([[[0, 1], [0, 0]]], dtype=torch.uint8)
    counts = segmentation_counts(pred, target, 2, ignore_index=256)
    assert _as_lists(counts) == loop_counts(pred, target, 2)  # nothing ignored
    with pytest.raises(ValueError, match=r"^target: expected labels in \[0, 2\) or -1 "
                                         r"\(ignored\), got \[0, 255\]"):
        segmentation_scores(pred, target.masked_fill(target == 1, 255), 2, ignore_index=-1)


def test_foreground_scores_of_narrow_dtypes_equal_int64():
    g = torch.Generator().manual_seed(5)
    target = torch.randint(0, 7, (2, 6, 6), generator=g)
    pred = torch.randint(0, 7, (2, 6, 6), generator=g)
    target[0, :2] = 255
    wide = foreground_scores(pred, target, ignore_index=255)
    narrow = foreground_scores(pred.to(torch.uint8), target.to(torch.uint8), ignore_index=255)
    assert float(narrow.accuracy) == float(wide.accuracy)
    assert float(narrow.accuracy) == _loop_accuracy((pred > 0).long(), (target > 0).long()
                                                    .masked_fill(target == 255, 255), 255)


# ---- 2. foreground labels are checked before they are thresholded ---------------------


def _foreground_score_fns():
    def metric(pred, target, **kwargs):
        m = SegmentationMetric(foreground=True, **kwargs)
        m.update(pred, target)
        return m.compute()

    return [foreground_scores, metric]


@pytest.mark.parametrize("score", _foreground_score_fns())
@pytest.mark.parametrize("which", ["pred", "target"])
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64, torch.bool])
def test_foreground_refuses_labels_that_are_not_integers(score, which, dtype):
    good = torch.tensor([[[0, 1], [0, 2]]])
    bad = torch.tensor([[[0.1, 1], [0, 2]]]).to(dtype)
    args = (bad, good) if which == "pred" else (good, bad)
    with pytest.raises(TypeError, match=rf"^{which}: expected an integer label image, got "
                                        rf"{dtype}"):
        score(*args)


@pytest.mark.parametrize("score", _foreground_score_fns())
def test_foreground_refuses_negative_labels(score):
    good = torch.tensor([[[0, 1], [0, 2]]])
    bad = torch.tensor([[[0, -1], [0, 2]]])
    with pytest.raises(ValueError, match=r"^pred: expected labels >= 0 \(0 the background, "
                                         r"> 0 the foreground\), got \[-1, 2\]"):
        score(bad, good)
    with pytest.raises(ValueError, match=r"^target: expected labels >= 0 .* or 255 "
                                         r"\(ignored\), got \[-1, 2\]"):
        score(good, bad, ignore_index=255)
    # a negative ignore_index marks the negative target labels as ignored
    scores = score(good, bad, ignore_index=-1)
    pairs = [(int(p > 0), int(t > 0)) for p, t in zip(good.flatten().tolist(),
                                                      bad.flatten().tolist()) if t != -1]
    assert len(pairs) == 3
    assert float(scores.accuracy) == sum(p == t for p, t in pairs) / len(pairs)


@pytest.mark.parametrize("score", _foreground_score_fns())
@pytest.mark.parametrize("ignore", [0, 1, 2])
def test_foreground_ignore_index_ignores_that_label_only(score, ignore):
    g = torch.Generator().manual_seed(ignore)
    target = torch.randint(0, 7, (2, 6, 7), generator=g)
    pred = torch.randint(0, 7, (2, 6, 7), generator=g)
    scores = score(pred, target, ignore_index=ignore)
    # the loop: pixels whose target is `ignore` left out, the others binarised
    pairs = [(int(p > 0), int(t > 0)) for p, t in zip(pred.flatten().tolist(),
                                                      target.flatten().tolist()) if t != ignore]
    assert float(scores.accuracy) == sum(p == t for p, t in pairs) / len(pairs)
    f1 = []
    for c in (0, 1):
        tp = sum(p == t == c for p, t in pairs)
        fp = sum(p == c != t for p, t in pairs)
        fn = sum(t == c != p for p, t in pairs)
        if 2 * tp + fp + fn:
            f1.append(2 * tp / (2 * tp + fp + fn))
    assert math.isclose(float(scores.f1), sum(f1) / len(f1), rel_tol=1e-12)


# ---- 3. num_classes and ignore_index ---------------------------------------------------

BAD_NUM_CLASSES = [7.0, 7.5, True, "7", None, 1, 0, -3, np.float64(7.0), torch.tensor(7)]


@pytest.mark.parametrize("value", BAD_NUM_CLASSES, ids=repr)
def test_num_classes_must_be_an_int_of_two_or_more(value):
    labels = torch.zeros(1, 2, 2, dtype=torch.int64)
    message = rf"^num_classes: expected an int >= 2 \(background and one class\), got " \
              rf"{re.escape(repr(value))}$"
    with pytest.raises(ValueError, match=message):
        segmentation_scores(labels, labels, value)
    with pytest.raises(ValueError, match=message):
        segmentation_counts(labels, labels, num_classes=value)
    for cls in SEGMENTATION_CLASSES:
        with pytest.raises(ValueError, match=message):
            cls(value)


def test_num_classes_may_be_a_numpy_integer():
    g = torch.Generator().manual_seed(2)
    pred, target = (torch.randint(0, 5, (2, 4, 4), generator=g) for _ in range(2))
    assert _as_lists(segmentation_counts(pred, target, np.int64(5))) == loop_counts(
        pred, target, 5)
    metric = SegmentationF1(np.int32(5))
    metric.update(pred, target)
    torch.testing.assert_close(metric.compute(), segmentation_scores(pred, target, 5).f1)


BAD_IGNORE_INDEX = ["x", 2.0, True, [255], 2**63, torch.tensor(255)]


@pytest.mark.parametrize("value", BAD_IGNORE_INDEX, ids=repr)
def test_ignore_index_must_be_an_int_or_none(value):
    labels = torch.zeros(1, 2, 2, dtype=torch.int64)
    message = rf"^ignore_index: expected an int \(a target label to ignore\) or None, got " \
              rf"{re.escape(repr(value))}$"
    with pytest.raises(ValueError, match=message):
        segmentation_scores(labels, labels, 7, ignore_index=value)
    with pytest.raises(ValueError, match=message):
        foreground_scores(labels, labels, ignore_index=value)
    for cls in SEGMENTATION_CLASSES:
        with pytest.raises(ValueError, match=message):
            cls(ignore_index=value)
        with pytest.raises(ValueError, match=message):
            cls(foreground=True, ignore_index=value)


def test_ignore_index_may_be_a_numpy_integer():
    target = torch.tensor([[[0, 255], [1, 2]]])
    pred = torch.tensor([[[0, 1], [1, 1]]])
    counts = segmentation_counts(pred, target, 3, ignore_index=np.int64(255))
    assert _as_lists(counts) == loop_counts(pred, target, 3, 255)


# ---- 4. root and joints ----------------------------------------------------------------


def _centred_error_loop(pred, target, root):
    """MPJPE (mm) centred on the mean of the `root` joints, joint by joint."""
    total = 0.0
    for x, y in zip(pred.tolist(), target.tolist()):
        cx = [sum(x[r][d] for r in root) / len(root) for d in range(3)]
        cy = [sum(y[r][d] for r in root) / len(root) for d in range(3)]
        total += sum(math.dist([a - c for a, c in zip(xj, cx)], [b - c for b, c in zip(yj, cy)])
                     for xj, yj in zip(x, y)) / len(x)
    return 1000.0 * total / len(pred)


BAD_ROOTS = [True, False, np.True_, torch.tensor(True), 1.0, 2.5, "0", [], (), (0, 1.5),
             (True, 1), [0, None], 1 + 0j, {"a": 1}]


@pytest.mark.parametrize("root", BAD_ROOTS, ids=repr)
def test_a_root_of_another_type_is_refused_naming_root(root):
    x = torch.rand(2, 5, 3, dtype=torch.float64)
    message = rf"^root: expected a joint index \(an int, not a bool\), a non-empty sequence " \
              rf"of joint indices or None, got {re.escape(repr(root))}$"
    for fn in JOINT_ERRORS:
        with pytest.raises(ValueError, match=message):
            fn(x, x, root=root)
    with pytest.raises(ValueError, match=message):
        center_on_root(x, root)
    for cls in JOINT_CLASSES:  # refused at construction: no batch needed
        with pytest.raises(ValueError, match=message):
            cls(root=root)


@pytest.mark.parametrize(("root", "as_list"), [
    (np.int64(2), [2]),
    (np.int32(-1), [4]),
    (-1, [4]),
    ([np.int64(1), 3], [1, 3]),
    (np.array([1, 3]), [1, 3]),
    (range(0, 5, 2), [0, 2, 4]),
    ((2,), [2]),
])
def test_accepted_roots_centre_like_the_loop(root, as_list):
    g = torch.Generator().manual_seed(7)
    pred = torch.randn(3, 5, 3, generator=g, dtype=torch.float64)
    target = torch.randn(3, 5, 3, generator=g, dtype=torch.float64)
    expected = _centred_error_loop(pred, target, as_list)
    assert math.isclose(float(mpjpe(pred, target, root=root)), expected, rel_tol=1e-12)
    metric = MPJPE(root=root)
    metric.update(pred, target)
    assert math.isclose(float(metric.compute()), expected, rel_tol=1e-12)


@pytest.mark.parametrize("cls", JOINT_CLASSES)
def test_metric_root_range_is_checked_when_the_joints_arrive(cls):
    metric = cls(root=99)  # a valid type: the range needs the joints
    with pytest.raises(ValueError, match=r"^root: expected joint indices in \[0, 17\), got 99$"):
        metric.update(torch.zeros(2, 17, 3), torch.zeros(2, 17, 3))
    metric = cls(root=(2, 30))
    with pytest.raises(ValueError, match=r"^root: expected joint indices in \[0, 14\), "
                                         r"got \(2, 30\)$"):
        metric.update(torch.zeros(2, 14, 3), torch.zeros(2, 14, 3))


@pytest.mark.parametrize("joints", [[True, 1], [0, 1.0], 5, "01", [None]], ids=repr)
def test_joints_of_another_type_are_refused(joints):
    x = torch.rand(2, 5, 3, dtype=torch.float64)
    for fn in JOINT_ERRORS:
        with pytest.raises(TypeError, match=r"^joints: expected a sequence of int joint "
                                            r"indices \(not bools\), got "):
            fn(x, x, joints=joints)
    for cls in JOINT_CLASSES:
        with pytest.raises(TypeError, match=r"^joints: expected a sequence of int joint"):
            cls(joints=joints)


@pytest.mark.parametrize("cls", JOINT_CLASSES)
def test_an_empty_joint_subset_is_refused_at_construction(cls):
    with pytest.raises(ValueError, match=r"^joints: expected a non-empty joint subset"):
        cls(joints=[])


def test_numpy_joint_subsets_are_the_listed_joints():
    g = torch.Generator().manual_seed(8)
    pred = torch.randn(2, 6, 3, generator=g, dtype=torch.float64)
    target = torch.randn(2, 6, 3, generator=g, dtype=torch.float64)
    expected = mpjpe(pred[:, [4, 1]], target[:, [4, 1]])
    torch.testing.assert_close(mpjpe(pred, target, joints=np.array([4, 1])), expected)
    metric = MPJPE(joints=(np.int64(4), 1))
    metric.update(pred, target)
    torch.testing.assert_close(metric.compute().to(expected.dtype), expected)


# ---- 6. very large and very small coordinates ------------------------------------------


def _umeyama_np(x, y):
    """Similarity Procrustes of one sample in numpy float64 (Umeyama 1991)."""
    mx, my = x.mean(0), y.mean(0)
    xc, yc = x - mx, y - my
    u, d, vh = np.linalg.svd(yc.T @ xc / len(x))
    fix = np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vh))])
    rot = u @ fix @ vh
    scale = np.trace(np.diag(d) @ fix) / (xc * xc).sum() * len(x)
    return scale * x @ rot.T + (my - scale * rot @ mx)


def _errors_np(pred, target, alignment):
    out = []
    for x, y in zip(pred.astype(np.float64), target.astype(np.float64)):
        if alignment == "procrustes":
            x = _umeyama_np(x, y)
        elif alignment == "scale":
            x = x * (x * y).sum() / (x * x).sum()
        out.append(1000.0 * np.mean(np.sqrt(((x - y) ** 2).sum(-1))))
    return np.array(out)


@pytest.mark.parametrize("scale", [1e20, 1e-20, 1e30, 1e-30])
@pytest.mark.parametrize(("fn", "alignment"), [(mpjpe, "none"), (pa_mpjpe, "procrustes"),
                                               (n_mpjpe, "scale")])
def test_float32_joints_of_extreme_magnitude_give_the_float64_error(scale, fn, alignment):
    # squares of 1e20 overflow float32 (the SVD of an infinite covariance failed, the
    # N-MPJPE scale was inf / inf); squares of 1e-30 underflow to 0
    g = torch.Generator().manual_seed(9)
    pred = torch.randn(3, 8, 3, generator=g) * scale
    target = torch.randn(3, 8, 3, generator=g) * scale
    target[0] = 1.5 * pred[0] + 0.1 * target[0]  # one nearly aligned sample
    got = fn(pred, target, reduction="none")
    assert got.dtype == torch.float32 and bool(got.isfinite().all())
    expected = _errors_np(pred.numpy(), target.numpy(), alignment)
    np.testing.assert_allclose(got.double().numpy(), expected, rtol=1e-4)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_joint_errors_scale_exactly_with_a_power_of_two(dtype):
    # dividing by powers of two inside the metrics is exact: a power-of-two change of
    # units scales the errors exactly, bit for bit
    g = torch.Generator().manual_seed(10)
    pred = torch.randn(4, 9, 3, generator=g, dtype=dtype)
    target = torch.randn(4, 9, 3, generator=g, dtype=dtype) * 0.7
    for fn in JOINT_ERRORS:
        base = fn(pred, target, reduction="none")
        for k in (-40, -3, 5, 60):
            assert torch.equal(fn(pred * 2.0**k, target * 2.0**k, reduction="none"),
                               base * 2.0**k)
