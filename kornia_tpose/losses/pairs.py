"""Pairs of frames of the same group (same clip, or same instant in multi-view)."""

from __future__ import annotations

from typing import Literal

import torch

from kornia_tpose.core.check import (
    ShapeError,
    check_choice,
    check_finite,
    check_floating,
    check_same_device,
    check_shape,
    check_tensor,
    value_checks_enabled,
)
from kornia_tpose.losses.penalties import Penalty, apply_penalty, check_penalty
from kornia_tpose.losses.reduction import Reduction, check_reduction, reduce_loss

__all__ = [
    "PairMode",
    "PAIR_MODES",
    "check_group",
    "check_pairs",
    "first_in_group",
    "group_pairs",
    "group_pairs_naive",
    "pairwise_penalty",
]

PairMode = Literal["all", "consecutive"]
PAIR_MODES = ("all", "consecutive")


def check_pairs(pairs: object) -> None:
    """Check a pair mode: ``"all"`` or ``"consecutive"`` (see :func:`group_pairs`).

    Args:
        pairs: the pair mode given.

    Raises:
        ValueError: naming ``pairs``, what was expected and what came.
    """
    check_choice(pairs, PAIR_MODES, "pairs")


def check_group(group: torch.Tensor, batch_size: int | None = None, name: str = "group") -> None:
    """Check that ``group`` is a 1D integer tensor (of length ``batch_size`` when given).

    Args:
        group: the group ids to check.
        batch_size: the length ``group`` must have; any length when ``None``.
        name: the argument's name, used in the messages.

    Raises:
        TypeError: when ``group`` is not an integer tensor.
        ShapeError: when its shape is not ``(batch_size,)``.
        ValueError: on the meta device (the pairs depend on the ids' values).
    """
    check_tensor(group, name)
    if group.is_floating_point() or group.is_complex() or group.dtype == torch.bool:
        raise TypeError(f"{name}: expected an integer tensor of group ids, got {group.dtype}")
    check_shape(group, ["B"], name, None if batch_size is None else {"B": batch_size})
    if group.is_meta:
        raise ValueError(
            f"{name}: expected group ids with values (the pairs depend on them), got a "
            "tensor on the meta device"
        )


def group_pairs(
    group: torch.Tensor, mode: PairMode = "all"
) -> tuple[torch.Tensor, torch.Tensor]:
    """The index pairs ``(i, j)`` of batch elements that share a group id.

    Convention:
        Every returned pair has ``i < j`` (``i`` comes first in the batch) and
        ``group[i] == group[j]``; elements of different groups are never paired and
        an element is never paired with itself. ``"all"`` gives every such pair,
        ordered by ``i`` then ``j``; ``"consecutive"`` pairs each element with the
        next element of the same group in batch order (a group of ``n`` frames gives
        ``n - 1`` pairs), ordered by group id then batch order. A group with a single
        element gives no pair.

    Args:
        group: ``(B,)`` integer group ids (the same clip, or the same instant seen
            from several cameras); the ids need not be sorted nor contiguous.
        mode: ``"all"`` or ``"consecutive"``.

    Returns:
        ``(i, j)``, two ``(P,)`` ``int64`` tensors on ``group``'s device.

    Raises:
        TypeError: when ``group`` is not an integer tensor.
        ShapeError: when ``group`` is not 1-D.
        ValueError: when ``group`` is on the meta device or ``mode`` is not ``"all"``
            or ``"consecutive"``.

    Example:
        >>> import torch
        >>> i, j = group_pairs(torch.tensor([0, 0, 1, 0, 1]))
        >>> torch.stack([i, j]).tolist()
        [[0, 0, 1, 2], [1, 3, 3, 4]]
        >>> i, j = group_pairs(torch.tensor([0, 0, 1, 0, 1]), mode="consecutive")
        >>> torch.stack([i, j]).tolist()
        [[0, 1, 2], [1, 3, 4]]
    """
    check_group(group)
    check_choice(mode, PAIR_MODES, "mode")
    if mode == "all":
        same = group[:, None] == group[None, :]
        i, j = torch.triu(same, diagonal=1).nonzero(as_tuple=True)
        return i, j
    sorted_group, order = torch.sort(group, stable=True)
    link = (sorted_group[1:] == sorted_group[:-1]).nonzero(as_tuple=True)[0]
    return order[link], order[link + 1]


