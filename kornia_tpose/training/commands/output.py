"""The output folders of ``kornia-tpose demo``, ``fit`` and ``train``.

Conventions, shared by the commands:

* ``--out`` is a folder: a path that is a file (or a broken link) is refused, naming
  ``--out``;
* a new or empty ``--out`` is used as it is; a non-empty one only with ``--overwrite``
  (``demo``, ``fit``), and then only when everything in it is one of the command's own
  outputs (:data:`DEMO_OUTPUTS`, :data:`FIT_OUTPUTS`): a folder that holds anything
  else (the user's files, another command's outputs) is refused, never emptied;
* the outputs are written into a temporary folder and renamed into place once all of
  them are complete (:func:`write_outputs`), so that a failure or an interruption
  leaves the previous outputs as they were and no temporary folder; an existing
  ``--out`` stays the same folder (its outputs are replaced inside it), so that
  ``--out .`` leaves the shell in a folder that still exists;
* without ``--overwrite``, outputs that another run wrote to the same ``--out`` while
  this one worked (after its checks) are kept: the final placement fails, with an error
  naming ``--out``, rather than replacing them;
* where the commands' errors name a library argument (``path: ...``), the command
  names its option instead (:func:`option_names`).
"""

from __future__ import annotations

import contextlib
import os
import pickle
import shutil
import signal
import tempfile
import threading
import uuid
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import NamedTuple

from kornia_tpose.core.files import atomic_write, place_new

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

    Args:
        out: the ``--out`` folder (it need not exist yet).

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
    """The previous outputs that :func:`write_outputs` could not delete.

    They were moved aside, into a hidden folder in the output folder, and the new
    outputs are in place; ``reason`` says why.
    """

    path: Path
    reason: str


