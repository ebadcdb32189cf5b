"""The base of the library's torchmetrics metrics: accumulators of a fixed precision."""

from __future__ import annotations

import hashlib
from collections.abc import Callable

import torch
from torchmetrics import Metric

__all__ = ["ExactStateMetric"]


def _keep_dtype(fn: Callable[[torch.Tensor], torch.Tensor], value):
    """``fn(value)`` (a tensor or a list of them) with ``value``'s dtype kept.

    Where ``fn`` would change the dtype (``.to(torch.float16)``), the result is
    ``value`` moved to the device ``fn`` chose, from ``value`` itself, so that no
    precision is lost on the way.
    """
    if isinstance(value, list):
        return [_keep_dtype(fn, item) for item in value]
    moved = fn(value)
    if moved.dtype == value.dtype:
        return moved
    return value.to(device=moved.device)


class ExactStateMetric(Metric):
    """A :class:`torchmetrics.Metric` whose state keeps the dtypes it was created with.

    The joint errors accumulate a float64 sum and an int64 count, the segmentation
    scores int64 pixel counts, whatever the inputs' dtype. torchmetrics'
    :meth:`~torchmetrics.Metric.set_dtype` and ``metric.to(dtype)`` would cast them
    (``.to(torch.float16)``, or Lightning's ``precision="16-true"`` / ``"bf16-true"``,
    which converts the module holding the metric: the count stops being exact at 2048
    samples and a float16 sum of millimetres overflows at 65504), so here the state
    keeps its dtypes, moving only to the device asked for; the inputs of any floating
    dtype are accumulated in the state's precision.

    Subclasses name what their ``update`` depends on with ``_add_update_key``, so
    that a ``torchmetrics.MetricCollection`` shares state (its "compute groups") only
    between metrics that accumulate the same thing.
    """

    #: True while :meth:`forward` computes the value of its batch alone.
    _forwarding = False

    def forward(self, *args, **kwargs):  # noqa: ANN201 (torchmetrics')
        """Add the batch to the state and return the batch's own value (torchmetrics').

        A batch that adds nothing (no sample, no counted pixel), which ``update``
        accepts, has no value of its own: its value is NaN and the state is kept as
        it was. (torchmetrics computes the batch's value on a state reset for the
        batch; had that raised, as ``compute`` of an empty state does, the state
        accumulated before would have been lost.)

        Args:
            args: ``update``'s arguments.
            kwargs: ``update``'s keyword arguments.

        Returns:
            What ``compute`` returns for the batch alone, NaN for an empty one.
        """
        self._forwarding = True
        try:
            return super().forward(*args, **kwargs)
        finally:
            self._forwarding = False

    def set_dtype(self, dst_type: str | torch.dtype) -> ExactStateMetric:
        """Keep the state's dtypes (see the class); returns the metric.

        Args:
            dst_type: the dtype asked for, ignored.
        """
        return self

    def _apply(self, fn: Callable, exclude_state=()):  # noqa: ANN202
        """Apply ``fn`` as torchmetrics does, the states' (and their defaults') dtypes kept."""
        names = [name for name in self._defaults if name not in exclude_state]
        this = super()._apply(fn, exclude_state=(*exclude_state, *names))
        for name in names:
            this._defaults[name] = _keep_dtype(fn, this._defaults[name])
            setattr(this, name, _keep_dtype(fn, getattr(this, name)))
        return this

    def _load_from_state_dict(self, state_dict: dict, prefix: str, *args: object) -> None:
        """Load a state (torch's hook), refusing one accumulated with other settings.

        A state saved with ``persistent(True)`` carries the update key (see
        :meth:`_add_update_key`): the state of a ``PAMPJPE(joints=[0, 1])`` is no state
        of a ``PAMPJPE()``, whose :meth:`compute` would otherwise mix the two. The
        refusal is one of torch's ``load_state_dict`` errors (a ``RuntimeError`` that
        lists them), and nothing of this metric's state is loaded.
        """
        error_msgs = args[-1]
        key = state_dict.get(prefix + "update_key")
        own = getattr(self, "update_key", None)
        if key is not None and own is not None and not (
            isinstance(key, torch.Tensor) and key.shape == own.shape
            and torch.equal(key.to(own.device), own)
        ):
            error_msgs.append(
                f"{prefix}update_key: expected the state of a metric with this one's "
                f"settings ({self!r}), got the state of a metric with other settings (its "
                "update_key differs: another metric, alignment, joint subset, root, or "
                "ignored label); load it into a metric built as the one that saved it")
            return
        super()._load_from_state_dict(state_dict, prefix, *args)

    def _add_update_key(self, *settings: object) -> None:
        """Tell ``MetricCollection`` which metrics accumulate the same state.

        A collection's compute groups merge metrics whose states are equal after their
        first update, and from then on update one state for all: metrics whose states
        only happened to be equal then (an empty first batch, a first batch without an
        ignored pixel) would get each other's results. The key, the ``update`` method
        and ``settings`` (what it depends on: the alignment, the joints, the ignored
        label, ...), is kept as a state that never changes, so only metrics with the
        same key can be merged (an MPJPE with an MPJPE of the same joints, a
        segmentation F1 with the accuracy of the same counts). It is not in
        ``state_dict`` unless ``metric.persistent(True)`` puts every state there.
        """
        text = repr((type(self).update.__qualname__, settings))
        digest = hashlib.sha256(text.encode()).digest()[:16]
        # 16 small integers: torchmetrics compares states with allclose, which a single
        # large integer would pass for a near neighbour
        self.add_state("update_key", torch.tensor(list(digest), dtype=torch.int64),
                       dist_reduce_fx="max", persistent=False)
