import importlib
import threading

import pytest
import torch

from kornia_tpose.kernels import parallel
from kornia_tpose.kernels.parallel import CHUNK_THREADS, run_chunks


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
def test_workers_get_their_share_of_threads_and_no_global_count_changes(threads):
    """One intra-op thread per worker on two cores, more on larger machines; the caller's
    count, and the count of a thread started during or after the call, stay torch's."""
    previous = torch.get_num_threads()
    torch.set_num_threads(threads)  # the test's own setting (restored below)
    try:
        def count_in_new_thread():
            seen = []
            thread = threading.Thread(target=lambda: seen.append(torch.get_num_threads()))
            thread.start()
            thread.join()
            return seen[0]

        before = count_in_new_thread()
        counts, meanwhile = [], []
        lock = threading.Lock()

        def work(part):
            with lock:
                counts.append(torch.get_num_threads())
            meanwhile.append(count_in_new_thread())

        run_chunks(work, [slice(i, i + 1) for i in range(4)], torch.device("cpu"))
        if parallel._thread_local_setters():  # the OpenMP runtime was found
            assert counts == [threads // min(CHUNK_THREADS, threads)] * 4
            assert counts[0] == (1 if threads == 2 else 2)
        assert meanwhile == [before] * 4  # a thread started during the call: torch's count
        assert torch.get_num_threads() == threads
        assert count_in_new_thread() == before  # and after it
    finally:
        torch.set_num_threads(previous)


def test_a_library_call_that_runs_chunks_leaves_the_thread_count_alone(monkeypatch):
    """rasterize runs chunks of views on two threads: no call sets torch's count."""
    from kornia_tpose.render.rasterize import rasterize

    before = torch.get_num_threads()
    calls, ran = [], []
    monkeypatch.setattr(torch, "set_num_threads", calls.append)  # would be a global change
    original = parallel.run_chunks

    def spy(work, chunks, device):
        ran.append(len(chunks))
        original(work, chunks, device)

    module = importlib.import_module("kornia_tpose.render.rasterize")
    monkeypatch.setattr(module, "run_chunks", spy)
    gen = torch.Generator().manual_seed(0)
    screen = torch.rand(8, 30, 3, generator=gen) * 16
    faces = torch.randint(0, 30, (40, 3), generator=gen)
    rasterize(screen, faces, (16, 16))
    assert ran and calls == [] and torch.get_num_threads() == before
