"""Whether the code runs under graph capture or a function transform.

Some CPU speed-ups hold hidden state between calls (MKL packs of a constant matrix,
kept scratch buffers). That state has no place where PyTorch records or transforms
the computation instead of just running it: ``torch.compile``, ``torch.jit`` tracing
(and so ONNX export) and the ``torch.func`` transforms (vmap, grad, jacrev...). There
the plain operations are used.

The ``torch.func`` transforms refuse more: a custom ``torch.autograd.Function`` without
a ``setup_context`` (the hand-written backwards of skinning and placement) cannot run
under them at all, so there (:func:`functorch_active`) the plain PyTorch expressions
run, without any custom function.
"""

from __future__ import annotations

import torch


def capture_active() -> bool:
    """Whether ``torch.compile``, ``torch.jit`` tracing or a ``torch.func`` transform is active.

    Example:
        >>> capture_active()
        False
    """
    if torch.compiler.is_compiling() or torch.jit.is_tracing():
        return True
    return functorch_active()


def functorch_active() -> bool:
    """Whether a ``torch.func`` transform (vmap, grad, jacrev, jvp...) is active.

    Example:
        >>> functorch_active()
        False
        >>> bool(torch.func.vmap(lambda x: torch.tensor(functorch_active()))(torch.zeros(2)).all())
        True
    """
    try:
        return torch._C._functorch.peek_interpreter_stack() is not None
    except AttributeError:  # pragma: no cover - older PyTorch
        return False
