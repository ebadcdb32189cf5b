"""Argument checks shared by every public function.

All checks raise :class:`ShapeError` (a :class:`ValueError`), :class:`ValueCheckError`
(a :class:`ValueError`) or :class:`TypeError` with a message that names the argument,
what was expected and what came.

Two kinds of checks:

* **Type and shape checks** (:func:`check_tensor`, :func:`check_shape`,
  :func:`check_floating`, :func:`check_same_device`, :func:`check_choice`,
  :func:`check_module_input`) read only
  metadata; they are always on. So is :func:`check_faces`, which also reads the
  faces' index range: an index out of range would fail inside an indexing operation
  (on CUDA, abort the process) instead of naming the argument.
* **Value checks** (:func:`check_finite`, :func:`check_rotation`,
  :func:`check_range`) read the tensors' values: non-finite vertices, cameras,
  keypoints or texture values, matrices that are not rotations, 6D rotations whose
  two vectors are zero or parallel, visibilities, confidences or masks out of range,
  keypoints in pixels (the conventions page lists them all). Each costs a reduction
  and, on an accelerator, a synchronisation with the host. They are **on by default**; like kornia's
  checks they can be switched off for speed once the inputs are known to be clean:

  - ``kornia_tpose.core.check.set_value_checks(False)`` (process-wide; ``True``
    turns them back on), or
  - ``with kornia_tpose.core.check.value_checks(False): ...`` (for a block; the
    previous setting comes back on exit), or
  - the environment variable ``KORNIA_TPOSE_VALUE_CHECKS=0`` (read at import;
    ``0``, ``false``, ``no`` or ``off`` switch them off).

  Tensors on the ``meta`` device have no values: the value checks pass them (shape
  inference and deferred initialisation run through the library unchecked); so do
  the batched tensors of ``torch.func.vmap``, which cannot be read per sample.

  :func:`value_checks_enabled` says whether they are on. With the value checks off
  a bad value is not refused: it gives the silent wrong result it would give
  without them (NaN losses, wrong visibility), so switch them off only for
  inputs that have passed them before.
"""

from __future__ import annotations

import contextlib
import math
import os
import threading
from collections.abc import Iterator, Sequence
from numbers import Integral, Real

import torch

__all__ = [
    "ShapeError",
    "ValueCheckError",
    "check_shape",
    "check_same_device",
    "check_floating",
    "check_module_input",
    "check_tensor",
    "check_choice",
    "check_nonnegative",
    "check_positive",
    "is_index",
    "check_channels_first",
    "check_faces",
    "check_finite",
    "check_range",
    "check_rotation",
    "set_value_checks",
    "value_checks",
    "value_checks_enabled",
]


class ShapeError(ValueError):
    """A tensor argument has the wrong shape."""


class ValueCheckError(ValueError):
    """A tensor argument holds values out of its domain (non-finite, not a rotation, ...)."""


def _env_value_checks() -> bool:
    value = os.environ.get("KORNIA_TPOSE_VALUE_CHECKS", "1").strip().lower()
    return value not in ("0", "false", "no", "off")


_VALUE_CHECKS = _env_value_checks()
# Per thread: set while the library recomputes inputs it has already checked.
_CHECKED = threading.local()


def value_checks_enabled() -> bool:
    """Whether the value checks (finiteness, rotations, ranges) run; see the module doc.

    They do not run under ``torch.func.vmap``, whose batched tensors cannot be read
    into a Python ``bool`` (the checks' branches).
    """
    return _VALUE_CHECKS and not getattr(_CHECKED, "active", False) and not _in_vmap()


def _in_vmap() -> bool:
    """Whether a ``torch.func.vmap`` is among the active function transforms."""
    functorch = getattr(torch._C, "_functorch", None)
    if functorch is None or functorch.peek_interpreter_stack() is None:
        return False
    vmap = functorch.TransformType.Vmap
    return any(level.key() == vmap for level in functorch.get_interpreter_stack())


