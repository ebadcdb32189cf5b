"""Group-aware batching: the frames of one group go into the same batch.

TexturePose compares texture maps within groups (paper §3.5): five consecutive
frames of a monocular clip, or every view of one multi-view instant (four in
Human3.6M). :class:`GroupBatchSampler` builds such batches from per-sample group ids
and frame numbers, and optionally mixes in fully labelled samples.

Under data-parallel training (Lightning's ``strategy="ddp"``, ``torchrun``) every
process builds the same windows from the same seed and keeps its own share of them:
whole windows, disjoint across processes, the same number of batches in every
process. Its position within an epoch can be saved and restored
(:meth:`GroupBatchSampler.state_dict`), so that a resumed run goes on with the batch
an uninterrupted one would have drawn next.
"""

from __future__ import annotations

import warnings
from collections import defaultdict
from collections.abc import Iterable, Iterator, Mapping, Sequence

import torch
import torch.distributed as dist

from kornia_tpose.core.check import check_nonnegative
from kornia_tpose.training.data.dataset import group_id

__all__ = ["GroupBatchSampler"]


class GroupBatchSampler(torch.utils.data.Sampler[list[int]]):
    """Yield batches of dataset indices made of whole windows of groups.

    Each group's samples are sorted by frame and cut into windows of
    ``frames_per_group`` consecutive frames (with a random offset per epoch when
    shuffling; a trailing shorter window is dropped, and so is a group shorter than
    the window unless ``keep_short_groups``, which makes such a group one window of
    its own: single images among clips, for instance); ``frames_per_group=None``
    keeps each group whole (all views of an instant), and ``whole_groups`` names
    groups kept whole whatever ``frames_per_group`` is (the instants among clips:
    :meth:`~kornia_tpose.training.data.folder.FolderData.instants`). A batch holds
    ``groups_per_batch`` windows followed by ``labelled_per_batch`` indices drawn from
    ``labelled_indices``.

    **Several processes** (distributed data parallel): every process shuffles the
    windows with the same generator (seeded from ``seed`` and the epoch), keeps the
    first ``R * (W // R)`` of the ``W`` windows and takes every ``R``-th of them from
    its ``rank`` on. The processes thus see whole windows, disjoint, and the same
    number of batches (which data parallelism needs: a process with one batch more
    would wait for the others forever); the ``W mod R < R`` windows left over change
    from epoch to epoch when shuffling. The labelled samples are drawn batch by
    batch for every process in turn from the same generator, so that each process
    gets its own. ``num_replicas`` and ``rank`` default to those of the initialised
    default process group (read when iterating, so a sampler built before the group
    exists, as in a Lightning script, works), else to one process. With Lightning,
    pass ``Trainer(use_distributed_sampler=False)``: Lightning would otherwise try to
    put its own :class:`~torch.utils.data.DistributedSampler` underneath, which cannot
    keep groups whole (it refuses this sampler with a ``TypeError``).

    Group ids are integers or strings (clip names): samples are grouped by
    :func:`~kornia_tpose.training.data.dataset.group_id`, the id
    :func:`~kornia_tpose.training.data.dataset.collate_samples` puts in the batch, so
    a window is one group for the consistency losses too. Without shuffling the
    groups come in order: integer ids by value, then strings by name.

    Args:
        groups: group id of every sample of the dataset (an integer or a string).
        frames: frame number of every sample (dataset order when ``None``).
        frames_per_group: window length ``k`` (5 in the paper for clips), or ``None``.
        groups_per_batch: windows per batch.
        labelled_indices: indices of fully labelled samples to mix in.
        labelled_per_batch: how many of them each batch gets.
        shuffle: shuffle windows (and offsets) every epoch.
        seed: base seed; epoch ``e`` uses ``seed + e`` (see :meth:`set_epoch`).
        drop_last: drop a last batch with fewer than ``groups_per_batch`` windows.
        num_replicas: the number of processes sharing the data, ``None`` for the
            default process group's world size (1 without one).
        rank: this process's rank in ``[0, num_replicas)``, ``None`` for the default
            process group's.
        keep_short_groups: a group with fewer than ``frames_per_group`` frames is one
            window of its own (``True``) or dropped (``False``).
        whole_groups: ids of groups that are one window each, never cut (the views of
            an instant); each must be the id of a sample's group.

    Example:
        >>> sampler = GroupBatchSampler([0, 0, 0, 1, 1, 1], frames_per_group=3,
        ...                             groups_per_batch=1, shuffle=False)
        >>> list(sampler)
        [[0, 1, 2], [3, 4, 5]]
        >>> rank1 = GroupBatchSampler([0, 0, 1, 1, 2, 2], frames_per_group=None,
        ...                           shuffle=False, num_replicas=2, rank=1)
        >>> list(rank1)  # of the 3 groups, rank 0 gets group 0 and rank 1 group 1
        [[2, 3]]
    """

    def __init__(
        self,
        groups: Sequence[int],
        frames: Sequence[int] | None = None,
        frames_per_group: int | None = 5,
        groups_per_batch: int = 1,
        labelled_indices: Sequence[int] | None = None,
        labelled_per_batch: int = 0,
        shuffle: bool = True,
        seed: int = 0,
        drop_last: bool = False,
        num_replicas: int | None = None,
        rank: int | None = None,
        *,
        keep_short_groups: bool = False,
        whole_groups: Iterable[int | str] = (),
    ) -> None:
        groups = list(groups)
        ids = [group_id(g, f"groups[{i}]") for i, g in enumerate(groups)]
        frames = list(range(len(groups))) if frames is None else [int(f) for f in frames]
        if len(frames) != len(groups):
            raise ValueError(
                f"frames: expected one frame number per sample ({len(groups)}), "
                f"got {len(frames)}"
            )
        if frames_per_group is not None and frames_per_group < 1:
            raise ValueError(f"frames_per_group: expected >= 1 or None, got {frames_per_group}")
        if groups_per_batch < 1:
            raise ValueError(f"groups_per_batch: expected >= 1, got {groups_per_batch}")
        labelled = [] if labelled_indices is None else [int(i) for i in labelled_indices]
        if labelled_per_batch < 0 or (labelled_per_batch > 0 and not labelled):
            raise ValueError(
                "labelled_per_batch: expected 0, or > 0 with labelled_indices given; got "
                f"{labelled_per_batch} with {len(labelled)} labelled indices"
            )
        bad = [i for i in labelled if not 0 <= i < len(groups)]
        if bad:
            raise ValueError(f"labelled_indices: expected indices in [0, {len(groups)}), got {bad}")
        if num_replicas is not None and (isinstance(num_replicas, bool)
                                         or not isinstance(num_replicas, int)
                                         or num_replicas < 1):
            raise ValueError(
                f"num_replicas: expected an integer >= 1 or None, got {num_replicas!r}")
        if rank is not None and (isinstance(rank, bool) or not isinstance(rank, int) or rank < 0
                                 or (num_replicas is not None and rank >= num_replicas)):
            bound = "num_replicas" if num_replicas is None else num_replicas
            raise ValueError(f"rank: expected an integer in [0, {bound}) or None, got {rank!r}")
        members: dict[int, list[int]] = defaultdict(list)
        order: dict[int, tuple[int, int, str]] = {}  # integer ids by value, then names
        for index, (group, gid) in enumerate(zip(groups, ids)):
            members[gid].append(index)
            order.setdefault(gid, (1, 0, group) if isinstance(group, str) else (0, gid, ""))
        if isinstance(whole_groups, (str, bytes)):
            raise TypeError(f"whole_groups: expected a collection of group ids, got the "
                            f"string {whole_groups!r} (write [{whole_groups!r}])")
        if isinstance(whole_groups, torch.Tensor):
            whole_groups = whole_groups.tolist()
        whole = {group_id(g, f"whole_groups[{i}]") for i, g in enumerate(whole_groups)}
        unknown = sorted(whole - set(members))
        if unknown:
            raise ValueError(f"whole_groups: expected ids of the samples' groups, got "
                             f"{len(unknown)} that no sample has (ids {unknown[:5]})")
        ranked = sorted(members, key=order.__getitem__)
        self._members = [sorted(members[gid], key=lambda i: frames[i]) for gid in ranked]
        self._whole = [gid in whole for gid in ranked]
        if not isinstance(keep_short_groups, bool):
            raise TypeError(f"keep_short_groups: expected a bool, got {keep_short_groups!r}")
        self.frames_per_group = frames_per_group
        self.keep_short_groups = keep_short_groups
        self.groups_per_batch = groups_per_batch
        self.labelled = labelled
        self.labelled_per_batch = labelled_per_batch
        self.shuffle = shuffle
        self.seed = seed
        self.drop_last = drop_last
        self.num_replicas = num_replicas
        self.rank = rank
        self.epoch = 0
        self._resume: tuple[int, int] | None = None  # (epoch, batches to skip)
        self._position = (0, 0)  # (epoch, batches handed out) of the last iteration
        if self._window_count() == 0:  # a loop over it would train on nothing
            longest = max((len(idx) for idx in self._members), default=0)
            raise ValueError(
                f"frames_per_group: expected at most the {longest} frames of the longest "
                f"group (the sampler drops shorter groups, so it would yield no batch), "
                f"got {frames_per_group}" if self._members else
                "groups: expected the group id of at least one sample, got none")

    def set_epoch(self, epoch: int) -> None:
        """Choose the epoch, hence the shuffling (call it before each epoch).

        :class:`~kornia_tpose.training.lightning.module.TexturePoseModule` calls it at the
        start of every training epoch; Lightning itself calls ``set_epoch`` on
        samplers only, not on batch samplers, so another LightningModule or a
        hand-written loop must call it (without, every epoch has epoch 0's order).
        """
        self.epoch = int(epoch)

    def replicas(self) -> tuple[int, int]:
        """``(num_replicas, rank)`` as they apply now (see the class description)."""
        initialised = dist.is_available() and dist.is_initialized()
        replicas = self.num_replicas
        if replicas is None:
            replicas = dist.get_world_size() if initialised else 1
        rank = self.rank
        if rank is None:
            rank = dist.get_rank() if initialised else 0
        if not 0 <= rank < replicas:
            raise ValueError(f"rank: expected an integer in [0, {replicas}), got {rank}")
        return replicas, rank

    def state_dict(self) -> dict[str, int]:
        """Where the sampler stands: ``{"epoch", "batches", "num_replicas"}``.

        ``batches`` counts the batches of ``epoch`` that the last iteration handed
        out; after a complete epoch the state is the start of the next one. A
        :class:`~torch.utils.data.DataLoader` with worker processes draws batches
        ahead of the training: use
        :class:`~kornia_tpose.training.data.loader.ResumableDataLoader`, whose state
        counts the batches it delivered.
        """
        epoch, batches = self._position
        if epoch != self.epoch:  # set_epoch since: that epoch has not started
            epoch, batches = self.epoch, 0
        return self.state_at(epoch, batches)

    def state_at(self, epoch: int, batches: int) -> dict[str, int]:
        """The :meth:`state_dict` of the position after ``batches`` batches of ``epoch``."""
        replicas, _ = self.replicas()
        if batches >= len(self):
            epoch, batches = epoch + 1, 0
        return {"epoch": int(epoch), "batches": int(batches), "num_replicas": replicas}

    def load_state_dict(self, state: Mapping[str, int]) -> None:
        """Go on from :meth:`state_dict`.

        The next iteration over ``state["epoch"]`` starts after its first
        ``state["batches"]`` batches.
        The same batches follow as in the interrupted run when the sampler has the
        same groups, seed and number of processes (otherwise the epoch starts from
        its first batch, with a warning).
        """
        if not isinstance(state, Mapping) or not {"epoch", "batches"} <= set(state):
            raise ValueError("state: expected a mapping with 'epoch' and 'batches' (from "
                             f"GroupBatchSampler.state_dict()), got {state!r}")
        epoch, batches = state["epoch"], state["batches"]
        epoch = check_nonnegative(epoch, "state['epoch']", "an integer >= 0", integer=True)
        batches = check_nonnegative(batches, "state['batches']", "an integer >= 0",
                                    integer=True)
        self.epoch = epoch
        self._resume = None
        replicas = state.get("num_replicas", 1)
        if replicas != self.replicas()[0]:
            warnings.warn(
                f"GroupBatchSampler.load_state_dict: the state was saved with {replicas} "
                f"processes, this run has {self.replicas()[0]}; epoch {epoch} starts from "
                "its first batch, so the run does not repeat the interrupted one",
                stacklevel=2)
            return
        if batches > len(self):
            raise ValueError(f"state['batches']: expected at most the {len(self)} batches of "
                             f"an epoch, got {batches}")
        self._resume = (epoch, batches)

    def _windows(self, generator: torch.Generator) -> list[list[int]]:
        k = self.frames_per_group
        windows = []
        for idx, whole in zip(self._members, self._whole):
            if k is None or whole:
                windows.append(idx)
                continue
            if len(idx) < k:
                if self.keep_short_groups:
                    windows.append(idx)
                continue
            spare = len(idx) % k
            offset = int(torch.randint(spare + 1, (1,), generator=generator)) if (
                self.shuffle and spare
            ) else 0
            for start in range(offset, len(idx) - k + 1, k):
                windows.append(idx[start : start + k])
        if self.shuffle:
            order = torch.randperm(len(windows), generator=generator).tolist()
            windows = [windows[i] for i in order]
        return windows

    def _window_count(self) -> int:
        k = self.frames_per_group
        if k is None:
            return len(self._members)
        # a random offset never costs a window: it is at most len % k
        return sum(1 if whole else len(idx) // k or int(self.keep_short_groups)
                   for idx, whole in zip(self._members, self._whole))

    def _per_replica(self, replicas: int) -> int:
        count = self._window_count()
        if replicas > 1 and count < replicas:
            raise ValueError(
                f"num_replicas: {replicas} processes need at least one window each, but the "
                f"data has {count} windows (groups of frames_per_group={self.frames_per_group})")
        per = count // replicas
        if self.drop_last and per < self.groups_per_batch:
            raise ValueError(
                f"groups_per_batch: with drop_last, expected at most the {per} windows of "
                f"{'each process' if replicas > 1 else 'the data'} (no batch would be "
                f"left), got {self.groups_per_batch}")
        return per

    def __iter__(self) -> Iterator[list[int]]:
        replicas, rank = self.replicas()
        per = self._per_replica(replicas)
        skip = 0
        if self._resume is not None and self._resume[0] == self.epoch:
            skip = self._resume[1]
        self._resume = None
        self._position = (self.epoch, skip)
        generator = torch.Generator().manual_seed(self.seed + self.epoch)
        windows = self._windows(generator)
        windows = windows[: per * replicas][rank::replicas]
        step = self.groups_per_batch
        for number, start in enumerate(range(0, len(windows), step)):
            chunk = windows[start : start + step]
            if self.drop_last and len(chunk) < step:
                return
            batch = [i for window in chunk for i in window]
            if self.labelled_per_batch:
                # every process draws every process's picks: one stream, own picks
                for replica in range(replicas):
                    pick = torch.randint(len(self.labelled), (self.labelled_per_batch,),
                                         generator=generator)
                    if replica == rank:
                        batch += [self.labelled[int(i)] for i in pick]
            if number < skip:
                continue
            self._position = (self.epoch, number + 1)
            yield batch

    def __len__(self) -> int:
        full, rest = divmod(self._per_replica(self.replicas()[0]), self.groups_per_batch)
        return full if (self.drop_last or rest == 0) else full + 1
