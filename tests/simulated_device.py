"""A simulated accelerator for CPU-only CI: CUDA's device-placement rules, real values.

CI has no GPU, and a device bug (a tensor created without ``device=``, a CPU
``torch.Generator`` drawing numbers for a device tensor, a module moved in place) only
shows on one. This module simulates the device so that the suite catches those bugs on
the CPU (``tests/test_device_placement.py`` runs the public pipelines on it).

How it works:

* A tensor "on the device" is a :class:`SimulatedTensor`, a wrapper subclass that
  reports the ``meta`` device and holds a real CPU tensor. ``device=x.device``
  round-trips, ``x.device.type != "cpu"`` (so the library takes its non-CPU paths, the
  ones CUDA takes: PyTorch instead of the native CPU kernels), ``x.is_cuda`` is true and
  ``x.is_meta`` false (the library's "meta tensors have no values" branches are not
  taken). Values, autograd and dtypes are real.
* :class:`SimulatedDevice` is a ``TorchDispatchMode``: every ATen op runs on the CPU
  tensors inside, its outputs are wrapped again, and it applies CUDA's rules first.
  It raises :class:`DeviceMixError`

  - when an op mixes a device tensor with a CPU tensor that is not 0-dim (CUDA accepts
    CPU scalars in element-wise ops, but not in the ops of :data:`STRICT_OPS`, which
    are no TensorIterator ops: ``cat``, ``mm``, ``index_select``, ...); the CPU index
    tensors of ``aten.index``/``index_put`` and the copies between devices
    (``.to``, ``copy_``) are allowed, as on CUDA;
  - when a random op produces a device tensor with a CPU ``torch.Generator`` (CUDA:
    "Expected a 'cuda' device type for generator").

  ``SimulatedTensor.numpy()`` raises (as on CUDA). ``torch.tensor``, ``torch.as_tensor``
  and ``torch.asarray`` with ``device=`` the simulated device are redirected while the
  mode is active (PyTorch would otherwise build a real meta tensor without values).

* It counts the ops that ran on device tensors (``ops``: on CUDA each is a kernel
  launch at least) and those that make the host wait for the device on CUDA
  (``synchronisations``: ``.item()``, ``nonzero``, bool-mask indexing, ...;
  :func:`synchronises`), so that a test can pin how they grow with the batch.

What it cannot simulate: numerics of the GPU (TF32 matmuls and convolutions, other
reduction orders, fused kernels), ``torch.autocast("cuda")`` (its dtype rules differ
from CPU autocast), nondeterministic atomics (``index_add_``/``scatter_add_`` order),
streams, asynchrony, the cost of host synchronisations, memory limits, dtypes that CUDA
kernels do not support, and ``torch.cuda.*`` calls (``torch.cuda.is_available()`` stays
false). It checks placement, not speed or precision: a pass here does not replace the
CUDA tests (``pytest -m cuda``), it keeps CPU-only CI from losing what they found.

Usage::

    with SimulatedDevice() as sim:
        body = synthetic_smpl().to(sim.device)
        out = body(pose=torch.zeros(2, 24, 3, device=sim.device))
        assert is_simulated(out.vertices)
"""

from __future__ import annotations

import collections

import torch
import torch.utils._pytree as pytree
from torch.utils._python_dispatch import TorchDispatchMode

__all__ = ["DEVICE", "STRICT_OPS", "DeviceMixError", "SimulatedDevice", "SimulatedTensor",
           "is_simulated", "synchronises"]

aten = torch.ops.aten

#: The device that simulated tensors report.
DEVICE = torch.device("meta")

#: Ops that move data between devices (allowed, as on CUDA).
_TRANSFERS = {aten._to_copy.default, aten.copy_.default, aten.copy.default,
              aten._copy_from.default, aten._copy_from_and_resize.default,
              aten.lift_fresh.default, aten.detach.default, aten.alias.default}

#: Ops whose index tensors may stay on the CPU (CUDA accepts them).
_INDEX_OPS = {aten.index.Tensor, aten.index_put_.default, aten.index_put.default,
              aten._index_put_impl_.default, aten._unsafe_index.Tensor}

#: Ops (by base name) that refuse even a 0-dim CPU tensor next to a CUDA one.
STRICT_OPS = frozenset({
    "cat", "stack", "index_select", "gather", "scatter", "scatter_", "scatter_add",
    "scatter_add_", "scatter_reduce", "scatter_reduce_", "mm", "bmm", "addmm", "addmm_",
    "baddbmm", "matmul", "index_add", "index_add_", "index_copy", "index_copy_",
    "index_fill", "index_fill_", "take", "masked_scatter", "masked_scatter_", "embedding",
    "searchsorted", "bucketize", "repeat_interleave", "linalg_cross", "dot", "mv",
})