@contextlib.contextmanager
def already_checked() -> Iterator[None]:
    """Skip the value checks in this thread for a block (internal use).

    For a function that has checked its inputs and recomputes them in another form
    (float16 values cast to float32, whose rotations are then off by more than the
    float32 tolerance): the switch of :func:`set_value_checks` is not touched and
    other threads keep their checks.
    """
    previous = getattr(_CHECKED, "active", False)
    _CHECKED.active = True
    try:
        yield
    finally:
        _CHECKED.active = previous


def set_value_checks(enabled: bool) -> None:
    """Switch the value checks on (``True``, the default) or off (``False``) process-wide.

    Args:
        enabled: ``True`` to run the value checks, ``False`` to skip them.

    Raises:
        TypeError: when ``enabled`` is not a ``bool``.

    Example:
        >>> set_value_checks(False)
        >>> value_checks_enabled()
        False
        >>> set_value_checks(True)
    """
    global _VALUE_CHECKS
    if not isinstance(enabled, bool):
        raise TypeError(f"enabled: expected a bool, got {type(enabled).__name__}")
    _VALUE_CHECKS = enabled


@contextlib.contextmanager
def value_checks(enabled: bool) -> Iterator[None]:
    """Run a block with the value checks on or off; the previous setting returns on exit.

    Args:
        enabled: ``True`` to run the value checks in the block, ``False`` to skip them.

    Raises:
        TypeError: when ``enabled`` is not a ``bool`` (on entering the block).

    Example:
        >>> import torch
        >>> with value_checks(False):
        ...     check_finite(torch.tensor([float("nan")]), "x")  # not checked
    """
    previous = _VALUE_CHECKS
    set_value_checks(enabled)
    try:
        yield
    finally:
        set_value_checks(previous)


def _first_index(bad: torch.Tensor) -> tuple[int, ...]:
    return tuple(int(i) for i in bad.nonzero()[0].tolist())


def check_finite(
    x: torch.Tensor, name: str, where: torch.Tensor | None = None, what: str = ""
) -> None:
    """Raise :class:`ValueCheckError` when ``x`` holds NaN or infinite values.

    A value check (see the module doc): skipped when the value checks are off.

    Args:
        x: the tensor.
        name: the argument's name, used in the message.
        where: optional bool mask broadcastable to ``x``: only the values where it is
            ``True`` must be finite (masked-out values do not matter).
        what: optional words on what ``where`` selects, for the message.

    Raises:
        TypeError: when ``x`` is not a tensor.
        ValueCheckError: when a value of ``x`` (where ``where`` is ``True``) is NaN or
            infinite.

    Example:
        >>> import torch
        >>> try:
        ...     check_finite(torch.tensor([0.0, float("nan")]), "vertices")
        ... except ValueCheckError as err:
        ...     print(str(err)[:55])
        vertices: expected finite values, got 1 NaN or infinite
    """
    if not value_checks_enabled():
        return
    check_tensor(x, name)
    if x.is_meta or not (x.is_floating_point() or x.is_complex()):
        return  # a meta tensor has no values to check
    # One pass where all is well: a sum of finite values is finite unless it overflows
    # (then the full check below decides).
    if x.numel() and bool(torch.isfinite(x.detach().sum())):
        return
    bad = ~torch.isfinite(x)
    if where is not None:
        bad = bad & where
    if not bool(bad.any()):
        return
    count = int(bad.sum())
    scope = f" {what}" if what else ""
    raise ValueCheckError(
        f"{name}: expected finite values{scope}, got {count} NaN or infinite value(s) of "
        f"{x.numel()} (the first at index {_first_index(bad)})"
    )


