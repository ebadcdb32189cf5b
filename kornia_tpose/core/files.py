"""Files written whole or not at all.

Every file the library writes for a user (a converted model, a data folder's
annotations, a cache entry, a command's outputs) goes through :func:`atomic_write`: the
content goes into a new temporary file next to the destination (same folder, so the
same file system), is flushed to the disk, and only then replaces the destination in
one ``os.replace``. A reader sees the old file or the new one, never a part; a failure
or an interruption (``KeyboardInterrupt`` included) leaves the old file as it was and
no temporary file behind. The temporary name is unique per call (the process id and
a random suffix), so processes writing the same destination at once do not write into
each other's file: the last one to finish wins, whole. With ``replace=False`` the
destination is never replaced: the temporary file is linked to its name, which fails
when a file of that name appeared in the meantime (another process wrote it), and
that file is kept (:func:`place_new`).
"""

from __future__ import annotations

import contextlib
import errno
import os
import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import BinaryIO

__all__ = ["atomic_write", "place_new"]


def place_new(source: str | os.PathLike, target: str | os.PathLike) -> None:
    """Move the file ``source`` to the new name ``target``; never replace a ``target``.

    ``os.link`` then ``os.unlink``: the link fails when ``target`` exists, even if it
    appeared a moment before (unlike a check then a rename). On a file system without
    hard links, ``target`` is claimed with an exclusive create, then ``source`` renamed
    onto the claimed (empty) file.

    Raises:
        FileExistsError: ``target`` exists (a file, a folder, a link); ``source`` and
            ``target`` are as they were.
    """
    try:
        os.link(source, target, follow_symlinks=False)
    except FileExistsError:
        raise
    except OSError as error:
        if error.errno not in (errno.EPERM, errno.ENOTSUP, errno.EOPNOTSUPP, errno.EXDEV,
                               errno.EMLINK, errno.ENOSYS):
            raise
        os.close(os.open(target, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600))
        try:
            os.replace(source, target)
        except BaseException:
            os.unlink(target)  # the empty file claimed above
            raise
        return
    os.unlink(source)


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike, *, replace: bool = True) -> Iterator[BinaryIO]:
    """A binary file to write ``path``'s new content into; it replaces ``path`` on success.

    Args:
        path: the destination; its folder must exist. The temporary file is created
            with the process's umask permissions (as ``open`` makes files), exclusively
            (``"xb"``).
        replace: whether an existing ``path`` is replaced. With ``False`` a ``path``
            that exists when the content is complete (created since the caller checked
            it was not there, by another process) is kept, and ``FileExistsError`` raised
            (:func:`place_new`).

    Yields:
        The open temporary file (binary): write into it (``handle.write``,
        ``torch.save(obj, handle)``, ``np.savez(handle, ...)``). On leaving the block
        without an exception it is flushed, synced and renamed onto ``path``; on an
        exception it is removed and the exception goes on.

    Raises:
        FileExistsError: ``replace`` is ``False`` and ``path`` exists once the content
            is complete; nothing was written, ``path`` is as it was.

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
        if replace:
            os.replace(temporary, target)
        else:
            try:
                place_new(temporary, target)
            except FileExistsError:
                raise FileExistsError(f"{target}: expected a new file, but it appeared while "
                                      "it was being written (another process wrote it?); "
                                      "it was kept") from None
    finally:
        temporary.unlink(missing_ok=True)  # gone already after the rename
