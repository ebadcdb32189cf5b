"""Compact ``repr`` of the library's output dataclasses and module settings.

The dataclasses that carry tensors (:class:`~kornia_tpose.body.output.BodyOutput`,
:class:`~kornia_tpose.render.fragments.Fragments`, ...) use :func:`dataclass_repr` as
their ``__repr__``: a tensor prints as its shape, dtype and device instead of its
values, so ``print(out)`` stays a few lines whatever the batch. The ``extra_repr`` of
the modules (``print(loss)``) lists their settings with :func:`settings_repr`.

Example:
    >>> import torch
    >>> from dataclasses import dataclass
    >>> @dataclass
    ... class Out:
    ...     points: torch.Tensor
    ...     count: int
    ...     __repr__ = dataclass_repr
    >>> Out(torch.zeros(2, 5, 3), 5)
    Out(points=Tensor(shape=(2, 5, 3), dtype=float32, device=cpu), count=5)
    >>> describe(torch.tensor(0.25, requires_grad=True))
    'Tensor(0.25, dtype=float32, device=cpu, requires_grad=True)'
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping

import numpy as np
import torch

__all__ = ["dataclass_repr", "describe", "settings_repr"]

#: The longest line a container is kept on before its items go one per line.
_WIDTH = 88
#: The most items of a list or tuple shown (the rest is counted).
_MAX_ITEMS = 32
_INDENT = "    "


def _dtype_name(dtype: torch.dtype) -> str:
    return str(dtype).removeprefix("torch.")


def _item_text(value: object) -> str:
    """A tensor's value: six significant digits for a float (float32's ~7)."""
    if isinstance(value, float):
        return format(value, ".6g")
    return repr(value)


def _tensor(value: torch.Tensor) -> str:
    parts = []
    if value.dim() == 0 and not value.is_meta:
        parts.append(_item_text(value.detach().item()))
    else:
        parts.append(f"shape={tuple(value.shape)}")
    parts.append(f"dtype={_dtype_name(value.dtype)}")
    parts.append(f"device={value.device}")
    if value.requires_grad:
        parts.append("requires_grad=True")
    return f"Tensor({', '.join(parts)})"


def _array(value: np.ndarray) -> str:
    return f"ndarray(shape={tuple(value.shape)}, dtype={value.dtype})"


def _has_generated_repr(value: object) -> bool:
    """Whether ``value`` is a dataclass instance printed by a repr that dataclasses wrote."""
    if not dataclasses.is_dataclass(value) or isinstance(value, type):
        return False
    method = type(value).__repr__
    return method is dataclass_repr or hasattr(method, "__wrapped__")


def _block(name: str, items: list[tuple[str, str]], open_: str, close: str, level: int) -> str:
    """``name(a=1, b=2)`` on one line when short, else one item per line."""
    one_line = f"{name}{open_}{', '.join(k + v for k, v in items)}{close}"
    if "\n" not in one_line and len(_INDENT * level) + len(one_line) <= _WIDTH:
        return one_line
    inner = _INDENT * (level + 1)
    lines = [f"{inner}{k}{v}," for k, v in items]
    return "\n".join([f"{name}{open_}", *lines, f"{_INDENT * level}{close}"])


def _dataclass(value: object, level: int) -> str:
    """The fields with ``repr=True``, but those left at a default of ``None``."""
    items = []
    for f in dataclasses.fields(value):
        field_value = getattr(value, f.name)
        if f.repr and not (field_value is None and f.default is None):
            items.append((f"{f.name}=", _format(field_value, level + 1)))
    return _block(type(value).__qualname__, items, "(", ")", level)


def _format(value: object, level: int) -> str:
    if isinstance(value, torch.Tensor):
        return _tensor(value)
    if isinstance(value, np.ndarray):
        return _array(value)
    if _has_generated_repr(value):
        return _dataclass(value, level)
    if isinstance(value, Mapping):
        items = [(f"{k!r}: ", _format(v, level + 1)) for k, v in value.items()]
        return _block("", items, "{", "}", level)
    if isinstance(value, (list, tuple)) and type(value) in (list, tuple):
        shown = [("", _format(v, level + 1)) for v in value[:_MAX_ITEMS]]
        if len(value) > _MAX_ITEMS:
            shown.append(("", f"... ({len(value)} items)"))
        open_, close = ("[", "]") if isinstance(value, list) else ("(", ")")
        if isinstance(value, tuple) and len(value) == 1:
            close = ",)"
        return _block("", shown, open_, close, level)
    if isinstance(value, np.generic):
        return repr(value.item())
    return repr(value)


def describe(value: object) -> str:
    """A compact text for one value: tensors and arrays by shape, dtype and device.

    A 0-d tensor shows its value instead of its shape, and ``requires_grad=True``
    appears only when set. Dataclasses (with a repr dataclasses wrote, or
    :func:`dataclass_repr`), mappings, lists and tuples are described item by item;
    anything else is its ``repr``.

    Args:
        value: any object.

    Returns:
        The text (several lines for a long container).

    Example:
        >>> import torch
        >>> describe(torch.zeros(2, 24, 3, dtype=torch.float64))
        'Tensor(shape=(2, 24, 3), dtype=float64, device=cpu)'
        >>> describe({"scale": torch.ones(()), "root": 0})
        "{'scale': Tensor(1, dtype=float32, device=cpu), 'root': 0}"
    """
    return _format(value, 0)


def dataclass_repr(self: object) -> str:
    """A ``__repr__`` for dataclasses holding tensors: ``Name(field=..., ...)``.

    Set it in the class body (``__repr__ = dataclass_repr``; dataclasses keeps a
    ``__repr__`` defined there); each field (those with ``repr=True``) is shown by
    :func:`describe`, on one line when it fits, else one field per line. A field
    left at its default ``None`` is left out (a field that is ``None`` without
    being optional is shown).

    Args:
        self: a dataclass instance.

    Returns:
        The text.
    """
    return _dataclass(self, 0)


def settings_repr(**settings: object) -> str:
    """The ``extra_repr`` of a module: ``name=value, ...`` in the order given.

    Args:
        settings: the settings, each shown by :func:`describe`.

    Returns:
        The text, e.g. ``"penalty='l2', eps=0.001"``.

    Example:
        >>> settings_repr(penalty="l2", eps=1e-3, root=(1, 2))
        "penalty='l2', eps=0.001, root=(1, 2)"
    """
    return ", ".join(f"{name}={describe(value)}" for name, value in settings.items())
