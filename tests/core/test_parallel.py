import threading

import pytest
import torch

from kornia_tpose.core.parallel import CHUNK_THREADS, run_chunks


def test_every_chunk_runs_once_into_disjoint_outputs():
    out = torch.zeros(10, dtype=torch.long)
    chunks = [slice(i, min(i + 3, 10)) for i in range(0, 10, 3)]

    def work(part):
        out[part] += torch.arange(part.start, part.stop)

    run_chunks(work, chunks, torch.device("cpu"))
    assert out.tolist() == list(range(10))


def test_threads_at_most_chunk_threads_and_torch_threads():
    seen = set()
    lock = threading.Lock()

    def work(part):
        with lock:
            seen.add(threading.get_ident())

    run_chunks(work, [slice(i, i + 1) for i in range(8)], torch.device("cpu"))
    assert 1 <= len(seen) <= min(CHUNK_THREADS, torch.get_num_threads())
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        seen.clear()
        run_chunks(work, [slice(i, i + 1) for i in range(4)], torch.device("cpu"))
        assert seen == {threading.get_ident()}  # one thread: in the caller, in order
    finally:
        torch.set_num_threads(previous)


def test_an_error_in_a_chunk_is_raised():
    def work(part):
        if part.start == 2:
            raise ValueError("chunk 2 failed")

    with pytest.raises(ValueError, match="chunk 2 failed"):
        run_chunks(work, [slice(i, i + 1) for i in range(4)], torch.device("cpu"))


@pytest.mark.parametrize("threads", [2, 4])
def test_workers_get_their_share_of_threads_and_the_callers_count_is_kept(threads):
    """One intra-op thread per worker on two cores, more on larger machines."""
    previous = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        counts = []
        lock = threading.Lock()

        def work(part):
            with lock:
                counts.append(torch.get_num_threads())

        run_chunks(work, [slice(i, i + 1) for i in range(4)], torch.device("cpu"))
        assert counts == [threads // min(CHUNK_THREADS, threads)] * 4
        assert counts[0] == (1 if threads == 2 else 2)
        assert torch.get_num_threads() == threads
        later = []
        thread = threading.Thread(target=lambda: later.append(torch.get_num_threads()))
        thread.start()
        thread.join()
        assert later == [threads]  # threads started afterwards get the caller's count
    finally:
        torch.set_num_threads(previous)