def check_range(
    x: torch.Tensor,
    name: str,
    low: float | None = None,
    high: float | None = None,
) -> None:
    """Raise :class:`ValueCheckError` unless every value of ``x`` is finite and in ``[low, high]``.

    A value check (see the module doc): skipped when the value checks are off.
    ``None`` leaves a side open. Integer and bool tensors are checked against the
    bounds only.

    Args:
        x: the tensor.
        name: the argument's name, used in the message.
        low: the smallest value allowed (inclusive); ``None`` for no lower bound.
        high: the largest value allowed (inclusive); ``None`` for no upper bound.

    Raises:
        TypeError: when ``x`` is not a tensor.
        ValueCheckError: when a value of ``x`` is NaN, infinite or out of
            ``[low, high]``.

    Example:
        >>> import torch
        >>> try:
        ...     check_range(torch.tensor([0.5, 2.0]), "visibility", 0.0, 1.0)
        ... except ValueCheckError as err:
        ...     print(str(err)[:67])
        visibility: expected values in [0.0, 1.0], got values in [0.5, 2.0]
    """
    if not value_checks_enabled():
        return
    check_tensor(x, name)
    if x.is_meta or x.numel() == 0 or x.dtype == torch.bool:
        return
    # One pass where all is well: extremes that are finite and within the bounds (NaN
    # propagates into both; otherwise the full checks below report what is wrong).
    low_value, high_value = torch.aminmax(x.detach())
    low_value, high_value = float(low_value), float(high_value)
    if (math.isfinite(low_value) and math.isfinite(high_value)
            and (low is None or low_value >= low) and (high is None or high_value <= high)):
        return
    check_finite(x, name)
    bad = torch.zeros_like(x, dtype=torch.bool)
    if low is not None:
        bad |= x < low
    if high is not None:
        bad |= x > high
    if not bool(bad.any()):
        return
    span = f"[{'-inf' if low is None else low}, {'inf' if high is None else high}]"
    raise ValueCheckError(
        f"{name}: expected values in {span}, got values in [{float(x.min())}, "
        f"{float(x.max())}] (the first out of range at index {_first_index(bad)})"
    )


def check_rotation(x: torch.Tensor, name: str, tol: float = 1e-3) -> None:
    """Raise :class:`ValueCheckError` unless every ``(..., 3, 3)`` matrix is a rotation.

    A rotation has ``R^T R = I`` and ``det R = +1``; the check allows ``tol`` on
    every entry of ``R^T R - I`` and on ``det R - 1`` and reports the largest
    deviation (a zero matrix deviates by 1 in both); float16 and bfloat16 matrices get
    eight times their machine epsilon when that is larger. The shape is not checked here.
    A value check (see the module doc): skipped when the value checks are off.

    Args:
        x: ``(..., 3, 3)`` matrices.
        name: the argument's name, used in the message.
        tol: the largest deviation allowed on each entry of ``R^T R - I`` and on
            ``det R - 1``.

    Raises:
        TypeError: when ``x`` is not a tensor.
        ValueCheckError: when ``x`` holds NaN or infinite values or a matrix deviates
            from a rotation by more than ``tol``.

    Example:
        >>> import torch
        >>> check_rotation(torch.eye(3)[None], "rotation")
        >>> try:
        ...     check_rotation(torch.zeros(1, 3, 3), "rotation")
        ... except ValueCheckError as err:
        ...     print(str(err)[77:])
        got a largest deviation of 1 from R^T R = I and 1 from det R = 1 (matrix at index (0,))
    """
    if not value_checks_enabled():
        return
    check_finite(x, name)
    if x.is_meta or x.numel() == 0:
        return
    if x.is_floating_point() and torch.finfo(x.dtype).bits <= 16:
        tol = max(tol, 8 * torch.finfo(x.dtype).eps)  # half precision rounds to ~1e-3
    r = x.detach().to(torch.float64) if x.dtype != torch.float64 else x.detach()
    eye = torch.eye(3, dtype=r.dtype, device=r.device)
    ortho = (r.transpose(-1, -2) @ r - eye).abs().amax(dim=(-1, -2))
    det = (torch.linalg.det(r) - 1).abs()
    worst = torch.maximum(ortho, det)
    bad = worst > tol
    if not bool(bad.any()):
        return
    flat = int(worst.reshape(-1).argmax())
    index = (tuple(int(i) for i in torch.unravel_index(torch.tensor(flat), worst.shape))
             if worst.ndim else ())
    raise ValueCheckError(
        f"{name}: expected rotation matrices (R^T R = I and det R = 1 within {tol:g}), got "
        f"a largest deviation of {float(ortho.reshape(-1)[flat]):.3g} from R^T R = I and "
        f"{float(det.reshape(-1)[flat]):.3g} from det R = 1 (matrix at index {index})"
    )


