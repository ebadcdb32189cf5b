"""The output folders of ``kornia-tpose demo``, ``fit`` and ``train``.

Conventions, shared by the commands:

* ``--out`` is a folder: a path that is a file (or a broken link) is refused, naming
  ``--out``;
* a new or empty ``--out`` is used as it is; a non-empty one only with ``--overwrite``
  (``demo``, ``fit``), and then only when everything in it is one of the command's own
  outputs (:data:`DEMO_OUTPUTS`, :data:`FIT_OUTPUTS`): a folder that holds anything
  else (the user's files, another command's outputs) is refused, never emptied;
* the outputs are written into a temporary folder next to ``--out`` and renamed into
  place once all of them are complete (:func:`write_outputs`), so that a failure or
  an interruption leaves the previous outputs as they were and no temporary folder;
* where the commands' errors name a library argument (``path: ...``), the command
  names its option instead (:func:`option_names`).
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
import uuid
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import NamedTuple

from kornia_tpose.core.files import atomic_write

__all__ = ["DEMO_OUTPUTS", "FIT_OUTPUTS", "Leftover", "check_output", "check_writable",
           "option_names", "write_file", "write_outputs"]

#: The files ``kornia-tpose fit`` writes (all of them, every run).
FIT_OUTPUTS = ("parameters.npz", "fit.json", "loss_curves.png")

#: The files ``kornia-tpose demo`` writes (the pictures only without ``--data``).
DEMO_OUTPUTS = ("results.json", "loss_curves.png", "overlays.png", "texture_maps.png")


def _listing(names: Sequence[str], shown: int = 5) -> str:
    more = f" and {len(names) - shown} more" if len(names) > shown else ""
    return ", ".join(names[:shown]) + more


def check_output(out: Path, overwrite: bool, own: Sequence[str], command: str) -> None:
    """Refuse an ``--out`` that is a file, or a non-empty folder it may not replace.

    Args:
        out: the ``--out`` folder.
        overwrite: whether ``--overwrite`` was given.
        own: the names of the files the command writes (its only outputs).
        command: the subcommand, for the messages (``"fit"``).

    Raises:
        ValueError: when ``out`` is a file or a broken link; when it is a non-empty
            folder and ``overwrite`` is false; when it holds anything that is not one
            of ``own`` (``--overwrite`` replaces the command's outputs only).
    """
    if not (out.exists() or out.is_symlink()):
        return
    if not out.is_dir():
        raise ValueError(f"--out: expected a folder, got {out}, which is "
                         f"{'a broken link' if out.is_symlink() else 'a file'}")
    entries = sorted(p.name + ("/" if p.is_dir() and not p.is_symlink() else "")
                     for p in out.iterdir())
    if not entries:
        return
    if not overwrite:
        raise ValueError(f"--out: expected a new or empty folder, got {out}, which holds "
                         f"{_listing(entries)}; pass --overwrite to replace the outputs of "
                         f"an earlier kornia-tpose {command} there, or choose another --out")
    others = [name for name in entries if name not in own]
    if others:
        raise ValueError(f"--out: --overwrite replaces only the outputs of an earlier "
                         f"kornia-tpose {command} ({', '.join(own)}), got {out}, which also "
                         f"holds {_listing(others)}; nothing was deleted: choose another "
                         "--out (or move those away)")


def check_writable(out: Path) -> None:
    """Refuse an ``--out`` where no file can be created (before the work, not after it).

    A probe file is created and removed in the folder that will hold ``out`` (or,
    when that is missing, in its nearest existing ancestor, where it will be made).

    Raises:
        ValueError: naming ``--out``, when a file is on the way or nothing can be
            created there.
    """
    parent = Path(os.path.abspath(out)).parent
    while not (parent.exists() or parent.is_symlink()):
        parent = parent.parent
    if not parent.is_dir():
        raise ValueError(f"--out: expected a folder path, got {out}, but {parent} is a file")
    try:
        fd, probe = tempfile.mkstemp(dir=parent, prefix=f".{out.name or 'out'}.",
                                     suffix=".probe")
    except OSError as error:
        raise ValueError(f"--out: expected a folder that can be written, got {out}, but no "
                         f"file can be created in {parent} ({error.strerror or error})") \
            from None
    os.close(fd)
    os.unlink(probe)


def _remove(path: Path) -> None:
    if path.is_symlink() or not path.is_dir():
        path.unlink(missing_ok=True)
    else:
        shutil.rmtree(path)


class Leftover(NamedTuple):
    """The previous output folder that :func:`write_outputs` could not delete.

    It was moved aside, and the new outputs are in place; ``reason`` says why.
    """

    path: Path
    reason: str


def write_outputs(out: Path, files: Mapping[str, bytes]) -> Leftover | None:
    """Write ``files`` as the folder ``out``: into a temporary folder, then renamed.

    An existing ``out`` (checked by :func:`check_output`: it holds only outputs of an
    earlier run) is moved aside only once the new folder is complete, and deleted once
    the new one is in place (put back if that rename fails).

    Args:
        out: the output folder.
        files: the name (relative to ``out``) and content of every output.

    Returns:
        ``None``, or the moved-aside previous folder when it could not be (fully)
        deleted: the new outputs are in place all the same.
    """
    out = Path(os.path.abspath(out))
    out.parent.mkdir(parents=True, exist_ok=True)
    staging: Path | None = out.parent / f".{out.name}.{uuid.uuid4().hex[:12]}.tmp"
    staging.mkdir()  # the permissions of a new folder (the umask's), unlike mkdtemp
    old = None
    try:
        for name, content in files.items():
            with open(staging / name, "wb") as handle:
                handle.write(content)
                handle.flush()
                os.fsync(handle.fileno())
        if out.exists() or out.is_symlink():
            old = out.parent / f".{out.name}.{uuid.uuid4().hex[:12]}.old"
            os.rename(out, old)
            try:
                os.rename(staging, out)
            except BaseException:
                os.rename(old, out)
                old = None
                raise
        else:
            os.rename(staging, out)
        staging = None
    finally:
        if staging is not None:
            shutil.rmtree(staging, ignore_errors=True)
    if old is None:
        return None
    try:
        _remove(old)
    except OSError as error:
        return Leftover(old, error.strerror or str(error))
    except KeyboardInterrupt as interrupt:  # Ctrl-C or SIGTERM: say what is where
        interrupt.args = (f"the outputs are written to {out}; the previous ones are left "
                          f"in {old}",)
        raise
    return None


def write_file(path: Path, content: bytes) -> None:
    """Write ``content`` to ``path`` whole or not at all.

    See :func:`~kornia_tpose.core.files.atomic_write`.
    """
    with atomic_write(path) as handle:
        handle.write(content)


@contextlib.contextmanager
def option_names(names: Mapping[str, str]) -> Iterator[None]:
    """Within the block, an error that starts with a library argument names the option.

    Args:
        names: the library argument and the command's option for it
            (``{"path": "--smpl-path"}``): a ``ValueError`` or ``OSError`` whose message
            starts with ``"path: "`` is raised again as a ``ValueError`` starting with
            ``"--smpl-path: "``.
    """
    try:
        yield
    except (ValueError, OSError) as error:
        message = str(error)
        for name, option in names.items():
            if message.startswith(f"{name}: "):
                raise ValueError(f"{option}: {message[len(name) + 2:]}") from error
        raise
