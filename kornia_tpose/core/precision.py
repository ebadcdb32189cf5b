"""Geometry runs in its own dtype under ``torch.autocast``.

Mixed precision (``torch.autocast``) casts the inputs of matrix products,
convolutions and linear layers to float16 or bfloat16: what a network wants, not
what skinning, projection or the occlusion test can afford (a bfloat16 vertex is off
by millimetres, a bfloat16 depth test hides a third of the visible texels). As
torchvision's autocast kernels and ``torch.amp.custom_fwd(cast_inputs=...)`` do, the
library's geometry entry points (the body models' forward, the texture maps, the
camera projections) switch autocast off for their work and, **only under autocast**,
cast their floating inputs to their working dtype (the model's, or the vertices'):
a network's low-precision outputs go in, the geometry's own dtype comes out, and
gradients flow back to the low-precision inputs through the cast. Outside autocast
nothing is cast: the dtype checks are as strict as ever (a float16 pose given to a
float32 model is refused by name).

:class:`own_precision` is that rule, written once; each entry point enters it with
the tensor whose dtype is the working one.
"""

from __future__ import annotations

import torch

__all__ = ["HALF_DTYPES", "own_precision"]

#: The half-precision floating dtypes, which the geometry that cannot resolve its
#: tolerances in them (occlusion tests, rasterization, SVD) computes in float32.
HALF_DTYPES = (torch.float16, torch.bfloat16)


class own_precision:  # noqa: N801 - a context manager, named like torch.no_grad
    """Run a block of geometry in ``reference``'s dtype under ``torch.autocast``.

    When autocast is on for ``reference``'s device type
    (``torch.is_autocast_enabled(device_type)``), the block runs with it off
    (``torch.autocast(device_type, enabled=False)``) and ``active`` is ``True``:
    the entry point then brings its floating inputs to ``dtype`` with
    :meth:`cast`. Outside autocast (or when ``reference`` is no floating-point
    tensor, which the entry point's checks then name, or on a device type without
    autocast, such as ``meta``) it does nothing, at the cost of one look-up of the
    autocast state.

    Args:
        reference: the tensor whose dtype is the block's working dtype (a model's
            buffer, the vertices).

    Attributes:
        active: whether autocast was on (and is off inside the block).
        dtype: ``reference``'s dtype (``None`` when ``reference`` is no
            floating-point tensor).

    Example:
        >>> x = torch.ones(2, 2)
        >>> with torch.autocast("cpu", dtype=torch.bfloat16):
        ...     with own_precision(x) as precision:
        ...         y = precision.cast(torch.ones(2, 2, dtype=torch.bfloat16))
        ...         (x @ y).dtype, precision.active
        (torch.float32, True)
        >>> with own_precision(x) as precision:
        ...     precision.cast(torch.ones(1, dtype=torch.float16)).dtype, precision.active
        (torch.float16, False)
    """

    __slots__ = ("active", "dtype", "_off")

    def __init__(self, reference: object) -> None:
        floating = isinstance(reference, torch.Tensor) and reference.is_floating_point()
        self.dtype = reference.dtype if floating else None
        self.active = False
        self._off = None
        if floating:
            device_type = reference.device.type
            try:
                self.active = torch.is_autocast_enabled(device_type)
            except RuntimeError:  # a device type without autocast ("meta")
                return
            if self.active:
                self._off = torch.autocast(device_type, enabled=False)

    def __enter__(self) -> own_precision:
        if self._off is not None:
            self._off.__enter__()
        return self

    def __exit__(self, *exc: object) -> None:
        if self._off is not None:
            self._off.__exit__(*exc)

    def cast(self, x: torch.Tensor | None) -> torch.Tensor | None:
        """``x`` in ``dtype`` when ``active`` and ``x`` is a floating tensor.

        Anything else (``None``, an integer or boolean tensor, a non-tensor that the
        checks will name) comes back as it is; so does everything outside autocast.
        The cast is differentiable: gradients reach ``x`` in its own dtype.
        """
        if self.active and isinstance(x, torch.Tensor) and x.is_floating_point():
            return x.to(self.dtype)
        return x
