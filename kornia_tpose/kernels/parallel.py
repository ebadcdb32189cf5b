"""Chunks of independent work on a few CPU threads, without touching torch's thread counts."""

from __future__ import annotations

import ctypes
import functools
import os
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor

import torch

__all__ = ["CHUNK_THREADS", "openmp_team", "openmp_team_entry", "run_chunks"]

#: Threads that :func:`run_chunks` uses at most on the CPU.
CHUNK_THREADS = 2


def _loaded_library(fragment: str) -> str | None:
    """The path of a shared library already loaded in this process (Linux), or ``None``."""
    try:
        with open("/proc/self/maps") as maps:
            for line in maps:
                path = line.split()[-1] if line.strip() else ""
                if fragment in os.path.basename(path):
                    return path
    except OSError:
        pass
    return None


#: Where torch's OpenMP runtime may be found among the loaded libraries: GNU's (Linux
#: wheels), LLVM's (macOS) and Intel's (conda builds); each exports OpenMP's API and
#: the ``GOMP_*`` entry points GCC-compiled code calls.
_OPENMP_LIBRARIES = ("libgomp", "libomp", "libiomp5")


def _loaded_function(fragments: Sequence[str], name: str) -> Callable | None:
    """Function ``name`` of the first loaded library matching one of ``fragments``."""
    for fragment in fragments:
        path = _loaded_library(fragment)
        if path is None:
            continue
        try:
            return getattr(ctypes.CDLL(path), name)
        except (OSError, AttributeError):
            continue
    return None


@functools.lru_cache(maxsize=1)
def _thread_local_setters() -> tuple[Callable[[int], object], ...]:
    """The per-thread thread-count setters of the OpenMP and MKL runtimes torch uses.

    ``omp_set_num_threads`` sets the calling thread's own OpenMP ICV and
    ``MKL_Set_Num_Threads_Local`` MKL's count for the calling thread only: neither is
    seen by any other thread (unlike ``torch.set_num_threads``, which also sets the count
    every thread started later takes). Empty where they are not found (then the workers
    run with torch's count).
    """
    setters = []
    for fragments, name in ((_OPENMP_LIBRARIES, "omp_set_num_threads"),
                            (("libtorch_cpu",), "MKL_Set_Num_Threads_Local")):
        function = _loaded_function(fragments, name)
        if function is not None:
            function.argtypes = [ctypes.c_int]
            setters.append(function)
    return tuple(setters)


def openmp_team() -> tuple[int, int]:
    """The team a native kernel shares its work out over, for the calling thread.

    Returns:
        ``(entry, threads)``: :func:`openmp_team_entry` (0: none, the kernel then runs
        on the calling thread) and ``torch.get_num_threads()``, the threads the calling
        thread's torch operations run on.
    """
    return openmp_team_entry(), torch.get_num_threads()


@functools.lru_cache(maxsize=1)
def openmp_team_entry() -> int:
    """The address of ``GOMP_parallel`` in the OpenMP runtime torch's CPU operations use.

    The native kernel runs its batch on a team of the calling thread's
    ``torch.get_num_threads()`` threads through it: the threads torch's own operations
    run on (a second thread pool beside them would fight them for the cores). 0 where
    torch was built without OpenMP or the runtime is not found: the kernel then runs on
    the calling thread.
    """
    if not torch.backends.openmp.is_available():
        return 0
    function = _loaded_function(_OPENMP_LIBRARIES, "GOMP_parallel")
    return 0 if function is None else int(ctypes.cast(function, ctypes.c_void_p).value or 0)


def _limit_this_thread(threads: int) -> None:
    """Let the calling (worker) thread's own operations use ``threads`` intra-op threads."""
    torch.get_num_threads()  # torch's lazy per-thread setup first, so that it keeps ours
    for setter in _thread_local_setters():
        setter(threads)


def run_chunks(
    work: Callable[[slice], None], chunks: Sequence[slice], device: torch.device
) -> None:
    """Call ``work(chunk)`` for every chunk, on the CPU several chunks at once.

    For pipelines of many medium-sized operations (tens to hundreds of thousands of
    elements, gathers, sorts), torch's intra-op parallelism leaves the cores mostly
    idle; running two independent chunks at once on two threads (their operations
    release the GIL) uses them far better. At most
    :data:`~kornia_tpose.kernels.parallel.CHUNK_THREADS` threads and
    never more than ``torch.get_num_threads()``; one chunk at a time, in order, on
    other devices (their kernels are asynchronous already) or with one thread.

    Each worker thread runs its operations on ``torch.get_num_threads() // workers``
    intra-op threads (one on two cores: two workers that each start OpenMP teams of two
    would oversubscribe them, about 10% slower), set for that worker thread alone
    through the OpenMP and MKL runtimes' per-thread settings. No global state changes:
    ``torch.get_num_threads()`` stays what it was in every other thread, during the call
    and after it, and threads started meanwhile get torch's count as usual.

    Args:
        work: writes its chunk's results (into disjoint outputs: chunks may run
            concurrently). Gradient mode is per thread: ``work`` sets its own.
        chunks: the chunks, for example view ranges of a batch.
        device: where the work runs.

    Raises:
        Exception: whatever ``work`` raises, once all submitted chunks have ended.

    Example:
        >>> out = torch.zeros(6)
        >>> def fill(part):
        ...     out[part] = part.start
        >>> run_chunks(fill, [slice(0, 2), slice(2, 4), slice(4, 6)], out.device)
        >>> out
        tensor([0., 0., 2., 2., 4., 4.])
    """
    threads = torch.get_num_threads()
    workers = min(CHUNK_THREADS, threads, len(chunks))
    if torch.device(device).type != "cpu" or workers < 2:
        for chunk in chunks:
            work(chunk)
        return
    intra = max(1, threads // workers)
    with ThreadPoolExecutor(workers, initializer=_limit_this_thread, initargs=(intra,)) as pool:
        for done in [pool.submit(work, chunk) for chunk in chunks]:
            done.result()
