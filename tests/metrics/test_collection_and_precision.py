"""The metrics inside a torchmetrics ``MetricCollection`` and under a half-precision setup.

A collection's compute groups share one state between metrics whose states are equal
after their first update; metrics that accumulate different things must never be
merged, whatever their first batch. ``module.to(dtype)`` and Lightning's
``"16-true"`` / ``"bf16-true"`` precision convert the modules holding a metric: its
float64 sums and int64 counts must survive. References: the per-sample errors in
numpy (float64), and the same metrics updated one by one.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
from lightning_fabric.plugins.precision import HalfPrecision
from torch import nn
from torchmetrics import MetricCollection

from kornia_tpose.metrics import (
    MPJPE,
    NMPJPE,
    PAMPJPE,
    SegmentationAccuracy,
    SegmentationF1,
)
from kornia_tpose.training.lightning.validation import _ValidationErrors

#: The metrics compute each sample's error in the inputs' dtype (float32 here) and sum
#: in float64: a few float32 roundings per sample, bounded by 16 units in the last place.
FLOAT32_REL = 16 * 2.0**-24


def _mean_joint_error_mm(pred: torch.Tensor, target: torch.Tensor, joints=None) -> float:
    """numpy MPJPE without alignment and without a root (mm), over every sample."""
    p, t = pred.double().numpy(), target.double().numpy()
    if joints is not None:
        p, t = p[:, joints], t[:, joints]
    return float(np.linalg.norm(p - t, axis=-1).mean(-1).mean() * 1000.0)


def _joint_batches(seed: int):
    g = torch.Generator().manual_seed(seed)
    empty = (torch.zeros(0, 6, 3), torch.zeros(0, 6, 3))  # a batch without 3D labels
    return [empty] + [(torch.randn(4, 6, 3, generator=g), torch.randn(4, 6, 3, generator=g))
                      for _ in range(3)]


def test_joint_errors_in_a_collection_keep_their_own_results_after_an_empty_first_batch():
    def make():
        return {"mpjpe": MPJPE(), "pa_mpjpe": PAMPJPE(), "n_mpjpe": NMPJPE(),
                "subset": MPJPE(joints=[0, 1, 2])}

    collection, alone = MetricCollection(make()), make()
    batches = _joint_batches(0)
    for pred, target in batches:
        collection.update(pred, target)
        for metric in alone.values():
            metric.update(pred, target)
    got = collection.compute()
    assert len(collection.compute_groups) == 4
    for name, metric in alone.items():
        assert float(got[name]) == float(metric.compute()), name
    pred = torch.cat([p for p, _ in batches])
    target = torch.cat([t for _, t in batches])
    assert float(got["mpjpe"]) == pytest.approx(_mean_joint_error_mm(pred, target),
                                                rel=FLOAT32_REL)
    assert float(got["subset"]) == pytest.approx(
        _mean_joint_error_mm(pred, target, [0, 1, 2]), rel=FLOAT32_REL)
    assert float(got["pa_mpjpe"]) < float(got["n_mpjpe"]) < float(got["mpjpe"])


def test_segmentation_scores_of_other_ignore_rules_are_not_merged():
    g = torch.Generator().manual_seed(1)

    def make():
        return {"spin": SegmentationAccuracy(ignore_index=255, ignored_as_background=True),
                "strict": SegmentationAccuracy(ignore_index=255)}

    collection, alone = MetricCollection(make()), make()
    first = (torch.randint(0, 7, (2, 8, 8), generator=g),
             torch.randint(0, 7, (2, 8, 8), generator=g))
    target = torch.randint(0, 7, (2, 8, 8), generator=g)
    target[:, :3] = 255  # the second batch has ignored pixels, the first none
    second = torch.randint(0, 7, (2, 8, 8), generator=g), target
    for pred, target in (first, second):
        collection.update(pred, target)
        for metric in alone.values():
            metric.update(pred, target)
    got = collection.compute()
    expected = {name: float(metric.compute()) for name, metric in alone.items()}
    assert expected["spin"] != expected["strict"]
    assert {name: float(value) for name, value in got.items()} == expected


def test_scores_of_the_same_counts_still_share_one_compute_group():
    g = torch.Generator().manual_seed(2)
    collection = MetricCollection({"accuracy": SegmentationAccuracy(num_classes=3),
                                   "f1": SegmentationF1(num_classes=3)})
    accuracy, f1 = SegmentationAccuracy(num_classes=3), SegmentationF1(num_classes=3)
    for _ in range(2):
        pred = torch.randint(0, 3, (2, 5, 5), generator=g)
        target = torch.randint(0, 3, (2, 5, 5), generator=g)
        collection.update(pred, target)
        accuracy.update(pred, target)
        f1.update(pred, target)
    assert list(collection.compute_groups.values()) == [["accuracy", "f1"]]
    got = collection.compute()
    assert float(got["accuracy"]) == float(accuracy.compute())
    assert float(got["f1"]) == float(f1.compute())
    assert "update_key" not in accuracy.state_dict()


def _half_to(dtype):
    return lambda module: module.to(dtype)


def _lightning(precision):
    return lambda module: HalfPrecision(precision).convert_module(module)


@pytest.mark.parametrize("convert", [
    pytest.param(_half_to(torch.float16), id="to(float16)"),
    pytest.param(_half_to(torch.bfloat16), id="to(bfloat16)"),
    pytest.param(_lightning("16-true"), id="lightning 16-true"),
    pytest.param(_lightning("bf16-true"), id="lightning bf16-true"),
])
def test_the_state_keeps_float64_sums_and_int64_counts_through_a_dtype_conversion(convert):
    holder = nn.Module()
    holder.metric = MPJPE()
    holder.counts = SegmentationAccuracy(num_classes=3)
    holder.validation = _ValidationErrors()  # TexturePoseModule's
    convert(holder)
    metric = holder.metric
    assert (metric.total.dtype, metric.count.dtype) == (torch.float64, torch.int64)
    assert holder.counts.total.dtype == torch.int64
    assert holder.validation.mpjpe.dtype == torch.float64
    # 3000 samples of 1732.05 mm: a float16 sum overflows, a bfloat16 one rounds away
    pred = torch.zeros(100, 2, 3)
    target = torch.ones(100, 2, 3)
    for _ in range(30):
        metric.update(pred, target)
    assert int(metric.count) == 3000
    assert float(metric.compute()) == pytest.approx(_mean_joint_error_mm(pred, target),
                                                    rel=FLOAT32_REL)
    metric.reset()
    assert (metric.total.dtype, metric.count.dtype) == (torch.float64, torch.int64)
