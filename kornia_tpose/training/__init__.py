"""Training integration: dataset protocol, group-aware sampling, fitting, Lightning, demo.

:class:`~kornia_tpose.training.module.TexturePoseModule` and its
:class:`~kornia_tpose.training.module.TexturePoseConfig` need the ``train`` extra
(pytorch-lightning); they are imported on first access (``kornia_tpose.training.
TexturePoseModule``), so that the rest of this package works without it.
"""

from kornia_tpose.training.dataset import PoseBatch, PoseSample, SampleListDataset, collate_samples
from kornia_tpose.training.fit import FitConfig, FitResult, fit_frames
from kornia_tpose.training.loader import ResumableDataLoader
from kornia_tpose.training.motion import generate_clip, random_poses
from kornia_tpose.training.real_poses import RealPoseSampler, RealSamples
from kornia_tpose.training.sampler import GroupBatchSampler
from kornia_tpose.training.synthetic_data import (
    SyntheticBenchmark,
    SyntheticConfig,
    make_synthetic_benchmark,
)

__all__ = [
    "FitConfig",
    "FitResult",
    "GroupBatchSampler",
    "PoseBatch",
    "PoseSample",
    "RealPoseSampler",
    "RealSamples",
    "ResumableDataLoader",
    "SampleListDataset",
    "SyntheticBenchmark",
    "SyntheticConfig",
    "TexturePoseConfig",
    "TexturePoseModule",
    "collate_samples",
    "fit_frames",
    "generate_clip",
    "make_synthetic_benchmark",
    "random_poses",
]

_LIGHTNING = ("TexturePoseModule", "TexturePoseConfig")


def __getattr__(name: str) -> object:
    if name in _LIGHTNING:
        from kornia_tpose.training import module

        return getattr(module, name)
    raise AttributeError(f"module 'kornia_tpose.training' has no attribute {name!r}")
