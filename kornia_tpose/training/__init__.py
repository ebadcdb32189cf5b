"""Training integration: data, synthetic data, the adversarial prior, fitting, Lightning.

The subpackages, one concern each:

* :mod:`~kornia_tpose.training.data`: the sample protocol, data folders, SPIN's files,
  group-aware batching and a resumable loader;
* :mod:`~kornia_tpose.training.synthetic`: the synthetic benchmark (motion, clothing,
  rendering);
* :mod:`~kornia_tpose.training.prior`: the real-pose pool and the adversarial step,
  shared by fitting and training;
* :mod:`~kornia_tpose.training.fitting`: optimisation-based per-frame fitting;
* :mod:`~kornia_tpose.training.lightning`: the Lightning module, its checkpointed
  random state and the paper's training protocol;
* :mod:`~kornia_tpose.training.commands`: ``kornia-tpose fit``, ``train`` and ``demo``;
* :mod:`~kornia_tpose.training.bodies`: the body models they run with, each with its
  UV layout (:func:`~kornia_tpose.training.bodies.load_body`).

The names below are re-exported here.
:class:`~kornia_tpose.training.lightning.module.TexturePoseModule`, its
:class:`~kornia_tpose.training.lightning.module.TexturePoseConfig` and the data module
:class:`~kornia_tpose.training.data.datamodule.TexturePoseDataModule` need the ``train``
extra (pytorch-lightning); they are imported on first access (``kornia_tpose.training.
TexturePoseModule``), so that the rest of this package works without it.
"""

from kornia_tpose.training.bodies import LoadedBody, load_body
from kornia_tpose.training.data.dataset import (
    PoseBatch,
    PoseSample,
    SampleListDataset,
    collate_samples,
)
from kornia_tpose.training.data.loader import ResumableDataLoader
from kornia_tpose.training.data.sampler import GroupBatchSampler
from kornia_tpose.training.fitting.fit import FitConfig, FitResult, fit_frames
from kornia_tpose.training.prior.real_poses import RealPoseSampler, RealSamples
from kornia_tpose.training.synthetic.benchmark import (
    SyntheticBenchmark,
    SyntheticConfig,
    make_synthetic_benchmark,
)
from kornia_tpose.training.synthetic.motion import generate_clip, random_poses

__all__ = [
    "FitConfig",
    "FitResult",
    "GroupBatchSampler",
    "LoadedBody",
    "PoseBatch",
    "PoseSample",
    "RealPoseSampler",
    "RealSamples",
    "ResumableDataLoader",
    "SampleListDataset",
    "SyntheticBenchmark",
    "SyntheticConfig",
    "TexturePoseConfig",
    "TexturePoseDataModule",
    "TexturePoseModule",
    "collate_samples",
    "fit_frames",
    "generate_clip",
    "load_body",
    "make_synthetic_benchmark",
    "random_poses",
]

_LIGHTNING = ("TexturePoseModule", "TexturePoseConfig")


def __getattr__(name: str) -> object:
    if name in _LIGHTNING:
        from kornia_tpose.training.lightning import module

        return getattr(module, name)
    if name == "TexturePoseDataModule":
        from kornia_tpose.training.data import datamodule

        return datamodule.TexturePoseDataModule
    raise AttributeError(f"module 'kornia_tpose.training' has no attribute {name!r}")