def check_tensor(x: object, name: str) -> torch.Tensor:
    """Raise ``TypeError`` unless ``x`` is a tensor; return it.

    Args:
        x: the object to check.
        name: the argument's name, used in the message.

    Returns:
        ``x``, unchanged.

    Raises:
        TypeError: when ``x`` is not a :class:`torch.Tensor`.
    """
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
    """Raise ``ValueError`` unless all given (non-``None``) tensors share one device.

    Args:
        tensors: the tensors by argument name (the names are used in the message);
            ``None`` values are skipped. The first tensor's device is the reference.

    Raises:
        ValueError: when a tensor is on another device than the first one.
    """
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
    """Raise ``TypeError`` unless ``x`` is floating point (and of ``dtype`` when given).

    Args:
        x: the tensor.
        name: the argument's name, used in the message.
        dtype: the exact dtype required; any floating-point dtype when ``None``.

    Raises:
        TypeError: when ``x`` is not a tensor, not floating point, or not of ``dtype``.
    """
    check_tensor(x, name)
    if not x.is_floating_point():
        raise TypeError(f"{name}: expected a floating-point tensor, got {x.dtype}")
    if dtype is not None and x.dtype != dtype:
        raise TypeError(f"{name}: expected dtype {dtype}, got {x.dtype}")


def check_module_input(x: torch.Tensor, module: torch.nn.Module, name: str) -> None:
    """Raise ``TypeError`` unless ``x`` has the dtype and device of ``module``'s parameters.

    A float64 batch given to a float32 network (or a CPU batch to a CUDA one) would
    fail inside a convolution or a matrix product with a message that names neither.
    Under ``torch.autocast`` for ``x``'s device a dtype different from the
    parameters' is what mixed precision does, and is accepted. A module without
    parameters accepts anything.

    Args:
        x: the tensor given to ``module``.
        module: the module; the dtype and device of its first parameter are the
            reference.
        name: the argument's name, used in the message.

    Raises:
        TypeError: when ``x`` is not a tensor, or is on another device or (outside
            ``torch.autocast``) of another dtype than the module's parameters.

    Example:
        >>> net = torch.nn.Linear(2, 1)
        >>> x = torch.zeros(1, 2, dtype=torch.float64)
        >>> check_module_input(x, net, "features")  # doctest: +ELLIPSIS
        Traceback (most recent call last):
            ...
        TypeError: features: expected dtype torch.float32 (the Linear's ...), got torch.float64
    """
    check_tensor(x, name)
    parameter = next(module.parameters(), None)
    if parameter is None:
        return
    what = f"the {type(module).__name__}'s parameters"
    if x.device != parameter.device:
        raise TypeError(
            f"{name}: expected a tensor on {parameter.device} ({what}; move the input or "
            f"the model with .to()), got one on {x.device}"
        )
    if x.dtype != parameter.dtype and not torch.is_autocast_enabled(x.device.type):
        raise TypeError(
            f"{name}: expected dtype {parameter.dtype} ({what}; convert the input or the "
            f"model with .to()), got {x.dtype}"
        )