_CREATORS = ("tensor", "as_tensor", "asarray")
_ACTIVE: list[SimulatedDevice] = []
_ORIGINAL: dict[str, object] = {}


class DeviceMixError(RuntimeError):
    """An op that CUDA would refuse: a device/CPU mix, or a CPU generator for the device."""


def _is_device(device) -> bool:
    return device is not None and torch.device(device).type == DEVICE.type


def _fix_index(index):
    # C++ turns a list index into a tensor on the indexed tensor's device, here a real
    # meta tensor without values: make it a CPU tensor first (CUDA accepts those).
    make = _ORIGINAL.get("tensor", torch.tensor)
    if isinstance(index, list):
        return make(index)
    if isinstance(index, tuple):
        return tuple(make(i) if isinstance(i, list) else i for i in index)
    return index


class SimulatedTensor(torch.Tensor):
    """A tensor on the simulated device: reports :data:`DEVICE`, holds a CPU tensor."""

    elem: torch.Tensor
    __torch_function__ = torch._C._disabled_torch_function_impl

    @staticmethod
    def __new__(cls, elem: torch.Tensor):
        if isinstance(elem, SimulatedTensor) or elem.device.type != "cpu":
            raise TypeError(f"SimulatedTensor wraps a CPU tensor, got one on {elem.device}")
        out = torch.Tensor._make_wrapper_subclass(
            cls, elem.size(), strides=elem.stride(), storage_offset=elem.storage_offset(),
            dtype=elem.dtype, layout=elem.layout, device=DEVICE,
            requires_grad=elem.requires_grad)
        out.elem = elem
        return out

    @property
    def is_meta(self) -> bool:
        return False

    @property
    def is_cuda(self) -> bool:
        return True

    def data_ptr(self) -> int:
        return self.elem.data_ptr()

    def new_tensor(self, data, *, dtype=None, device=None, requires_grad=False, **kwargs):
        target = self.device if device is None else torch.device(device)
        if isinstance(data, SimulatedTensor):
            data = data.elem
        make = _ORIGINAL.get("tensor", torch.tensor)
        out = make(data, dtype=dtype or self.dtype, device="cpu", **kwargs)
        out.requires_grad_(requires_grad)
        return SimulatedTensor(out) if _is_device(target) else out

    def __getitem__(self, index):
        return super().__getitem__(_fix_index(index))

    def __setitem__(self, index, value):
        return super().__setitem__(_fix_index(index), value)

    def tolist(self):
        return self.elem.tolist()

    def numpy(self, *args, **kwargs):
        raise TypeError("can't convert the (simulated) device tensor to numpy: use "
                        "Tensor.cpu() to copy the tensor to host memory first")

    def __repr__(self, *, tensor_contents=None) -> str:
        return f"SimulatedTensor({self.elem!r})"

    @classmethod
    def __torch_dispatch__(cls, func, types, args=(), kwargs=None):
        raise RuntimeError(f"{func} on a SimulatedTensor outside SimulatedDevice (enter the "
                           "mode before creating device tensors)")


def is_simulated(x) -> bool:
    """Whether ``x`` is a tensor on the simulated device."""
    return isinstance(x, SimulatedTensor)


def _creator(name: str):
    original = getattr(torch, name)

    def create(data, *args, **kwargs):
        if _is_device(kwargs.get("device")):
            kwargs["device"] = "cpu"
            out = original(data.elem if isinstance(data, SimulatedTensor) else data,
                           *args, **kwargs)
            return out if isinstance(out, SimulatedTensor) else SimulatedTensor(out)
        return original(data, *args, **kwargs)

    return original, create


def _clear_device_keyed_caches() -> None:
    """Empty the library's caches keyed by a device, on entering and leaving the simulation.

    The simulated tensors report the ``meta`` device: a cache keyed by the device (the
    joint-index tensors of :mod:`kornia_tpose.body.lbs`) may hold a real meta tensor,
    without values, that a test on the meta device made, and would hand it to the
    simulation (or keep a simulated tensor for a later meta test). A limit of the
    simulation, not of a real device, whose cache entries are its own.
    """
    from kornia_tpose.body import lbs

    lbs._index_tensor.cache_clear()


#: Ops whose result's size or value the host must read from the device (CUDA waits for
#: every queued kernel): ``.item()`` / ``int(t)`` / ``bool(t)``, ``nonzero`` and the ops
#: built on it.
_SYNCHRONISING = frozenset({"_local_scalar_dense", "nonzero", "masked_select", "unique",
                            "_unique", "_unique2", "unique_consecutive", "unique_dim",
                            "is_nonzero", "equal", "nonzero_static"})


