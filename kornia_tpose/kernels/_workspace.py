"""Scratch memory kept between calls for large temporaries on the CPU.

PyTorch's CPU allocator hands large blocks to glibc's ``malloc``, which gives freed
memory back to the kernel whenever the top of its heap holds enough of it (in
particular after another large workload in the same process has run and freed its
tensors). The next allocation then gets fresh pages, and every fresh 4 KiB page costs a
page fault on first touch: 1-3 us each on the virtual machines measured, so 2-6 ms
for the 8 MiB block buffer of skinning, as much as the skinning itself. CUDA's caching
allocator already reuses memory; on the CPU, :func:`scratch` keeps such a buffer.

One buffer per thread and dtype, grown to the largest request up to ``max_bytes``
(larger requests get a fresh tensor), so calls on several threads never share memory.
The buffer's contents are scratch: they are valid only until the next call to
:func:`scratch` on the same thread, and a caller must not let a view of it escape.
Fresh tensors are returned instead on other devices and inside ``torch.compile``,
``torch.jit`` tracing and ``torch.func`` transforms (where a hidden, reused tensor has
no place). :func:`release` frees the calling thread's buffers.
"""

from __future__ import annotations

import threading

import torch

from kornia_tpose.kernels._capture import capture_active

#: Requests above this size get fresh memory (nothing that large is kept).
DEFAULT_MAX_BYTES = 1 << 24

_local = threading.local()


def _buffers() -> dict[torch.dtype, torch.Tensor]:
    buffers = getattr(_local, "buffers", None)
    if buffers is None:
        buffers = _local.buffers = {}
    return buffers


def scratch(
    numel: int, like: torch.Tensor, *, max_bytes: int = DEFAULT_MAX_BYTES
) -> torch.Tensor:
    """A flat tensor of ``numel`` elements of ``like``'s dtype and device, uninitialised.

    On the CPU it is a view of this thread's kept buffer for the dtype (see the module
    docstring), valid until the next :func:`scratch` call on this thread.

    Args:
        numel: number of elements.
        like: a tensor whose dtype and device the result takes.
        max_bytes: above this size a fresh tensor is returned and nothing is kept.

    Example:
        >>> import torch
        >>> a = scratch(1000, torch.zeros(1))
        >>> b = scratch(500, torch.zeros(1))  # the same memory, reused
        >>> a.data_ptr() == b.data_ptr()
        True
    """
    if numel < 0:
        raise ValueError(f"numel: expected a non-negative count, got {numel}")
    nbytes = numel * like.element_size()
    if like.device.type != "cpu" or nbytes > max_bytes or capture_active():
        return like.new_empty(numel)
    buffers = _buffers()
    buffer = buffers.get(like.dtype)
    if buffer is None or buffer.numel() < numel:
        buffers.pop(like.dtype, None)  # free the smaller one first
        # A normal tensor even under inference_mode, so that it can be written later
        # outside it; writing into it inside inference_mode is allowed.
        with torch.inference_mode(False):
            buffer = torch.empty(numel, dtype=like.dtype)
        buffers[like.dtype] = buffer
    return buffer[:numel]


def release() -> None:
    """Free the calling thread's kept buffers."""
    _buffers().clear()
