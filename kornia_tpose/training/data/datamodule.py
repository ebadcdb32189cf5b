"""A Lightning data module of the TexturePose data: ``trainer.fit(module, datamodule=...)``.

:class:`TexturePoseDataModule` puts together what a Lightning script otherwise builds by
hand: the training samples' windows of groups
(:class:`~kornia_tpose.training.data.sampler.GroupBatchSampler`), the resumable loader
over them (:class:`~kornia_tpose.training.data.loader.ResumableDataLoader`) and a plain
validation loader, all collated by
:func:`~kornia_tpose.training.data.dataset.collate_samples`. Its constructors
:meth:`~TexturePoseDataModule.from_folder` and
:meth:`~TexturePoseDataModule.from_spin_npz` read a data folder
(:mod:`~kornia_tpose.training.data.folder`) or SPIN's ``.npz`` files
(:mod:`~kornia_tpose.training.data.spin_data`). ``kornia-tpose train`` builds its data
with it. It needs the ``train`` extra (pytorch-lightning).
"""

from __future__ import annotations

import numbers
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import pytorch_lightning as pl
import torch

from kornia_tpose.core.check import check_nonnegative, check_positive
from kornia_tpose.training.data.dataset import (
    PoseSample,
    SampleListDataset,
    collate_samples,
    group_id,
)
from kornia_tpose.training.data.loader import ResumableDataLoader
from kornia_tpose.training.data.sampler import GroupBatchSampler

__all__ = ["TexturePoseDataModule", "folder_samples"]

#: The batching options :meth:`TexturePoseDataModule.state_dict` records.
_BATCHING = ("frames_per_group", "groups_per_batch", "seed", "keep_short_groups", "samples",
             "whole_groups")


def folder_samples(path: str | Path, image_size: int = 64,
                   num_joints: int | None = None) -> tuple[list[PoseSample], bool, list[int]]:
    """The samples of a data folder, whether they have 3D joints, and its instants.

    Each entry becomes a :class:`~kornia_tpose.training.data.dataset.PoseSample` with its
    keypoints, confidences, and ``joints3d`` and ``extrinsics`` where the folder has
    them. The views of an instant are ordered by camera (their ``frame`` is their
    ``view``), a clip's frames by frame.

    Args:
        path: the folder (:func:`~kornia_tpose.training.data.folder.load_folder`).
        image_size: the side the images are resized to.
        num_joints: when given, every entry must have this many keypoints.

    Returns:
        The samples, whether they have 3D joints, and the ids of the groups that are
        multi-view instants
        (:meth:`~kornia_tpose.training.data.folder.FolderData.instants`).

    Raises:
        FileNotFoundError: as :func:`~kornia_tpose.training.data.folder.load_folder`.
        ValueError: as :func:`~kornia_tpose.training.data.folder.load_folder` (its
            messages start with ``data:`` or name the file and the entry).
    """
    from kornia_tpose.training.data.folder import load_folder

    data = load_folder(path, image_size, num_joints=num_joints)
    samples = []
    for i in range(len(data.names)):
        kw = {}
        if data.joints3d is not None:
            kw["joints3d"] = data.joints3d[i]
        if data.extrinsics is not None:
            kw["extrinsics"] = data.extrinsics[i]
        # an instant's views are ordered by camera, a clip's frames by frame
        view = -1 if data.view is None else int(data.view[i])
        samples.append(PoseSample(data.images[i], group=int(data.group[i]),
                                  frame=view if view >= 0 else int(data.frame[i]),
                                  keypoints=data.keypoints[i],
                                  keypoint_confidence=data.confidence[i], **kw))
    return samples, data.joints3d is not None, data.instants()


def _renamed(error: BaseException, old: str, new: str) -> BaseException:
    """``error`` with its message's leading ``old: `` replaced by ``new: `` (same type)."""
    message = str(error)
    if old:
        message = message[len(old) + 2:]
    message = f"{new}: {message}"
    try:
        renamed = type(error)(message)
    except Exception:  # an exception type of other arguments
        renamed = ValueError(message)
    return renamed