def is_index(value: object) -> bool:
    """Whether ``value`` is an integer index: an ``int`` or a numpy integer, not a bool.

    ``True`` is an ``int`` to Python (and selects element 1, or is taken as a mask by
    torch), so every argument that takes an index or a count asks this instead of
    ``isinstance(value, int)``.

    Args:
        value: the object to test.

    Returns:
        ``True`` for an ``int`` or ``numpy.integer`` that is not a ``bool``.

    Example:
        >>> import numpy as np
        >>> is_index(3), is_index(np.int64(3)), is_index(True), is_index(3.0)
        (True, True, False, False)
    """
    return isinstance(value, Integral) and not isinstance(value, bool)


def check_faces(faces: object, num_vertices: int, name: str = "faces") -> int:
    """Check triangle faces: an ``(F, 3)`` ``int64`` tensor of indices into ``num_vertices``.

    Always on (see the module's docstring): besides the type and shape it reads the
    smallest and largest index (one reduction, a host synchronisation on an
    accelerator).

    Args:
        faces: the faces to check, ``(F, 3)`` indices of the corners (vertices, or UV
            vertices for UV faces).
        num_vertices: how many vertices the indices point into; every index must be in
            ``[0, num_vertices - 1]``.
        name: the argument's name, used in the messages.

    Returns:
        The number of faces ``F``.

    Raises:
        TypeError: when ``faces`` is not a tensor or not ``int64``.
        ShapeError: when it is not ``(F, 3)``.
        ValueError: when an index is out of range.

    Example:
        >>> import torch
        >>> check_faces(torch.tensor([[0, 1, 2], [0, 2, 3]]), 4)
        2
        >>> check_faces(torch.tensor([[0, 1, 4]]), 4)
        Traceback (most recent call last):
        ...
        ValueError: faces: expected vertex indices in [0, 3] (of 4 vertices), got values in [0, 4]
    """
    check_tensor(faces, name)
    check_shape(faces, ["F", 3], name)
    if faces.dtype != torch.int64:
        raise TypeError(f"{name}: expected dtype torch.int64, got {faces.dtype}")
    if isinstance(num_vertices, bool) or not isinstance(num_vertices, int) or num_vertices < 0:
        raise ValueError(f"num_vertices: expected an int >= 0, got {num_vertices!r}")
    if faces.numel() > 0 and not faces.is_meta:
        low, high = (int(v) for v in torch.aminmax(faces))
        if low < 0 or high >= num_vertices:
            if num_vertices == 0:
                raise ValueError(
                    f"{name}: expected no faces (there are no vertices), got {faces.shape[0]}"
                )
            raise ValueError(
                f"{name}: expected vertex indices in [0, {num_vertices - 1}] (of "
                f"{num_vertices} vertices), got values in [{low}, {high}]"
            )
    return int(faces.shape[0])


def check_channels_first(x: torch.Tensor, name: str) -> None:
    """Raise :class:`ShapeError` when an image tensor ``(..., C, H, W)`` looks channels-last.

    A shape check (always on). Images laid out ``(B, H, W, C)`` (numpy, OpenCV,
    PIL) where ``(B, C, H, W)`` is expected would have their rows taken as channels:
    a last size of 1 to 4 with more than 4 "channels" is refused with a message
    that says so. Call it before :func:`check_shape`.

    Args:
        x: the image tensor.
        name: the argument's name, used in the message.

    Raises:
        TypeError: when ``x`` is not a tensor.
        ShapeError: when ``x`` has at least 3 dimensions, a last size of 1 to 4 and a
            size of more than 4 in dimension ``-3``.

    Example:
        >>> import torch
        >>> check_channels_first(torch.zeros(2, 3, 64, 48), "images")
        >>> try:
        ...     check_channels_first(torch.zeros(2, 64, 48, 3), "images")
        ... except ShapeError as err:
        ...     print(str(err)[:67])
        images: expected channels first, (..., C, H, W), got (2, 64, 48, 3)
    """
    check_tensor(x, name)
    if x.ndim >= 3 and 1 <= x.shape[-1] <= 4 and x.shape[-3] > 4:
        # the permutation that moves the last axis before the two image axes
        order = (*range(x.ndim - 3), x.ndim - 1, x.ndim - 3, x.ndim - 2)
        raise ShapeError(
            f"{name}: expected channels first, (..., C, H, W), got {tuple(x.shape)}, which "
            f"looks channels-last (..., H, W, C) with C={x.shape[-1]}: its {x.shape[-3]} "
            f"rows would be taken as channels; pass {name}.permute{order} (or "
            f"{name}.movedim(-1, -3))"
        )


