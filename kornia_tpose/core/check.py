"""Argument checks shared by every public function.

All checks raise :class:`ShapeError` (a :class:`ValueError`) or :class:`TypeError`
with a message that names the argument, what was expected and what came.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch

__all__ = [
    "ShapeError",
    "check_shape",
    "check_same_device",
    "check_floating",
    "check_tensor",
    "check_choice",
]


class ShapeError(ValueError):
    """A tensor argument has the wrong shape."""


def check_tensor(x: object, name: str) -> torch.Tensor:
    """Raise ``TypeError`` unless ``x`` is a tensor; return it."""
    if not isinstance(x, torch.Tensor):
        raise TypeError(f"{name}: expected a torch.Tensor, got {type(x).__name__}")
    return x


def check_shape(
    x: torch.Tensor,
    spec: Sequence[int | str],
    name: str,
    dims: dict[str, int] | None = None,
) -> dict[str, int]:
    """Check ``x.shape`` against ``spec`` and return the named sizes.

    Args:
        x: the tensor to check.
        spec: the expected shape. An ``int`` entry must match exactly; a ``str`` entry
            names a size (``"B"``, ``"N"``) that must be equal wherever the name repeats,
            and equal to ``dims[name]`` when given; ``"*"`` as the first entry admits any
            number (including zero) of leading dimensions.
        name: the argument's name, used in the message.
        dims: sizes already bound by earlier checks; updated in place and returned.

    Returns:
        The mapping of size names to sizes.

    Raises:
        ShapeError: when the shape does not match.

    Example:
        >>> import torch
        >>> check_shape(torch.zeros(2, 5, 3), ["B", "N", 3], "vertices")
        {'B': 2, 'N': 5}
    """
    check_tensor(x, name)
    dims = {} if dims is None else dims
    spec = list(spec)
    shape = tuple(x.shape)
    lead = spec[:1] == ["*"]
    core = spec[1:] if lead else spec

    def fail() -> ShapeError:
        want = ", ".join(
            str(s) + (f"={dims[s]}" if isinstance(s, str) and s in dims else "") for s in spec
        )
        return ShapeError(f"{name}: expected shape ({want}), got {tuple(shape)}")

    if (lead and len(shape) < len(core)) or (not lead and len(shape) != len(core)):
        raise fail()
    tail = shape[len(shape) - len(core):] if core else ()
    bound = dict(dims)
    for want, got in zip(core, tail):
        if isinstance(want, int):
            if want != got:
                raise fail()
        elif want in bound:
            if bound[want] != got:
                raise fail()
        else:
            bound[want] = got
    dims.update(bound)
    return dims


def check_same_device(tensors: dict[str, torch.Tensor | None]) -> None:
    """Raise ``ValueError`` unless all given (non-``None``) tensors share one device."""
    items = [(k, v) for k, v in tensors.items() if v is not None]
    if not items:
        return
    first_name, first = items[0]
    for key, value in items[1:]:
        if value.device != first.device:
            raise ValueError(
                f"{key}: expected a tensor on {first.device} (the device of {first_name}), "
                f"got one on {value.device}"
            )


def check_floating(x: torch.Tensor, name: str, dtype: torch.dtype | None = None) -> None:
    """Raise ``TypeError`` unless ``x`` is floating point (and of ``dtype`` when given)."""
    check_tensor(x, name)
    if not x.is_floating_point():
        raise TypeError(f"{name}: expected a floating-point tensor, got {x.dtype}")
    if dtype is not None and x.dtype != dtype:
        raise TypeError(f"{name}: expected dtype {dtype}, got {x.dtype}")


def check_choice(value: object, choices: Sequence[object], name: str) -> None:
    """Raise ``ValueError`` unless ``value`` is one of ``choices``."""
    if value not in choices:
        raise ValueError(f"{name}: expected one of {list(choices)}, got {value!r}")