def synchronises(func, args, kwargs) -> bool:
    """Whether CUDA's version of ATen op ``func`` on these arguments waits for the device.

    The ops of ``_SYNCHRONISING``; ``repeat_interleave`` without ``output_size``; indexing
    with a bool mask (a ``nonzero`` inside); a copy to the CPU.
    """
    name = func.overloadpacket.__name__
    if name in _SYNCHRONISING:
        return True
    if name == "repeat_interleave":
        return kwargs.get("output_size") is None
    if name in ("index", "index_put", "index_put_", "_index_put_impl_"):
        indices = args[1] if len(args) > 1 else kwargs.get("indices", ())
        return any(isinstance(t, torch.Tensor) and t.dtype == torch.bool
                   for t in indices or ())
    if name == "_to_copy":
        return _is_cpu(kwargs.get("device"))
    return False


def _is_cpu(device) -> bool:
    return device is not None and torch.device(device).type == "cpu"


class SimulatedDevice(TorchDispatchMode):
    """The dispatch mode that runs the simulated device (see the module docstring).

    Attributes:
        device: the device to pass as ``device=`` (:data:`DEVICE`).
        ops: the ATen ops that ran on device tensors, by name (``"index_select"``): on
            CUDA each is at least one kernel launch.
        synchronisations: how many of them make the host wait for the device on CUDA
            (:func:`synchronises`).
    """

    device = DEVICE

    def __init__(self) -> None:
        super().__init__()
        self.ops: collections.Counter[str] = collections.Counter()
        self.synchronisations = 0

    def __enter__(self):
        if not _ACTIVE:
            _clear_device_keyed_caches()
            for name in _CREATORS:
                _ORIGINAL[name], create = _creator(name)
                setattr(torch, name, create)
        _ACTIVE.append(self)
        return super().__enter__()

    def __exit__(self, *exc):
        _ACTIVE.pop()
        if not _ACTIVE:
            for name, original in _ORIGINAL.items():
                setattr(torch, name, original)
            _ORIGINAL.clear()
            _clear_device_keyed_caches()
        return super().__exit__(*exc)

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        kwargs = dict(kwargs or {})
        leaves = pytree.tree_leaves((args, kwargs))
        on_device = [x for x in leaves if isinstance(x, SimulatedTensor)]
        to_device = _is_device(kwargs.get("device"))
        if to_device:
            kwargs["device"] = torch.device("cpu")
        wrap_outputs = bool(on_device) or to_device
        if func is aten._to_copy.default and "device" in kwargs:
            wrap_outputs = to_device  # .to(device): the target decides
        if func is aten.copy_.default and not isinstance(args[0], SimulatedTensor):
            wrap_outputs = False  # a copy into a CPU tensor
        if on_device:
            self.ops[func.overloadpacket.__name__] += 1
            self.synchronisations += synchronises(func, args, kwargs)
        if on_device and func not in _TRANSFERS:
            self._check_mix(func, args, kwargs, leaves)
        generator = kwargs.get("generator")
        if wrap_outputs and generator is not None and generator.device.type == "cpu":
            raise DeviceMixError(f"{func}: a CPU torch.Generator draws numbers for a device "
                                 "tensor (CUDA: expected a cuda device type for generator)")

        def unwrap(x):
            return x.elem if isinstance(x, SimulatedTensor) else x

        inputs = {id(x.elem): x for x in on_device}
        out = func(*pytree.tree_map(unwrap, args), **pytree.tree_map(unwrap, kwargs))
        if not wrap_outputs:
            return out

        def wrap(x):
            if isinstance(x, torch.Tensor) and not isinstance(x, SimulatedTensor):
                if id(x) in inputs:  # in-place ops return their input
                    return inputs[id(x)]
                if x.device.type == "cpu":
                    return SimulatedTensor(x)
            return x

        return pytree.tree_map(wrap, out)

    @staticmethod
    def _check_mix(func, args, kwargs, leaves) -> None:
        strict = func.__name__.split(".")[0] in STRICT_OPS
        others = [x for x in leaves if isinstance(x, torch.Tensor)
                  and not isinstance(x, SimulatedTensor)]
        if any(x.device.type == DEVICE.type for x in others):
            raise RuntimeError(f"{func}: a real meta tensor (no values) reached the simulated "
                               "device: a limit of the simulation, not a device bug")
        cpu = [x for x in others if x.dim() > 0 or strict]
        if cpu and func in _INDEX_OPS:
            indices = args[1] if len(args) > 1 else kwargs.get("indices")
            allowed = {id(t) for t in (indices or []) if t is not None}
            cpu = [x for x in cpu if id(x) not in allowed]
        if cpu:
            raise DeviceMixError(f"{func}: a device tensor mixed with CPU tensor(s) of shape "
                                 f"{[tuple(x.shape) for x in cpu]} (CUDA refuses this)")
