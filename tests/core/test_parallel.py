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


def test_on_two_threads_workers_use_one_and_the_callers_count_is_kept():
    previous = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        counts = []
        lock = threading.Lock()

        def work(part):
            with lock:
                counts.append(torch.get_num_threads())

        run_chunks(work, [slice(i, i + 1) for i in range(4)], torch.device("cpu"))
        assert counts == [1, 1, 1, 1]
        assert torch.get_num_threads() == 2
        later = []
        thread = threading.Thread(target=lambda: later.append(torch.get_num_threads()))
        thread.start()
        thread.join()
        assert later == [2]  # threads started afterwards get the caller's count
    finally:
        torch.set_num_threads(previous)


def test_workers_share_the_callers_threads():
    """On larger machines each worker gets its share of the threads, not one."""
    previous = torch.get_num_threads()
    torch.set_num_threads(4)
    try:
        counts = []
        lock = threading.Lock()

        def work(part):
            with lock:
                counts.append(torch.get_num_threads())

        run_chunks(work, [slice(i, i + 1) for i in range(4)], torch.device("cpu"))
        assert counts == [4 // min(CHUNK_THREADS, 4)] * 4
        assert torch.get_num_threads() == 4
    finally:
        torch.set_num_threads(previous)
