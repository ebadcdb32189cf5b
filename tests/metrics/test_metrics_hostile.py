"""Empty, degenerate and non-finite inputs of the metrics (issue 14)."""

import math

import pytest
import torch

from kornia_tpose.core.check import ShapeError, ValueCheckError
from kornia_tpose.metrics import (
    MPJPE,
    NMPJPE,
    PAMPJPE,
    SegmentationMetric,
    foreground_scores,
    mpjpe,
    n_mpjpe,
    pa_mpjpe,
    procrustes_align,
    segmentation_scores,
)

ERRORS = [mpjpe, pa_mpjpe, n_mpjpe]


@pytest.mark.parametrize("fn", ERRORS)
def test_empty_batch_is_an_error_for_the_mean(fn):
    empty = torch.zeros(0, 14, 3)
    with pytest.raises(ShapeError, match=r"^pred: expected at least one sample \(B >= 1\)"):
        fn(empty, empty)
    assert fn(empty, empty, reduction="none").shape == (0,)


@pytest.mark.parametrize("fn", ERRORS)
def test_no_joint_is_an_error(fn):
    x = torch.rand(2, 14, 3)
    with pytest.raises(ValueError, match=r"^joints: expected a non-empty joint subset"):
        fn(x, x, joints=[])
    with pytest.raises(ValueError, match=r"^joints: expected joint indices in \[0, 14\)"):
        fn(x, x, joints=[0, 14])
    with pytest.raises(ShapeError, match=r"^pred: expected at least one joint"):
        fn(torch.rand(2, 0, 3), torch.rand(2, 0, 3))


@pytest.mark.parametrize("fn", ERRORS)
@pytest.mark.parametrize("which", ["pred", "target"])
@pytest.mark.parametrize("value", [math.nan, math.inf])
def test_non_finite_joints_are_refused(fn, which, value):
    x, y = torch.rand(2, 14, 3), torch.rand(2, 14, 3)
    (x if which == "pred" else y)[1, 3, 0] = value
    with pytest.raises(ValueCheckError, match=rf"^{which}: expected finite values"):
        fn(x, y)


@pytest.mark.parametrize("cls", [MPJPE, PAMPJPE, NMPJPE])
def test_compute_before_any_sample_is_an_error(cls):
    metric = cls()
    with pytest.raises(ValueError, match=rf"^{cls.__name__}.compute: expected at least one"):
        metric.compute()
    metric.update(torch.zeros(0, 5, 3), torch.zeros(0, 5, 3))  # an empty batch adds nothing
    with pytest.raises(ValueError, match="expected at least one sample"):
        metric.compute()
    metric.update(torch.zeros(1, 5, 3), torch.zeros(1, 5, 3))
    assert float(metric.compute()) == 0.0


@pytest.mark.parametrize("score", [
    lambda p, t: segmentation_scores(p, t, 7),
    lambda p, t: foreground_scores(p, t),
])
@pytest.mark.parametrize("shape", [(0, 4, 4), (2, 0, 4), (2, 4, 0)])
def test_segmentation_of_no_pixel_is_an_error(score, shape):
    labels = torch.zeros(shape, dtype=torch.int64)
    with pytest.raises(ValueError, match=r"^counts: expected at least one counted pixel"):
        score(labels, labels)


def test_segmentation_with_every_pixel_ignored_is_an_error():
    pred, target = torch.zeros(1, 3, 3, dtype=torch.int64), torch.full((1, 3, 3), 255)
    with pytest.raises(ValueError, match=r"every target pixel is ignore_index"):
        segmentation_scores(pred, target, 7, ignore_index=255)
    # counted as correct, the ignored pixels are pixels for the accuracy; no class is
    # counted for the F1: NaN, with a warning
    with pytest.warns(UserWarning, match="every target pixel is ignore_index.*F1 is undefined"):
        scores = segmentation_scores(pred, target, 7, ignore_index=255,
                                     count_ignored_as_correct=True)
    assert float(scores.accuracy) == 1.0
    assert math.isnan(float(scores.f1)) and bool(scores.per_class_f1.isnan().all())


def test_segmentation_metric_compute_before_update_is_an_error():
    metric = SegmentationMetric()
    with pytest.raises(ValueError, match=r"^SegmentationMetric.compute: expected at least"):
        metric.compute()
    metric.update(torch.zeros(1, 2, 2, dtype=torch.int64), torch.zeros(1, 2, 2, dtype=torch.int64))
    assert float(metric.compute().accuracy) == 1.0


SYMMETRIC = torch.tensor([[1.0, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]])
LINE = torch.arange(6.0)[:, None] * torch.tensor([1.0, 2.0, 3.0])
RANDOM = torch.randn(6, 3, generator=torch.Generator().manual_seed(0))

DEGENERATE = {  # (source, target)
    "collapsed target": (RANDOM, torch.full((6, 3), 0.2)),
    "collapsed source": (torch.full((6, 3), 0.2), RANDOM),
    "both collapsed": (torch.ones(6, 3), torch.zeros(6, 3)),
    "symmetric, equal": (SYMMETRIC, SYMMETRIC),
    "symmetric, scaled": (2 * SYMMETRIC, SYMMETRIC),
    "collinear": (LINE, LINE),
    "collinear target": (RANDOM, LINE),
    "planar": (RANDOM, RANDOM * torch.tensor([1.0, 1.0, 0.0])),
}


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("case", DEGENERATE)
def test_degenerate_procrustes_has_finite_values_and_gradients(case, dtype):
    source, target = (t.to(dtype)[None] for t in DEGENERATE[case])
    x = source.clone().requires_grad_(True)
    result = procrustes_align(x, target)
    for value in (result.aligned, result.scale, result.rotation, result.translation):
        assert value.isfinite().all()
    det = torch.linalg.det(result.rotation.double())
    torch.testing.assert_close(det, torch.ones_like(det), atol=1e-5, rtol=0)
    result.aligned.square().sum().backward()
    assert x.grad.isfinite().all()
    x.grad = None
    pa_mpjpe(x, target).backward()
    assert x.grad.isfinite().all()
    if "collapsed" in case and "target" in case or case == "both collapsed":
        assert float(result.scale.detach()) == 0.0  # every point lands on the target's centroid


def test_collapsed_target_error_is_the_distance_to_its_point():
    x = RANDOM[None].double()
    target = torch.full((1, 6, 3), 0.2, dtype=torch.float64)
    assert float(pa_mpjpe(x, target)) < 1e-9
