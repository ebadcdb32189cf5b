"""A data loader whose position within an epoch survives a checkpoint.

Lightning restores the model, the optimisers and the step count when it resumes, but
a plain :class:`~torch.utils.data.DataLoader` starts its epoch again from the first
batch (Lightning warns: "your dataloader is not resumable"), so a run resumed in the
middle of an epoch trains on other batches than an uninterrupted one.
:class:`ResumableDataLoader` has the ``state_dict`` / ``load_state_dict`` pair that
Lightning saves in its checkpoints and restores before it iterates again: the epoch
and the number of batches it delivered, handed to its
:class:`~kornia_tpose.training.data.sampler.GroupBatchSampler`.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from typing import Any

import torch

from kornia_tpose.training.data.sampler import GroupBatchSampler

__all__ = ["ResumableDataLoader"]


class ResumableDataLoader(torch.utils.data.DataLoader):
    """A data loader of a group batch sampler that resumes where it stopped.

    The sampler is a :class:`~kornia_tpose.training.data.sampler.GroupBatchSampler`.

    A :class:`~torch.utils.data.DataLoader` subclass.
    Its :meth:`state_dict` counts the batches it has *delivered* in the current
    epoch (with worker processes the sampler itself runs ahead), and
    :meth:`load_state_dict` makes the next iteration over that epoch start with the
    batch after them. Lightning calls both by itself (``trainer.fit(...,
    ckpt_path=...)``); in a hand-written loop, save ``loader.state_dict()`` with the
    model and call ``loader.load_state_dict(...)`` before iterating again.

    The loader owns a random generator (``generator``, seeded with the sampler's
    seed unless given) for its worker seeds, so that starting an iteration does not
    draw from torch's global generator, which the training's dropout uses: the
    global stream then does not depend on where a run was interrupted. A dataset
    that draws random numbers itself (augmentation) in worker processes is not
    replayed exactly after a resume in the middle of an epoch.

    Args:
        dataset: the dataset the sampler's indices point into.
        batch_sampler: the :class:`~kornia_tpose.training.data.sampler.GroupBatchSampler`.
        **kwargs: any other :class:`~torch.utils.data.DataLoader` argument
            (``collate_fn``, ``num_workers``, ``pin_memory``...) but ``batch_size``,
            ``shuffle``, ``sampler`` and ``drop_last``, which belong to the sampler.

    Raises:
        TypeError: when ``batch_sampler`` is not a
            :class:`~kornia_tpose.training.data.sampler.GroupBatchSampler`.
        ValueError: naming the argument, when ``batch_size``, ``shuffle``,
            ``sampler`` or ``drop_last`` is given.

    Example:
        >>> sampler = GroupBatchSampler([0, 0, 1, 1, 2, 2], frames_per_group=None,
        ...                             shuffle=False)
        >>> loader = ResumableDataLoader(list(range(6)), sampler)
        >>> first = next(iter(loader))
        >>> state = loader.state_dict()
        >>> state["epoch"], state["batches"]
        (0, 1)
        >>> again = ResumableDataLoader(list(range(6)), GroupBatchSampler(
        ...     [0, 0, 1, 1, 2, 2], frames_per_group=None, shuffle=False))
        >>> again.load_state_dict(state)
        >>> [batch.tolist() for batch in again]
        [[2, 3], [4, 5]]
    """

    def __init__(self, dataset: Any, batch_sampler: GroupBatchSampler, **kwargs: Any) -> None:
        if not isinstance(batch_sampler, GroupBatchSampler):
            raise TypeError("batch_sampler: expected a GroupBatchSampler, got "
                            f"{type(batch_sampler).__name__}")
        for name in ("batch_size", "shuffle", "sampler", "drop_last"):
            if name in kwargs:
                raise ValueError(f"{name}: not an argument of ResumableDataLoader (the "
                                 "GroupBatchSampler makes the batches), got "
                                 f"{name}={kwargs[name]!r}")
        if kwargs.get("generator") is None:
            kwargs["generator"] = torch.Generator().manual_seed(batch_sampler.seed)
        super().__init__(dataset, batch_sampler=batch_sampler, **kwargs)
        self._delivered = (batch_sampler.epoch, 0)

    def __iter__(self) -> Iterator[Any]:
        sampler = self.batch_sampler
        start = sampler._resume[1] if (sampler._resume is not None
                                       and sampler._resume[0] == sampler.epoch) else 0
        epoch = sampler.epoch
        self._delivered = (epoch, start)
        for number, batch in enumerate(super().__iter__(), start=start + 1):
            self._delivered = (epoch, number)
            yield batch

    def state_dict(self) -> dict[str, int]:
        """``{"epoch", "batches", "num_replicas"}``: the batches delivered so far.

        Returns:
            The sampler's state at that position
            (:meth:`~kornia_tpose.training.data.sampler.GroupBatchSampler.state_at`).

        Raises:
            ValueError: naming ``rank``, when the sampler's rank is not in
                ``[0, num_replicas)`` (its ``rank`` argument, or the process group's).
        """
        epoch, batches = self._delivered
        if epoch != self.batch_sampler.epoch:  # set_epoch since: not started yet
            epoch, batches = self.batch_sampler.epoch, 0
        return self.batch_sampler.state_at(epoch, batches)

    def load_state_dict(self, state: Mapping[str, int]) -> None:
        """Go on after the batches of ``state``.

        See :meth:`~kornia_tpose.training.data.sampler.GroupBatchSampler.load_state_dict`.

        Args:
            state: what :meth:`state_dict` returned (``"epoch"``, ``"batches"`` and
                ``"num_replicas"``).

        Raises:
            ValueError: naming ``state``, when it is not a mapping with ``"epoch"`` and
                ``"batches"``; naming ``state['epoch']`` or ``state['batches']``, when
                one is not an integer >= 0, or ``batches`` is more than the batches of
                an epoch; naming ``rank``, as :meth:`state_dict`.

        Warns:
            UserWarning: when the state was saved with another number of processes
                (the epoch then starts from its first batch).
        """
        self.batch_sampler.load_state_dict(state)
        self._delivered = (self.batch_sampler.epoch, 0)
