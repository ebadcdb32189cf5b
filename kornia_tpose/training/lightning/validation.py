"""The validation's scores of :class:`~kornia_tpose.training.lightning.module.TexturePoseModule`."""

from __future__ import annotations

import torch

from kornia_tpose.metrics.state import ExactStateMetric

__all__: list[str] = []


class _ValidationErrors(ExactStateMetric):
    """The validation's MPJPE and PA-MPJPE (mm), summed over the samples scored.

    Its state, float64 sums of the per-sample errors and the int64 number of samples,
    is summed over the processes (``dist_reduce_fx="sum"``) by :meth:`scores`, so
    that every process gets the means over all the processes' samples (a process that
    scored none adds zeros), whatever their numbers per process. It takes the per-sample
    errors of :func:`~kornia_tpose.metrics.mpjpe.mpjpe` and
    :func:`~kornia_tpose.metrics.mpjpe.pa_mpjpe` (with ``confidence``: each sample on
    its joints of positive confidence) rather than being an
    :class:`~kornia_tpose.metrics.MPJPE` and a :class:`~kornia_tpose.metrics.PAMPJPE`,
    so that both sums are reduced in one collective, and a validation in which no
    process scored a sample gives ``{}`` (logs nothing) where their ``compute`` raises.
    """

    is_differentiable = False
    higher_is_better = False
    full_state_update = False

    mpjpe: torch.Tensor
    pa_mpjpe: torch.Tensor
    count: torch.Tensor

    def __init__(self) -> None:
        super().__init__()
        for name in ("mpjpe", "pa_mpjpe"):
            self.add_state(name, torch.zeros((), dtype=torch.float64), dist_reduce_fx="sum")
        self.add_state("count", torch.zeros((), dtype=torch.int64), dist_reduce_fx="sum")

    def update(self, errors: torch.Tensor, aligned: torch.Tensor) -> None:
        """Add ``(N,)`` per-sample MPJPE and PA-MPJPE (mm) of ``N`` samples."""
        self.mpjpe += errors.detach().sum(dtype=torch.float64)
        self.pa_mpjpe += aligned.detach().sum(dtype=torch.float64)
        self.count += errors.shape[0]

    def _means(self) -> dict[str, torch.Tensor]:
        count = int(self.count)
        if count == 0:
            return {}
        return {"mpjpe": self.mpjpe / count, "pa_mpjpe": self.pa_mpjpe / count}

    def compute(self) -> dict[str, torch.Tensor]:
        """``{"mpjpe", "pa_mpjpe"}``: the means (mm); ``{}`` before any sample."""
        return self._means()

    def scores(self) -> dict[str, torch.Tensor]:
        """:meth:`compute` over every process's samples (a collective under DDP).

        Every process must call it; it takes part in the sum whatever it holds, and
        keeps its own state (as :meth:`compute` does, without its warning on a
        process that saw no sample).
        """
        with self.sync_context(dist_sync_fn=self.dist_sync_fn,
                               process_group=self.process_group):
            return self._means()
