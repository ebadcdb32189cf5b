"""Chunks of independent work on a few CPU threads."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor

import torch

__all__ = ["CHUNK_THREADS", "run_chunks"]

#: Threads that :func:`run_chunks` uses at most on the CPU.
CHUNK_THREADS = 2


def run_chunks(
    work: Callable[[slice], None], chunks: Sequence[slice], device: torch.device
) -> None:
    """Call ``work(chunk)`` for every chunk, on the CPU several chunks at once.

    For pipelines of many medium-sized operations (tens to hundreds of thousands of
    elements, gathers, sorts), torch's intra-op parallelism leaves the cores mostly
    idle; running two independent chunks at once on two threads (their operations
    release the GIL) uses them far better. At most :data:`CHUNK_THREADS` threads and
    never more than ``torch.get_num_threads()``; one chunk at a time, in order, on
    other devices (their kernels are asynchronous already) or with one thread.
    Each worker runs its operations on ``torch.get_num_threads() // workers`` intra-op
    threads: one on two cores (two workers that each start OpenMP teams of two would
    oversubscribe them: about 10% slower), the machine's share on larger ones. The
    caller's thread count is left as it was.

    Args:
        work: writes its chunk's results (into disjoint outputs: chunks may run
            concurrently). Gradient mode is per thread: ``work`` sets its own.
        chunks: the chunks, for example view ranges of a batch.
        device: where the work runs.

    Raises:
        Whatever ``work`` raises, once all submitted chunks have ended.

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

    def one_thread(chunk: slice) -> None:
        # The chunks are the parallelism; each worker's own operations get its share of
        # the threads (one on two cores, more on larger machines).
        torch.set_num_threads(intra)
        work(chunk)

    try:
        with ThreadPoolExecutor(workers) as pool:
            for done in [pool.submit(one_thread, chunk) for chunk in chunks]:
                done.result()
    finally:
        torch.set_num_threads(threads)  # threads started later get the caller's count again
