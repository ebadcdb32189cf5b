"""Running a model on a device without moving the caller's model.

``Module.to`` moves a module in place. The demo and the training protocol generate
their synthetic data with a CPU body and fit or train with the same body on the chosen
device, and a caller may reuse the body afterwards: :func:`on_device` gives the module
itself when it is already there, else a copy moved there, so the caller's stays where
it was.
"""

from __future__ import annotations

import copy

import torch

__all__ = ["on_device"]


def on_device(module: torch.nn.Module, device: str | torch.device) -> torch.nn.Module:
    """``module`` itself when all its tensors are on ``device``, else a copy moved there.

    Args:
        module: any module (its parameters and buffers are looked at).
        device: the device wanted; ``"cuda"`` (no index) matches any CUDA device.

    Returns:
        ``module``, or a deep copy of it on ``device`` (``module`` is left as it was).

    Example:
        >>> layer = torch.nn.Linear(2, 2)
        >>> on_device(layer, "cpu") is layer
        True
        >>> moved = on_device(layer, "meta")
        >>> moved.weight.device, layer.weight.device
        (device(type='meta'), device(type='cpu'))
    """
    device = torch.device(device)
    tensors = [*module.parameters(), *module.buffers()]
    if all(t.device.type == device.type and device.index in (None, t.device.index)
           for t in tensors):
        return module
    return copy.deepcopy(module).to(device)
