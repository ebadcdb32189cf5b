"""The run lock of ``kornia-tpose train``: one run writes an output folder at a time.

A running ``train`` claims its ``--out`` with the file ``OUT/.kornia-tpose-train.lock``
(:data:`LOCK_NAME`), created exclusively and holding the process id, the host and the
start time; a second run on the folder is refused, naming the first. The lock is
removed when the run ends (success, failure or interruption); one left by a killed run
(its process gone, on this host) is stale and taken over. Processes that a DDP launch
started (``LOCAL_RANK`` / ``RANK`` set) run under their launcher's lock.
"""

from __future__ import annotations

import contextlib
import json
import os
import socket
import time
from pathlib import Path

__all__ = ["LOCK_NAME", "claim_output", "ddp_child", "in_use", "lock_holder", "release_output"]

#: The file a running ``train`` claims its ``--out`` with (:func:`claim_output`).
LOCK_NAME = ".kornia-tpose-train.lock"


def ddp_child() -> bool:
    """Whether this process is one that a DDP launch started (not the first one)."""
    return any(os.environ.get(name, "0") not in ("", "0") for name in ("LOCAL_RANK", "RANK"))


def _pid_alive(pid: int) -> bool:
    """Whether the process ``pid`` of this host runs (on Windows: assumed so)."""
    if os.name == "nt":  # os.kill would end it: cannot tell, so it counts as running
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's process
        return True
    return True


def lock_holder(lock: Path) -> str | None:
    """The run that holds ``lock`` in words, ``None`` when none does (no file, or stale).

    A lock whose process (on this host) no longer runs is stale: a killed run's. One of
    another host, or that cannot be read, counts as held.

    Args:
        lock: the lock file (``OUT/LOCK_NAME``).

    Returns:
        The holder in words (pid, host, start time, or why the lock counts as held),
        or ``None``.
    """
    try:
        text = lock.read_text()
    except FileNotFoundError:
        return None
    except OSError as error:
        return f"unreadable lock: {error}"
    try:
        record = json.loads(text)
        pid, host = int(record["pid"]), str(record["host"])
    except (ValueError, KeyError, TypeError):
        return "its lock is being written, or damaged"
    if host == socket.gethostname() and not _pid_alive(pid):
        return None
    return f"pid {pid} on {host}, since {record.get('started', '?')}"


def in_use(out: Path, holder: str) -> ValueError:
    """The error for an ``out`` that the run ``holder`` (in words) has claimed.

    Args:
        out: the ``--out`` folder.
        holder: the run that holds its lock, in words (:func:`lock_holder`).

    Returns:
        The ``ValueError`` naming ``--out`` (returned, not raised).
    """
    lock = out / LOCK_NAME
    return ValueError(f"--out: expected a folder that no other run is writing to, got {out}, "
                      f"which another kornia-tpose train is using ({holder}; it holds {lock}); "
                      f"wait for that run to end, or choose another --out (remove {lock} only "
                      "if no run uses the folder)")


def claim_output(out: Path) -> Path:
    """Create ``out`` (and its parents) and claim it with ``out/LOCK_NAME`` (exclusive create).

    The lock records this process (pid, host, start time); a stale lock (its process
    gone) is replaced. :func:`release_output` removes it.

    Args:
        out: the ``--out`` folder.

    Returns:
        The lock file, ``out/LOCK_NAME``.

    Raises:
        ValueError: naming ``--out``, when another running ``train`` holds the lock.
    """
    out.mkdir(parents=True, exist_ok=True)
    lock = out / LOCK_NAME
    record = json.dumps({"pid": os.getpid(), "host": socket.gethostname(),
                         "started": time.strftime("%Y-%m-%dT%H:%M:%S%z")})
    for attempt in range(2):
        try:
            fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            holder = lock_holder(lock)
            if holder is not None or attempt:
                raise in_use(out, holder or "it took the folder just now") from None
            lock.unlink(missing_ok=True)  # stale: left by a run that was killed
            continue
        with os.fdopen(fd, "w") as file:
            file.write(record)
        return lock
    raise AssertionError("unreachable")


def release_output(lock: Path) -> None:
    """Remove ``lock`` when it is still this process's.

    Args:
        lock: the lock file that :func:`claim_output` returned; one that is missing,
            unreadable or another process's is left alone (no error).
    """
    with contextlib.suppress(OSError, ValueError, KeyError, TypeError):
        if int(json.loads(lock.read_text())["pid"]) == os.getpid():
            lock.unlink()