def group_pairs_naive(group: torch.Tensor, mode: PairMode = "all") -> list[tuple[int, int]]:
    """Slow, obviously correct reference for :func:`group_pairs` (a Python double loop).

    Args:
        group: ``(B,)`` integer group ids.
        mode: ``"all"`` or ``"consecutive"``.

    Returns:
        The pairs as a list of ``(i, j)`` tuples in the same order.

    Raises:
        ValueError: when ``mode`` is not ``"all"`` or ``"consecutive"``.
    """
    check_choice(mode, PAIR_MODES, "mode")
    ids = [int(g) for g in group.tolist()]
    pairs = []
    if mode == "all":
        for i in range(len(ids)):
            for j in range(i + 1, len(ids)):
                if ids[i] == ids[j]:
                    pairs.append((i, j))
        return pairs
    for gid in sorted(set(ids)):
        members = [k for k, g in enumerate(ids) if g == gid]
        pairs.extend(zip(members[:-1], members[1:]))
    return pairs


def first_in_group(group: torch.Tensor) -> torch.Tensor:
    """For each element, the batch index of the first element of its group.

    Args:
        group: ``(B,)`` integer group ids.

    Returns:
        ``(B,)`` the index of the first element of each element's group.

    Raises:
        TypeError: when ``group`` is not an integer tensor.
        ShapeError: when ``group`` is not 1-D.
        ValueError: when ``group`` is on the meta device.

    Example:
        >>> import torch
        >>> first_in_group(torch.tensor([3, 1, 3, 1, 5])).tolist()
        [0, 1, 0, 1, 4]
    """
    check_group(group)
    same = group[:, None] == group[None, :]
    return same.to(torch.uint8).argmax(dim=1)


def pairwise_penalty(
    values: torch.Tensor,
    group: torch.Tensor,
    *,
    pairs: PairMode = "all",
    penalty: Penalty = "l2",
    eps: float = 1e-3,
    reduction: Reduction = "mean",
) -> torch.Tensor:
    """Mean penalty between the values of paired frames: ``mean rho(x_i - x_j)``.

    The mean runs over the pairs of :func:`group_pairs` and every element of
    ``values[b]``. Without any pair the result is exactly ``0`` with a zero gradient.
    A frame alone in its group is in no pair: it adds nothing to the mean, and its
    values, which are never read, may be anything (NaN included). Every frame needs its
    group id: ``group`` must have one entry per row of ``values``.

    Args:
        values: ``(B, ...)`` floating-point per-frame values (betas, vertices).
        group: ``(B,)`` integer group ids.
        pairs: ``"all"`` or ``"consecutive"``.
        penalty: ``"l1"``, ``"l2"`` (squared) or ``"charbonnier"``.
        eps: the Charbonnier width.
        reduction: ``"mean"`` (the scalar above) or ``"none"``: ``(P,)``, the mean
            penalty of each pair ``(i, j)`` of :func:`group_pairs` (in its order) over
            the elements of ``values[b]``. Every pair has as many elements, so their
            plain mean is the ``"mean"`` value (no pair: ``(0,)``).

    Returns:
        A scalar tensor, or ``(P,)`` with ``reduction="none"``.

    Raises:
        ShapeError: when ``values`` is 0-D or ``group`` is not ``(B,)`` with ``B`` the
            rows of ``values``.
        TypeError: on a non-floating ``values`` or a non-integer ``group``.
        ValueError: on a ``reduction``, ``pairs`` or ``penalty`` not listed above, an
            ``eps`` that is not finite and > 0 with ``"charbonnier"``, a ``group`` on
            the meta device, or tensors on different devices.
        ValueCheckError: on NaN or infinite values in a frame that has a pair (a value
            check, see :mod:`kornia_tpose.core.check`).

    Example:
        >>> import torch
        >>> pairwise_penalty(torch.tensor([[0.0], [2.0], [float("nan")]]),
        ...                  torch.tensor([0, 0, 1]))  # frame 2 is alone: never read
        tensor(4.)
    """
    check_reduction(reduction)
    check_floating(values, "values")
    if values.ndim == 0:
        raise ShapeError(f"values: expected shape (B, ...), got {tuple(values.shape)}")
    check_group(group, values.shape[0])
    check_same_device({"values": values, "group": group})
    check_pairs(pairs)
    check_penalty(penalty, eps)
    i, j = group_pairs(group, pairs)
    if value_checks_enabled():
        paired = torch.zeros(values.shape[0], dtype=torch.bool, device=values.device)
        paired[i] = paired[j] = True
        check_finite(values, "values", paired.view(-1, *[1] * (values.ndim - 1)),
                     "in frames that have a pair")
    residual = apply_penalty(values.index_select(0, i) - values.index_select(0, j), penalty, eps)
    return reduce_loss(residual, reduction, weight=1.0)