@contextlib.contextmanager
def _signals_deferred() -> Iterator[None]:
    """Within the block, Ctrl-C and SIGTERM wait: their handlers run once it is done.

    The block is a few renames that must happen all or none. A signal that comes in
    it is recorded and its handler (the one in place before the block) runs after it:
    the Python handler is called, the default action of ``SIG_DFL`` taken
    (``signal.raise_signal``), ``SIG_IGN`` ignored. Outside the main thread, where
    handlers cannot be set, nothing changes.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught: list[tuple[int, object]] = []
    previous = {}
    for signum in (signal.SIGINT, signal.SIGTERM):
        handler = signal.getsignal(signum)
        if handler is None or handler == signal.SIG_IGN:
            continue  # not set from Python (nothing to restore), or ignored
        previous[signum] = handler
        signal.signal(signum, lambda number, frame: caught.append((number, frame)))
    try:
        yield
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)
        for signum, frame in caught:
            handler = previous[signum]
            if callable(handler):
                handler(signum, frame)
            elif handler == signal.SIG_DFL:
                signal.raise_signal(signum)


def _replace_in_place(out: Path, staging: Path, names: Sequence[str], aside: Path) -> None:
    """Move ``out``'s entries into ``aside`` and the staged ``names`` into ``out``.

    All or none: on a failure, what was moved goes back where it was.
    """
    moved: list[tuple[Path, Path]] = []  # (from, to), in order
    try:
        aside.mkdir()
        for entry in sorted(out.iterdir()):
            if entry not in (staging, aside):
                moved.append((entry, aside / entry.name))
                os.rename(*moved[-1])
        for name in names:
            moved.append((staging / name, out / name))
            os.rename(*moved[-1])
    except BaseException:
        for source, target in reversed(moved):
            with contextlib.suppress(OSError):
                os.rename(target, source)
        with contextlib.suppress(OSError):
            aside.rmdir()
        raise


def _place_new(out: Path, staging: Path, names: Sequence[str]) -> str | None:
    """Move the staged ``names`` into ``out``, none of them replacing a file there.

    All or none: when one of the names exists in ``out`` (written there since the run
    started), the ones already placed are taken back and that name is returned.
    """
    placed: list[str] = []
    try:
        for name in names:
            try:
                place_new(staging / name, out / name)
            except FileExistsError:
                for done in reversed(placed):
                    os.rename(out / done, staging / done)
                return name
            placed.append(name)
    except BaseException:
        for done in reversed(placed):
            with contextlib.suppress(OSError):
                os.rename(out / done, staging / done)
        raise
    return None


def _appeared(out: Path, what: str) -> FileExistsError:
    return FileExistsError(
        f"--out: expected a new or empty folder, got {out}, which was new or empty when "
        f"the run started but {what} now (another run wrote there meanwhile?); those files "
        "were kept and nothing was written: run again with another --out, or with "
        "--overwrite to replace them")


def _holds(out: Path) -> str:
    try:
        entries = sorted(p.name for p in out.iterdir())
    except OSError:
        return "is not a folder" if not out.is_dir() else "is not empty"
    return f"holds {_listing(entries)}" if entries else "is not empty"


def write_outputs(out: Path, files: Mapping[str, bytes], *,
                  overwrite: bool = True) -> Leftover | None:
    """Write ``files`` as the contents of the folder ``out``, all of them or none.

    The files are written (and synced) into a temporary folder first: next to a new
    ``out``, which that folder then becomes (one rename); inside an existing ``out``
    (checked by :func:`check_output`: it holds only outputs of an earlier run), whose
    previous entries are then moved into a hidden folder there and the new files into
    ``out`` (renames within ``out``, put back on a failure, with Ctrl-C and SIGTERM
    deferred until they are done), and the previous entries deleted. An existing
    ``out`` is kept, not replaced: the same folder (its inode, permissions, a link to
    it), so that a shell whose working directory it is (``--out .``) stays in it.

    Args:
        out: the output folder.
        files: the name (a file directly in ``out``) and content of every output.
        overwrite: whether files already in ``out`` may be replaced (``--overwrite``).
            Without it, ``out`` was checked new or empty when the command started, and
            outputs that another process wrote there since are kept: a new ``out`` is
            renamed into place only if it is still missing (or an empty folder), and
            in an existing one each file is linked to its name, which fails where that
            name exists (then the files placed are taken back).

    Returns:
        ``None``, or the hidden folder in ``out`` holding the previous outputs when they
        could not be (fully) deleted: the new outputs are in place all the same.

    Raises:
        ValueError: naming ``files``, when a name is not that of a file directly in
            the folder (it holds a path separator).
        FileExistsError: naming ``--out``, without ``overwrite``, when ``out`` has
            become a non-empty folder (or a file) since the command checked it, or one
            of the files appeared in it: nothing is written, the files there are kept.
    """
    out = Path(os.path.abspath(out))
    names = list(files)
    nested = [name for name in names if Path(name).name != name]
    if nested:
        raise ValueError(f"files: expected the names of files directly in the folder, got "
                         f"{nested}")
    tag = uuid.uuid4().hex[:12]
    existing = out.is_dir()
    if not existing:
        out.parent.mkdir(parents=True, exist_ok=True)
    staging = (out if existing else out.parent) / f".{out.name or 'out'}.{tag}.tmp"
    staging.mkdir()  # the permissions of a new folder (the umask's), unlike mkdtemp
    aside = out / f".{out.name or 'out'}.{tag}.old"
    placed = False
    try:
        for name, content in files.items():
            with open(staging / name, "wb") as handle:
                handle.write(content)
                handle.flush()
                os.fsync(handle.fileno())
        if not existing:
            try:
                os.rename(staging, out)  # replaces an empty folder only, never a file
                return None
            except OSError:
                if not (out.exists() or out.is_symlink()):
                    raise
                if not overwrite or not out.is_dir():
                    raise _appeared(out, _holds(out)) from None
            # --overwrite, and a folder appeared at out: replace inside it, as below
            os.rename(staging, out / staging.name)
            staging = out / staging.name
        if not overwrite:
            with _signals_deferred():
                clash = _place_new(out, staging, names)
            if clash is not None:
                raise _appeared(out, f"holds {clash}")
            return None
        with _signals_deferred():
            _replace_in_place(out, staging, names, aside)
            placed = True
    except KeyboardInterrupt as interrupt:
        if placed:  # the signal waited for the renames: the new outputs are in place
            left = _delete_previous(out, aside)
            interrupt.args = (f"the outputs are written to {out}" + (
                f"; the previous ones are left in {left.path}" if left is not None else ""),)
        raise
    finally:
        if staging.exists():
            shutil.rmtree(staging, ignore_errors=True)
    return _delete_previous(out, aside)


def _delete_previous(out: Path, aside: Path) -> Leftover | None:
    """Delete the previous outputs moved into ``aside``; a :class:`Leftover` if that fails."""
    try:
        _remove(aside)
    except OSError as error:
        return Leftover(aside, error.strerror or str(error))
    except KeyboardInterrupt as interrupt:  # Ctrl-C or SIGTERM: say what is where
        interrupt.args = (f"the outputs are written to {out}; the previous ones are left "
                          f"in {aside}",)
        raise
    return None


def write_file(path: Path, content: bytes, *, overwrite: bool = True) -> None:
    """Write ``content`` to ``path`` whole or not at all.

    See :func:`~kornia_tpose.core.files.atomic_write`; without ``overwrite`` an
    existing ``path`` is kept (``FileExistsError``), even one that appeared while the
    content was being written.

    Args:
        path: the file to write.
        content: its whole content.
        overwrite: whether an existing ``path`` may be replaced.

    Raises:
        FileExistsError: without ``overwrite``, when ``path`` exists once the content
            is complete; nothing was written, ``path`` is as it was.
    """
    with atomic_write(path, replace=overwrite) as handle:
        handle.write(content)


@contextlib.contextmanager
def option_names(names: Mapping[str, str]) -> Iterator[None]:
    """Within the block, an error that starts with a library argument names the option.

    Args:
        names: the library argument and the command's option for it
            (``{"path": "--smpl-path"}``): a ``ValueError``, ``OSError`` or
            ``pickle.UnpicklingError`` (a refused pickle) whose message starts with
            ``"path: "`` is raised again as a ``ValueError`` starting with
            ``"--smpl-path: "``.

    Raises:
        ValueError: naming the option, for an error of the block whose message starts
            with one of the library arguments of ``names`` (raised from it); other
            errors pass through unchanged.
    """
    try:
        yield
    except (ValueError, OSError, pickle.UnpicklingError) as error:
        message = str(error)
        for name, option in names.items():
            if message.startswith(f"{name}: "):
                raise ValueError(f"{option}: {message[len(name) + 2:]}") from error
        raise
