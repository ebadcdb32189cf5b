"""Files written whole or not at all.

Every file the library writes for a user (a converted model, a data folder's
annotations, a cache entry, a command's outputs) goes through :func:`atomic_write`: the
content goes into a new temporary file next to the destination (same folder, so the
same file system), is flushed to the disk, and only then replaces the destination in
one ``os.replace``. A reader sees the old file or the new one, never a part; a failure
or an interruption (``KeyboardInterrupt`` included) leaves the old file as it was and
no temporary file behind. The temporary name is unique per call (the process id and
a random suffix), so processes writing the same destination at once do not write into
each other's file: the last one to finish wins, whole.
"""

from __future__ import annotations

import contextlib
import os
import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import BinaryIO

__all__ = ["atomic_write"]


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike) -> Iterator[BinaryIO]:
    """A binary file to write ``path``'s new content into; it replaces ``path`` on success.

    Args:
        path: the destination; its folder must exist. The temporary file is created
            with the process's umask permissions (as ``open`` makes files), exclusively
            (``"xb"``).

    Yields:
        The open temporary file (binary): write into it (``handle.write``,
        ``torch.save(obj, handle)``, ``np.savez(handle, ...)``). On leaving the block
        without an exception it is flushed, synced and renamed onto ``path``; on an
        exception it is removed and the exception goes on.

    Example:
        >>> import tempfile
        >>> folder = Path(tempfile.mkdtemp())
        >>> with atomic_write(folder / "a.txt") as handle:
        ...     _ = handle.write(b"whole")
        >>> (folder / "a.txt").read_bytes(), sorted(p.name for p in folder.iterdir())
        (b'whole', ['a.txt'])
    """
    target = Path(path)
    temporary = target.with_name(f".{target.name}.{os.getpid()}.{uuid.uuid4().hex[:12]}.tmp")
    try:
        with open(temporary, "xb") as handle:
            yield handle
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(temporary, target)
    finally:
        temporary.unlink(missing_ok=True)  # gone already after the rename
