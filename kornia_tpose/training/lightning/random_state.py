"""The random state of a training process, as plain tensors a checkpoint can hold.

A run resumed from a checkpoint repeats an uninterrupted one only if it goes on with
the random numbers the uninterrupted run would have drawn: torch's global generator
(dropout, and CUDA's on a GPU), numpy's and Python's (third-party augmentation), and
the generators a training object owns. :func:`random_state` captures them,
:func:`set_random_state` puts them back, and :func:`gather_random_states` collects
every process's (each process of a data-parallel run has its own stream).

The state is made of tensors, strings, integers, floats and ``None`` only, so that
``torch.load(..., weights_only=True)`` (Lightning's default for local checkpoints)
reads it.
"""

from __future__ import annotations

import random
from collections.abc import Mapping
from typing import Any

import numpy as np
import torch
import torch.distributed as dist

__all__ = ["gather_random_states", "random_state", "set_random_state"]

_KEYS = ("torch", "cuda", "numpy", "python", "generators")


def random_state(generators: Mapping[str, torch.Generator] | None = None) -> dict[str, Any]:
    """The state of the global generators and of ``generators``.

    The global generators: torch's (CPU, and CUDA once initialised), numpy's and
    Python's.

    Args:
        generators: other generators to capture, by name.

    Returns:
        A dict with the keys ``"torch"``, ``"cuda"`` (``None`` until CUDA is
        initialised), ``"numpy"``, ``"python"`` and ``"generators"``, its arrays as
        tensors (it saves with ``torch.save(..., weights_only=True)``).

    Example:
        >>> import torch
        >>> state = random_state()
        >>> first = torch.rand(3)
        >>> set_random_state(state)
        >>> bool((torch.rand(3) == first).all())
        True
    """
    kind, keys, pos, has_gauss, cached = np.random.get_state()
    version, internal, gauss = random.getstate()
    cuda = None
    if torch.cuda.is_available() and torch.cuda.is_initialized():
        cuda = torch.cuda.get_rng_state_all()
    return {
        "torch": torch.get_rng_state(),
        "cuda": cuda,
        "numpy": {"kind": str(kind), "keys": torch.from_numpy(keys.astype(np.int64)),
                  "pos": int(pos), "has_gauss": int(has_gauss), "cached": float(cached)},
        "python": {"version": int(version), "internal": torch.tensor(internal, dtype=torch.int64),
                   "gauss": gauss},
        "generators": {name: g.get_state() for name, g in (generators or {}).items()},
    }


def set_random_state(state: Mapping[str, Any],
                     generators: Mapping[str, torch.Generator] | None = None) -> None:
    """Put back a :func:`random_state` (and the states of ``generators``, by name).

    Args:
        state: what :func:`random_state` returned.
        generators: generators to set, by name, each from the state saved under its
            name (``state`` may hold more).

    Raises:
        ValueError: ``state`` is not a :func:`random_state`, or lacks one of
            ``generators``.
    """
    if not isinstance(state, Mapping) or set(state) != set(_KEYS):
        got = sorted(state) if isinstance(state, Mapping) else type(state).__name__
        raise ValueError(f"state: expected a random_state() with keys {list(_KEYS)}, got {got}")
    saved = state["generators"]
    missing = sorted(set(generators or {}) - set(saved))
    if missing:
        raise ValueError(f"state: has no saved state for the generators {missing}; "
                         f"it has {sorted(saved)}")
    torch.set_rng_state(state["torch"])
    if state["cuda"] is not None and torch.cuda.is_available():
        if len(state["cuda"]) == torch.cuda.device_count():
            torch.cuda.set_rng_state_all(state["cuda"])
        else:
            torch.cuda.set_rng_state(state["cuda"][torch.cuda.current_device()
                                                   % len(state["cuda"])])
    numpy = state["numpy"]
    np.random.set_state((numpy["kind"], numpy["keys"].numpy().astype(np.uint32), numpy["pos"],
                         numpy["has_gauss"], numpy["cached"]))
    python = state["python"]
    random.setstate((python["version"], tuple(python["internal"].tolist()), python["gauss"]))
    for name, generator in (generators or {}).items():
        generator.set_state(saved[name])


def gather_random_states(state: dict[str, Any]) -> list[dict[str, Any]]:
    """Every process's ``state``, by rank (``[state]`` without a process group).

    A collective: every process of the default group must call it.

    Args:
        state: this process's :func:`random_state`.

    Returns:
        One state per process, by rank, their tensors on the CPU.
    """
    if not (dist.is_available() and dist.is_initialized()) or dist.get_world_size() == 1:
        return [state]
    states: list[Any] = [None] * dist.get_world_size()
    dist.all_gather_object(states, state)
    return [_to_cpu(s) for s in states]


def _to_cpu(value: Any) -> Any:
    if isinstance(value, torch.Tensor):
        return value.cpu()
    if isinstance(value, dict):
        return {k: _to_cpu(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return type(value)(_to_cpu(v) for v in value)
    return value