class TexturePoseDataModule(pl.LightningDataModule):
    """The training and validation loaders of TexturePose data, for a Lightning ``Trainer``.

    ``trainer.fit(module, datamodule=data)`` with a
    :class:`~kornia_tpose.training.lightning.module.TexturePoseModule`. Underneath,
    :meth:`train_dataloader` is a
    :class:`~kornia_tpose.training.data.loader.ResumableDataLoader` over a shuffling
    :class:`~kornia_tpose.training.data.sampler.GroupBatchSampler` of the training
    samples' groups and frames (windows of ``frames_per_group`` consecutive frames of a
    group, ``groups_per_batch`` windows a batch, reshuffled every epoch from ``seed``),
    and :meth:`val_dataloader` a plain :class:`~torch.utils.data.DataLoader` of
    ``val_batch_size`` samples, both collated by ``collate_fn``.

    Resuming (``trainer.fit(..., ckpt_path=...)``): Lightning saves the training loader's
    position within the epoch in its checkpoint and restores it (the loader's
    ``state_dict``), so a resumed run gets the batches an uninterrupted one would have.
    The module's own :meth:`state_dict` records the batching options, and
    :meth:`load_state_dict` refuses a checkpoint of other ones (the position would
    point into other batches). The epoch's shuffle: the module gives the sampler each
    epoch (``set_epoch``; another LightningModule must call it itself). Several
    processes: the sampler splits the windows among them; pass
    ``Trainer(use_distributed_sampler=False)``.

    Args:
        train: the training samples: a dataset with ``groups`` and ``frames`` (one per
            sample, as :class:`~kornia_tpose.training.data.dataset.SampleListDataset`
            and :class:`~kornia_tpose.training.data.spin_data.SpinNpzDataset` have), or
            a list of :class:`~kornia_tpose.training.data.dataset.PoseSample`.
        val: the validation samples: ``None`` or an empty list (no validation), a list
            of :class:`~kornia_tpose.training.data.dataset.PoseSample`, or a map-style
            dataset of them.
        frames_per_group: the window length (5, the paper's clips), ``None`` for whole
            groups.
        groups_per_batch: windows per batch.
        seed: the sampler's seed (epoch ``e`` shuffles with ``seed + e``) and the seed
            of the loader's own generator.
        whole_groups: ids of groups kept whole, one window each, whatever
            ``frames_per_group`` (multi-view instants among clips).
        keep_short_groups: a group with fewer than ``frames_per_group`` frames (a
            single image) is a window of its own (``True``) or dropped (``False``).
        num_workers: the loaders' worker processes (0: in the main process).
        val_batch_size: samples per validation batch.
        collate_fn: what makes a batch of samples.
        batch_sampler_class: the sampler class, a
            :class:`~kornia_tpose.training.data.sampler.GroupBatchSampler` subclass
            (one that records the batches, for instance).

    Raises:
        TypeError: naming ``train``, ``val``, ``collate_fn``, ``batch_sampler_class``,
            ``keep_short_groups`` (a bool) or ``whole_groups`` (a collection), when it is
            not of the kinds above.
        ValueError: naming the argument, when ``train`` has no samples or not one group
            and frame per sample, ``frames_per_group``, ``groups_per_batch`` or
            ``val_batch_size`` is not an integer >= 1 (``frames_per_group`` may be
            ``None``), ``num_workers`` not an integer >= 0, ``seed`` not an integer, or
            a ``whole_groups`` id is not a group of ``train``.

    Attributes:
        train_set: the training dataset (a list of samples made a
            :class:`~kornia_tpose.training.data.dataset.SampleListDataset`).
        val_set: the validation dataset, ``None`` without one.

    Example:
        >>> samples = [PoseSample(torch.zeros(3, 8, 8), group=g, frame=f,
        ...                       keypoints=torch.zeros(24, 2),
        ...                       keypoint_confidence=torch.ones(24))
        ...            for g in range(2) for f in range(3)]
        >>> data = TexturePoseDataModule(samples, frames_per_group=3, groups_per_batch=1)
        >>> batch = next(iter(data.train_dataloader()))
        >>> len(batch), len(set(batch.group.tolist()))  # one window: a group's 3 frames
        (3, 1)
        >>> data.val_dataloader()  # no validation samples
        []
    """

    def __init__(
        self,
        train: Any,
        val: Any = None,
        *,
        frames_per_group: int | None = 5,
        groups_per_batch: int = 1,
        seed: int = 0,
        whole_groups: Iterable[int | str] = (),
        keep_short_groups: bool = True,
        num_workers: int = 0,
        val_batch_size: int = 64,
        collate_fn: Callable[[Sequence[PoseSample]], Any] = collate_samples,
        batch_sampler_class: type[GroupBatchSampler] = GroupBatchSampler,
    ) -> None:
        super().__init__()
        self.train_set = self._training_set(train)
        self.val_set = self._validation_set(val)
        if frames_per_group is not None:
            frames_per_group = check_positive(frames_per_group, "frames_per_group",
                                              "an integer >= 1 or None (whole groups)",
                                              integer=True)
        self.frames_per_group = frames_per_group
        self.groups_per_batch = check_positive(groups_per_batch, "groups_per_batch",
                                               "an integer >= 1", integer=True)
        if isinstance(seed, bool) or not isinstance(seed, numbers.Integral):
            raise ValueError(f"seed: expected an integer, got {seed!r}")
        self.seed = int(seed)
        if not isinstance(keep_short_groups, bool):
            raise TypeError(f"keep_short_groups: expected True or False, got "
                             f"{keep_short_groups!r}")
        self.keep_short_groups = keep_short_groups
        if isinstance(whole_groups, (str, bytes)) or not isinstance(whole_groups, Iterable):
            raise TypeError("whole_groups: expected a collection of group ids, got "
                            f"{whole_groups!r}")
        self.whole_groups = list(whole_groups)
        self.num_workers = check_nonnegative(num_workers, "num_workers", "an integer >= 0",
                                             integer=True)
        self.val_batch_size = check_positive(val_batch_size, "val_batch_size",
                                             "an integer >= 1", integer=True)
        if not callable(collate_fn):
            raise TypeError(f"collate_fn: expected a callable, got {type(collate_fn).__name__}")
        self.collate_fn = collate_fn
        if not (isinstance(batch_sampler_class, type)
                and issubclass(batch_sampler_class, GroupBatchSampler)):
            raise TypeError("batch_sampler_class: expected GroupBatchSampler or a subclass, "
                            f"got {batch_sampler_class!r}")
        self.batch_sampler_class = batch_sampler_class
        self.batch_sampler()  # the sampler's own checks (whole_groups), before training

    @staticmethod
    def _training_set(train: Any) -> Any:
        if isinstance(train, (list, tuple)):
            try:
                train = SampleListDataset(train)
            except TypeError as error:
                raise _renamed(error, "samples", "train") from None
        elif not all(hasattr(train, name) for name in ("groups", "frames", "__len__",
                                                       "__getitem__")):
            raise TypeError("train: expected a dataset with groups and frames "
                            "(SampleListDataset, SpinNpzDataset) or a list of PoseSample, "
                            f"got {type(train).__name__}")
        count = len(train)
        if count == 0:
            raise ValueError("train: expected at least one sample, got none")
        for name in ("groups", "frames"):
            if len(getattr(train, name)) != count:
                raise ValueError(f"train: expected one of train.{name} per sample ({count}), "
                                 f"got {len(getattr(train, name))}")
        return train

    @staticmethod
    def _validation_set(val: Any) -> Any:
        if val is None:
            return None
        if isinstance(val, (list, tuple)):
            if not val:
                return None
            try:
                return SampleListDataset(val)
            except TypeError as error:
                raise _renamed(error, "samples", "val") from None
        if isinstance(val, torch.utils.data.IterableDataset) or not all(
                hasattr(val, name) for name in ("__len__", "__getitem__")):
            raise TypeError("val: expected None, a list of PoseSample or a map-style dataset "
                            f"of them, got {type(val).__name__}")
        return val if len(val) else None

    @property
    def has_validation(self) -> bool:
        """Whether there are validation samples (:meth:`val_dataloader` is not ``[]``)."""
        return self.val_set is not None

    @classmethod
    def from_folder(cls, path: str | Path, image_size: int = 64, *,
                    val_path: str | Path | None = None, num_joints: int | None = None,
                    **options: Any) -> TexturePoseDataModule:
        """The data module of a data folder (:mod:`~kornia_tpose.training.data.folder`).

        Its multi-view instants are ``whole_groups`` (with any ``whole_groups`` of
        ``options``), their views ordered by camera; the entries' ``extrinsics`` and
        ``joints3d`` reach the samples (:func:`folder_samples`).

        Args:
            path: the training folder.
            image_size: the side the images are resized to.
            val_path: a validation folder, whose entries must have ``joints3d``
                (validation scores the 3D joints); ``None``: no validation.
            num_joints: when given, every entry must have this many keypoints (the
                body's joints).
            **options: the batching options of :class:`TexturePoseDataModule`.

        Returns:
            The data module.

        Raises:
            FileNotFoundError: naming ``path`` or ``val_path``, for a missing folder or
                file.
            ValueError: naming ``path`` or ``val_path``, as
                :func:`~kornia_tpose.training.data.folder.load_folder` (its errors
                about an entry name the file and the entry), and naming ``val_path``
                when its entries have no ``joints3d``; as :class:`TexturePoseDataModule`.
        """
        samples, _, instants = cls._folder("path", path, image_size, num_joints)
        val = []
        if val_path is not None:
            val, has_3d, _ = cls._folder("val_path", val_path, image_size, num_joints)
            if not has_3d:
                raise ValueError(f"val_path: {val_path} has no joints3d, which validation "
                                 "(MPJPE / PA-MPJPE) needs")
        given = options.pop("whole_groups", ())
        if isinstance(given, (str, bytes)) or not isinstance(given, Iterable):
            raise TypeError("whole_groups: expected a collection of group ids, got "
                            f"{given!r}")
        whole = [*instants, *given]
        return cls(SampleListDataset(samples), val, whole_groups=whole, **options)

    @staticmethod
    def _folder(name: str, path, image_size, num_joints):
        try:
            return folder_samples(path, image_size, num_joints)
        except (ValueError, OSError) as error:
            if str(error).startswith("data: "):
                raise _renamed(error, "data", name) from error
            raise

    @classmethod
    def from_spin_npz(cls, npz: str | Path, image_root: str | Path, image_size: int = 224, *,
                      groups: str = "auto", labels: str = "keypoints",
                      val_npz: str | Path | None = None,
                      **options: Any) -> TexturePoseDataModule:
        """The data module of SPIN's ``.npz`` files (:mod:`~kornia_tpose.training.data.spin_data`).

        The training set is a
        :class:`~kornia_tpose.training.data.spin_data.SpinNpzDataset` (its clips:
        ``groups``); the validation set, read into memory, needs the 3D joints
        (``S``).

        Args:
            npz: the training file.
            image_root: the folder its ``imgname`` (and ``val_npz``'s) are relative to.
            image_size: the side of the square crops.
            groups: the clips of the training file
                (:class:`~kornia_tpose.training.data.spin_data.SpinNpzDataset`'s
                ``groups``: ``"auto"``, ``"folder"``, ...).
            labels: the training samples' labels, ``"keypoints"`` or ``"3d"``.
            val_npz: a validation file, ``None`` for no validation.
            **options: the batching options of :class:`TexturePoseDataModule`.

        Returns:
            The data module.

        Raises:
            FileNotFoundError: naming ``npz``, ``val_npz`` or ``image_root``, for a
                missing file or folder.
            ValueError: naming ``npz`` or ``val_npz`` for what is wrong with the file
                (its fields, its images), ``image_size``, ``labels`` or ``groups`` for a
                bad value; as :class:`TexturePoseDataModule`.
        """
        from kornia_tpose.training.data.spin_data import SpinNpzDataset

        own = ("image_root", "image_size", "labels", "groups")
        try:
            train = SpinNpzDataset(npz, image_root, image_size, labels=labels, groups=groups)
        except ValueError as error:
            if str(error).startswith(tuple(f"{n}: " for n in ("npz", *own))):
                raise
            raise _renamed(error, "", "npz") from error  # the file's own errors
        val = []
        if val_npz is not None:
            try:
                # read lazily as the training set (3DPW's test file: 35k crops, 21 GB
                # of float32 at 224 px); its headers are checked by the constructor
                val = SpinNpzDataset(val_npz, image_root, image_size, labels="3d",
                                     required=("S",))
            except (ValueError, OSError) as error:
                message = str(error)
                if message.startswith("npz: "):
                    raise _renamed(error, "npz", "val_npz") from error
                if message.startswith(tuple(f"{n}: " for n in own)) \
                        or not isinstance(error, ValueError):
                    raise
                raise _renamed(error, "", "val_npz") from error
        return cls(train, val, **options)

    def batch_sampler(self) -> GroupBatchSampler:
        """A new sampler of the training windows (the one :meth:`train_dataloader` uses).

        Returns:
            A ``batch_sampler_class`` of the training set's groups and frames with the
            module's batching options, at epoch 0.
        """
        return self.batch_sampler_class(
            self.train_set.groups, self.train_set.frames,
            frames_per_group=self.frames_per_group, groups_per_batch=self.groups_per_batch,
            seed=self.seed,
            keep_short_groups=self.keep_short_groups, whole_groups=self.whole_groups)

    def train_dataloader(self) -> ResumableDataLoader:
        """The training loader: a resumable loader over :meth:`batch_sampler`.

        Returns:
            A :class:`~kornia_tpose.training.data.loader.ResumableDataLoader`.
        """
        return ResumableDataLoader(self.train_set, self.batch_sampler(),
                                   collate_fn=self.collate_fn, num_workers=self.num_workers)

    def val_dataloader(self) -> torch.utils.data.DataLoader | list:
        """The validation loader, in order, ``val_batch_size`` samples a batch.

        Returns:
            A :class:`~torch.utils.data.DataLoader`, or ``[]`` without validation data.
        """
        if self.val_set is None:
            return []
        return torch.utils.data.DataLoader(self.val_set, batch_size=self.val_batch_size,
                                           collate_fn=self.collate_fn,
                                           num_workers=self.num_workers)

    def state_dict(self) -> dict[str, Any]:
        """The batching options (the loader's position is in Lightning's own state).

        Returns:
            ``frames_per_group``, ``groups_per_batch``, ``seed``, ``keep_short_groups``,
            the number of training ``samples`` and the ``whole_groups`` (their sorted
            :func:`~kornia_tpose.training.data.dataset.group_id`).
        """
        return {"frames_per_group": self.frames_per_group,
                "groups_per_batch": self.groups_per_batch, "seed": self.seed,
                "keep_short_groups": self.keep_short_groups, "samples": len(self.train_set),
                "whole_groups": sorted({group_id(g) for g in self.whole_groups})}

    def load_state_dict(self, state_dict: Mapping[str, Any]) -> None:
        """Check that a checkpoint's batching options are this module's.

        Args:
            state_dict: what :meth:`state_dict` returned.

        Raises:
            ValueError: naming ``state_dict``, when it is not a mapping; naming the
                options that differ, with both values: the saved position in the epoch
                would point into other batches.
        """
        if not isinstance(state_dict, Mapping):
            raise ValueError("state_dict: expected a mapping (from "
                             f"TexturePoseDataModule.state_dict()), got {state_dict!r}")
        own = self.state_dict()
        differ = [name for name in _BATCHING if name in state_dict
                  and state_dict[name] != own[name]]
        if differ:
            raise ValueError(
                f"{', '.join(differ)}: expected the batching of the checkpoint ("
                + ", ".join(f"{n}={state_dict[n]!r}" for n in differ) + "), got "
                + ", ".join(f"{n}={own[n]!r}" for n in differ)
                + ": its position in the epoch points into those batches; build the data "
                "module with the checkpoint's options")