def check_choice(value: object, choices: Sequence[object], name: str) -> None:
    """Raise ``ValueError`` unless ``value`` is one of ``choices``.

    Args:
        value: the value given.
        choices: the values allowed.
        name: the argument's name, used in the message.

    Raises:
        ValueError: when ``value`` is not in ``choices``.
    """
    if value not in choices:
        raise ValueError(f"{name}: expected one of {list(choices)}, got {value!r}")


def _number(value: object, integer: bool) -> int | float | None:
    """``value`` as a Python ``int`` / ``float`` when it is a real number, else ``None``.

    Python and numpy numbers count (``numbers.Integral`` / ``numbers.Real``: a value read
    from an ``.npz`` file or a numpy config passes as a Python one does); bools do not.
    """
    kind = Integral if integer else Real
    if isinstance(value, bool) or not isinstance(value, kind) or type(value).__name__ == "bool_":
        return None
    return int(value) if integer else float(value)


def check_nonnegative(value: object, name: str, what: str = "a finite number >= 0",
                      *, integer: bool = False) -> int | float:
    """Raise ``ValueError`` unless ``value`` is a finite real number ``>= 0`` (not a bool).

    With ``integer=True`` it must be an integer. Python and numpy numbers are accepted
    alike. ``what`` words the expectation in the message, e.g.
    ``"a finite number >= 0 (pixels)"``.

    Args:
        value: the value given.
        name: the argument's name, used in the message.
        what: the expectation, as the message words it.
        integer: require an integer (``numbers.Integral``) instead of a real number.

    Returns:
        The value as a Python ``float`` (``int`` with ``integer=True``).

    Raises:
        ValueError: when ``value`` is a bool, not a real number (not an integer with
            ``integer=True``), not finite, or negative.

    Example:
        >>> check_nonnegative(2, "steps", integer=True)
        2
        >>> check_nonnegative(-1.0, "sigma")
        Traceback (most recent call last):
        ...
        ValueError: sigma: expected a finite number >= 0, got -1.0
    """
    number = _number(value, integer)
    if number is None or not math.isfinite(number) or number < 0:
        raise ValueError(f"{name}: expected {what}, got {value!r}")
    return number


def check_positive(value: object, name: str, what: str = "a finite number > 0",
                   *, integer: bool = False) -> int | float:
    """Raise ``ValueError`` unless ``value`` is a finite real number ``> 0`` (not a bool).

    As :func:`check_nonnegative`, with zero refused: with ``integer=True``, an integer
    ``>= 1``.

    Args:
        value: the value given.
        name: the argument's name, used in the message.
        what: the expectation, as the message words it.
        integer: require an integer (``numbers.Integral``) instead of a real number.

    Returns:
        The value as a Python ``float`` (``int`` with ``integer=True``).

    Raises:
        ValueError: when ``value`` is a bool, not a real number (not an integer with
            ``integer=True``), not finite, or not ``> 0``.

    Example:
        >>> check_positive(3, "scale", "an integer >= 1", integer=True)
        3
        >>> check_positive(0, "scale", "an integer >= 1", integer=True)
        Traceback (most recent call last):
        ...
        ValueError: scale: expected an integer >= 1, got 0
    """
    number = _number(value, integer)
    if number is None or not math.isfinite(number) or number <= 0:
        raise ValueError(f"{name}: expected {what}, got {value!r}")
    return number
