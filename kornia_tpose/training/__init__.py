"""Training integration: dataset protocol, group-aware sampling, Lightning module, demo.

:class:`~kornia_tpose.training.module.TexturePoseModule` needs the ``train`` extra
(pytorch-lightning); it is imported on first access so that the rest of this package
works without it.
"""

from kornia_tpose.training.dataset import PoseBatch, PoseSample, SampleListDataset, collate_samples
from kornia_tpose.training.sampler import GroupBatchSampler

__all__ = [
    "GroupBatchSampler",
    "PoseBatch",
    "PoseSample",
    "SampleListDataset",
    "collate_samples",
]
