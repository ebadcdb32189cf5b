"""Group-aware batching: the frames of one group go into the same batch.

TexturePose compares texture maps within groups (paper §3.5): five consecutive
frames of a monocular clip, or every view of one multi-view instant (four in
Human3.6M). :class:`GroupBatchSampler` builds such batches from per-sample group ids
and frame numbers, and optionally mixes in fully labelled samples.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Iterator, Sequence

import torch

__all__ = ["GroupBatchSampler"]


class GroupBatchSampler(torch.utils.data.Sampler[list[int]]):
    """Yield batches of dataset indices made of whole windows of groups.

    Each group's samples are sorted by frame and cut into windows of
    ``frames_per_group`` consecutive frames (with a random offset per epoch when
    shuffling; a trailing shorter window is dropped, and so is a group shorter than
    the window); ``frames_per_group=None`` keeps each group whole (all views of an
    instant). A batch holds ``groups_per_batch`` windows followed by
    ``labelled_per_batch`` indices drawn from ``labelled_indices``.

    Args:
        groups: group id of every sample of the dataset.
        frames: frame number of every sample (dataset order when ``None``).
        frames_per_group: window length ``k`` (5 in the paper for clips), or ``None``.
        groups_per_batch: windows per batch.
        labelled_indices: indices of fully labelled samples to mix in.
        labelled_per_batch: how many of them each batch gets.
        shuffle: shuffle windows (and offsets) every epoch.
        seed: base seed; epoch ``e`` uses ``seed + e`` (see :meth:`set_epoch`).
        drop_last: drop a last batch with fewer than ``groups_per_batch`` windows.

    Example:
        >>> sampler = GroupBatchSampler([0, 0, 0, 1, 1, 1], frames_per_group=3,
        ...                             groups_per_batch=1, shuffle=False)
        >>> list(sampler)
        [[0, 1, 2], [3, 4, 5]]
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
    ) -> None:
        groups = [int(g) for g in groups]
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
        members: dict[int, list[int]] = defaultdict(list)
        for index, group in enumerate(groups):
            members[group].append(index)
        self._members = [
            sorted(idx, key=lambda i: frames[i]) for _, idx in sorted(members.items())
        ]
        self.frames_per_group = frames_per_group
        self.groups_per_batch = groups_per_batch
        self.labelled = labelled
        self.labelled_per_batch = labelled_per_batch
        self.shuffle = shuffle
        self.seed = seed
        self.drop_last = drop_last
        self.epoch = 0

    def set_epoch(self, epoch: int) -> None:
        """Choose the epoch, hence the shuffling (call it before each epoch)."""
        self.epoch = epoch

    def _windows(self, generator: torch.Generator) -> list[list[int]]:
        k = self.frames_per_group
        windows = []
        for idx in self._members:
            if k is None:
                windows.append(idx)
                continue
            if len(idx) < k:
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

    def __iter__(self) -> Iterator[list[int]]:
        generator = torch.Generator().manual_seed(self.seed + self.epoch)
        windows = self._windows(generator)
        step = self.groups_per_batch
        for start in range(0, len(windows), step):
            chunk = windows[start : start + step]
            if self.drop_last and len(chunk) < step:
                return
            batch = [i for window in chunk for i in window]
            if self.labelled_per_batch:
                pick = torch.randint(len(self.labelled), (self.labelled_per_batch,),
                                     generator=generator)
                batch += [self.labelled[int(i)] for i in pick]
            yield batch

    def __len__(self) -> int:
        k = self.frames_per_group
        if k is None:
            count = len(self._members)
        else:
            count = sum(len(idx) // k for idx in self._members)
        full, rest = divmod(count, self.groups_per_batch)
        return full if (self.drop_last or rest == 0) else full + 1
