"""Kept scratch buffers: reuse, one per thread and dtype, and where none is kept."""

from __future__ import annotations

import threading

import pytest
import torch

from kornia_tpose.kernels import _workspace as workspace
from kornia_tpose.kernels._capture import capture_active
from kornia_tpose.kernels._workspace import release, scratch


@pytest.fixture(autouse=True)
def _fresh_buffers():
    release()
    yield
    release()


def test_scratch_reuses_the_threads_buffer_and_grows_it():
    like = torch.zeros(1)
    a = scratch(1000, like)
    assert a.shape == (1000,) and a.dtype == torch.float32
    assert scratch(400, like).data_ptr() == a.data_ptr()
    bigger = scratch(5000, like)
    assert bigger.numel() == 5000
    assert scratch(1000, like).data_ptr() == bigger.data_ptr()  # the grown one is kept


def test_scratch_keeps_one_buffer_per_dtype():
    a = scratch(100, torch.zeros(1))
    b = scratch(100, torch.zeros(1, dtype=torch.float64))
    assert b.dtype == torch.float64 and a.data_ptr() != b.data_ptr()
    assert scratch(100, torch.zeros(1)).data_ptr() == a.data_ptr()


def test_threads_get_their_own_buffers():
    mine = scratch(1000, torch.zeros(1)).data_ptr()
    theirs = []
    thread = threading.Thread(target=lambda: theirs.append(scratch(1000, torch.zeros(1))))
    thread.start()
    thread.join()
    assert theirs[0].data_ptr() != mine


def test_large_requests_are_fresh_and_not_kept():
    like = torch.zeros(1)
    a = scratch(64, like, max_bytes=1024)
    big = scratch(1024, like, max_bytes=1024)  # 4096 bytes > 1024
    assert big.numel() == 1024
    assert scratch(64, like, max_bytes=1024).data_ptr() == a.data_ptr()
    assert big.data_ptr() != a.data_ptr()


def test_other_devices_get_fresh_tensors():
    like = torch.zeros(1, device="meta")
    out = scratch(10, like)
    assert out.device.type == "meta" and out.shape == (10,)
    assert workspace._buffers() == {}


def test_no_kept_buffer_under_capture(monkeypatch):
    monkeypatch.setattr(workspace, "capture_active", lambda: True)
    scratch(10, torch.zeros(1))
    assert workspace._buffers() == {}


@pytest.mark.filterwarnings("ignore:`torch.jit.trace` is deprecated:DeprecationWarning")
def test_capture_active_sees_tracing_and_function_transforms():
    seen = []

    def record(x):
        seen.append(capture_active())
        return x * 2

    assert not capture_active()
    torch.jit.trace(record, torch.zeros(2), check_trace=False)
    torch.func.vmap(record)(torch.zeros(3, 2))
    assert seen == [True, True]


def test_a_buffer_made_under_inference_mode_is_writable_outside_and_back():
    with torch.inference_mode():
        a = scratch(100, torch.zeros(1))
        a.fill_(1.0)
    b = scratch(100, torch.zeros(1))
    b.fill_(2.0)  # would raise for an inference tensor
    assert b.data_ptr() == a.data_ptr()
    with torch.inference_mode():
        scratch(100, torch.zeros(1)).fill_(3.0)


def test_release_frees_the_buffers():
    scratch(100, torch.zeros(1))
    release()
    assert workspace._buffers() == {}


def test_negative_numel_is_refused():
    with pytest.raises(ValueError, match="numel"):
        scratch(-1, torch.zeros(1))
