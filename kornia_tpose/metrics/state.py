"""The base of the library's torchmetrics metrics: accumulators of a fixed precision."""

from __future__ import annotations

import torch
from torchmetrics import Metric

__all__ = ["ExactStateMetric"]


class ExactStateMetric(Metric):
    """A :class:`torchmetrics.Metric` whose state keeps the dtypes it was created with.

    The joint errors accumulate a float64 sum and an int64 count, the segmentation
    scores int64 pixel counts, whatever the inputs' dtype. torchmetrics'
    :meth:`~torchmetrics.Metric.set_dtype` would cast them all (to float16 under a
    half-precision setup: the count stops being exact at 2048 samples and the sum
    overflows at 65504 mm), so here it leaves the state as it is; the inputs of any
    floating dtype are accumulated in the state's precision.
    """

    def set_dtype(self, dst_type: str | torch.dtype) -> ExactStateMetric:
        """Keep the state's dtypes (see the class); returns the metric."""
        return self
