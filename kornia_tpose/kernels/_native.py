"""Sparse skinning fused with the placement of the posed vertices (native CPU kernel).

Private: :func:`kornia_tpose.kernels.skin_and_place` is the public face. Skinning
weights are sparse: a vertex follows a few joints (four in the SMPL-size arrays of
``benchmarks/bench_smpl.py``, at most three in the synthetic SMPL body, at most seven in
Anny). The dense PyTorch path blends all ``J`` joint transforms per vertex with one
matrix product, ``(B * 12, J) x (J, N)``, writes the ``12 * B * N`` blended entries,
reads them back to apply them, and then reads the canonical vertices once more to place
the posed ones. :class:`FusedSkinning` does it in one pass over the vertices with only
each vertex's nonzero weights: a small C kernel (``kornia_tpose.kernels._skinning``,
built at install where a C compiler is found) for x86-64 CPUs, in two variants chosen
at run time by what the CPU supports: AVX-512F, which looks up the joints of 16
vertices at once with one two-register permutation from a per-batch-element table of
the transforms (so at most 32 joints), and AVX2 + FMA, one vertex at a time, each slot
adding its joint's whole transform from a joint-major copy of the table with two 8-lane
FMAs (2x faster on the AMD EPYC measured than 8 vertices at a time with the lookups made
of permutations and blends, and faster than gathers). Other CPUs (ARM, x86-64 without
AVX2) take the PyTorch path.

A float64 variant (AVX2 + FMA, on AVX-512F CPUs too: one vertex at a time, four 4-lane
FMAs per slot) serves float64 models such as Anny's default.

The batch elements are shared out over the calling thread's OpenMP team (the
``torch.get_num_threads()`` threads its torch operations run on), through the
``GOMP_parallel`` entry point of the OpenMP runtime torch loaded
(:func:`~kornia_tpose.kernels.parallel.openmp_team`): no threads of the kernel's
own, which would fight torch's still-spinning ones for the cores (on the 2-core EPYC
measured, the kernel alone took 5.3 ms on one thread beside them, 3.1 ms without them,
and 2.9 ms on the team of two, SMPL batch 64). Each element is computed the same way on
any thread: the values do not depend on the team.

Where it applies: float32 or float64 on the CPU, at most :data:`MAX_SLOTS` nonzero weights per
vertex (beyond that the dense product is as fast: with eight the kernel takes about
0.78x the PyTorch path's time at batch 64, with four 0.48x) and 32 joints, outside
``torch.compile``, ``torch.jit`` tracing and ``torch.func`` transforms, and the kernel
built and supported by the CPU. The backward of the skinning is the kernel's too
(:meth:`FusedSkinning.backward`, AVX2 + FMA in both dtypes: with each vertex's nonzero
weights, where the PyTorch path multiplies by all ``J``; on the 2-core AMD EPYC measured,
3.4 ms against 13.5-14.6 ms at SMPL's batch 64 on one thread, process CPU time) when
no gradient of the weights and no double backward is asked for; otherwise, and for the
placement's backward, the PyTorch path's formulas run on the same saved tensors. Results
equal that path's up to rounding (the sums run in another order; tested to 1e-5 in
float32 and 1e-12 in float64 against it, its gradients and the loop reference).

``KORNIA_TPOSE_NATIVE=0`` in the environment turns the kernel off.
"""

from __future__ import annotations

import os
import threading
import weakref
from dataclasses import dataclass

import torch

from kornia_tpose.core.check import check_floating, check_shape
from kornia_tpose.kernels import parallel
from kornia_tpose.kernels._capture import capture_active

try:
    from kornia_tpose.kernels import _skinning as _native
except ImportError:  # not built (no compiler at install, another architecture)
    _native = None

#: The most nonzero weights per vertex the kernel takes (its ``MAX_SLOTS``).
MAX_SLOTS = 8
#: The most joints the kernel's per-batch-element table holds (its ``TABLE_JOINTS``).
MAX_JOINTS = 32
#: The variant :meth:`FusedSkinning.run` asks for: ``None``, the best the CPU runs, or the
#: kernel's ``ISA_AVX2`` / ``ISA_AVX512`` (the tests run each variant the CPU supports).
_ISA: int | None = None


def native_available() -> bool:
    """Whether the native skinning kernel is built, runs on this CPU and is not turned off.

    ``KORNIA_TPOSE_NATIVE=0`` in the environment turns it off.
    """
    if _native is None or os.environ.get("KORNIA_TPOSE_NATIVE", "1") == "0":
        return False
    return bool(_native.available())


def native_path(dtype: torch.dtype = torch.float32) -> str:
    """Which skinning code CPU inputs of ``dtype`` get here, for benchmarks and reports.

    Args:
        dtype: ``torch.float32`` (the default) or ``torch.float64``; any other dtype
            takes the PyTorch path.

    Returns:
        ``"native avx512"`` or ``"native avx2"`` (the native kernel and the instruction
        set its variant uses; float64 has an AVX2 + FMA variant only) or ``"pytorch"``
        (no kernel: not built, another CPU, turned off, or another dtype).
    """
    if not native_available():
        return "pytorch"
    if dtype == torch.float64:
        return "native avx2" if _native_f64() else "pytorch"
    if dtype != torch.float32:
        return "pytorch"
    return f"native {_native.isa()}"


def _native_f64() -> bool:
    """Whether the built kernel has its float64 variant and the CPU runs it."""
    available = getattr(_native, "available_f64", None)
    return available is not None and bool(available())


_AVAILABLE = native_available()
_AVAILABLE_F64 = _AVAILABLE and _native_f64()
#: The variant the kernel runs by default: the best this CPU supports.
_BEST_ISA = (None if _native is None or _native.isa() is None else
             _native.ISA_AVX512 if _native.isa() == "avx512" else _native.ISA_AVX2)


def _keepable(t: torch.Tensor) -> bool:
    """Whether what is made from ``t`` may be kept between calls, tied to its version.

    Not for an inference tensor (made under ``torch.inference_mode()``): it has no
    version counter, and may be written in place inside inference mode unseen.
    """
    return not t.is_inference()


@dataclass(frozen=True)
class SkinningSlots:
    """The nonzero skinning weights of every vertex, in ``K`` slots (zero-padded).

    Attributes:
        joints: ``(K, N)`` int32, the joint of slot ``q`` of vertex ``n`` (0 in unused
            slots).
        weights: ``(K, N)``, its weight (0 in unused slots): float64 for float64
            skinning weights, float32 otherwise.
    """

    joints: torch.Tensor
    weights: torch.Tensor

    @property
    def num_slots(self) -> int:
        """``K``, the most nonzero weights of any vertex."""
        return int(self.joints.shape[0])


def skinning_slots(lbs_weights: torch.Tensor) -> SkinningSlots:
    """The :class:`SkinningSlots` of ``(N, J)`` weights (slot order: joint order).

    Example:
        >>> w = torch.tensor([[0.0, 0.25, 0.75], [1.0, 0.0, 0.0]])
        >>> slots = skinning_slots(w)
        >>> slots.num_slots, slots.joints.tolist(), slots.weights.tolist()
        (2, [[1, 0], [2, 0]], [[0.25, 1.0], [0.75, 0.0]])
    """
    check_floating(lbs_weights, "lbs_weights")
    check_shape(lbs_weights, ["N", "J"], "lbs_weights")
    nonzero = lbs_weights != 0
    k = max(int(nonzero.sum(1).max()) if lbs_weights.shape[0] else 0, 1)
    # the nonzero joints first, in joint order (a stable sort of the zero flags)
    order = torch.sort((~nonzero).to(torch.int8), dim=1, stable=True).indices[:, :k]
    weights = torch.gather(lbs_weights, 1, order)
    joints = torch.where(weights != 0, order, torch.zeros_like(order))
    return SkinningSlots(
        joints.t().to(torch.int32).contiguous(),
        weights.t().to(torch.float64 if lbs_weights.dtype == torch.float64
                       else torch.float32).contiguous(),
    )


@dataclass(frozen=True)
class SkinningInputs:
    """What the kernel skins and places (the arguments of :meth:`FusedSkinning.run`).

    Attributes:
        flat: ``(B * 12, J)`` the canonical skinning transforms, ``(B, column, row)``
            blocks of ``[R | t]`` per joint.
        v_posed: ``(B, 3, N)`` pose-corrected rest vertices, coordinate-major.
        lbs_weights: ``(N, J)`` skinning weights.
        weight_sums: ``(N,)`` their row sums ``s``.
        rotation: ``(B, 3, 3)`` the root rotation ``R0``.
        coefficients: ``(B, 6)`` ``[c0, c1]`` in ``v = R0 v_canonical + s c0 + c1``.
    """

    flat: torch.Tensor
    v_posed: torch.Tensor
    lbs_weights: torch.Tensor
    weight_sums: torch.Tensor
    rotation: torch.Tensor
    coefficients: torch.Tensor

    def tensors(self) -> tuple[torch.Tensor, ...]:
        """The six tensors, in field order."""
        return (self.flat, self.v_posed, self.lbs_weights, self.weight_sums, self.rotation,
                self.coefficients)

    def shapes_agree(self) -> bool:
        """Whether the shapes agree (the kernel reads raw memory: it must see no other)."""
        flat, v_posed = self.flat, self.v_posed
        if flat.dim() != 2 or v_posed.dim() != 3 or flat.shape[0] != 12 * v_posed.shape[0]:
            return False
        b, j, n = v_posed.shape[0], flat.shape[1], v_posed.shape[2]
        expected = [
            (self.lbs_weights, (n, j)), (self.weight_sums, (n,)), (self.rotation, (b, 3, 3)),
            (self.coefficients, (b, 6)),
        ]
        return all(tuple(t.shape) == shape for t, shape in expected)

    def describe(self) -> str:
        """The shapes, for error messages."""
        return ", ".join(f"{name} {tuple(t.shape)}" for name, t in zip(
            ("flat", "v_posed", "lbs_weights", "weight_sums", "rotation", "coefficients"),
            self.tensors(), strict=True))


class FusedSkinning:
    """The native kernel for a body model's skinning, where it applies.

    :func:`~kornia_tpose.kernels.skin_and_place` asks :meth:`accepts`, then runs
    :meth:`run` inside its autograd function (whose backward is :meth:`backward` for the
    skinning where it applies, the PyTorch path's formulas otherwise).
    Holds the :class:`SkinningSlots` of the last weights tensor seen (remade when the
    tensor is another object or was changed in place by an operation that bumps its
    version counter; a write through ``.data`` or numpy is not seen: see :meth:`slots`),
    so a body model keeps one of these beside its buffers. Nothing is kept for inference
    tensors. Copies and pickles start empty.
    """

    def __init__(self) -> None:
        self._entry: tuple[weakref.ref, tuple, SkinningSlots] | None = None
        self._lock = threading.Lock()

    def accepts(self, inputs: SkinningInputs) -> bool:
        """Whether :meth:`run` can take ``inputs`` (see the module docstring).

        On a mismatch of shapes too: the PyTorch path then runs and raises its own error.
        """
        return self.accepted_slots(inputs) is not None

    def accepted_slots(self, inputs: SkinningInputs) -> SkinningSlots | None:
        """The slots :meth:`run` would skin ``inputs`` with, or ``None`` where it cannot.

        :meth:`accepts` as the slots themselves, so that a caller that goes on to
        :meth:`_launch` does not ask for them twice (they are made anew on every call
        for weights that are not kept: see :meth:`slots`).
        """
        if not _AVAILABLE or capture_active():
            return None
        dtype = inputs.flat.dtype
        if dtype != torch.float32 and not (dtype == torch.float64 and _AVAILABLE_F64):
            return None
        if not all(t.dtype == dtype and t.device.type == "cpu"
                   and t.layout == torch.strided for t in inputs.tensors()):
            return None
        if not inputs.shapes_agree():
            return None
        b, j, n = inputs.v_posed.shape[0], inputs.flat.shape[1], inputs.v_posed.shape[2]
        if j > MAX_JOINTS or b == 0 or n == 0:
            return None
        slots = self.slots(inputs.lbs_weights)
        return slots if slots.num_slots <= MAX_SLOTS else None

    def slots(self, lbs_weights: torch.Tensor) -> SkinningSlots:
        """The slots of ``lbs_weights``, kept between calls.

        Tied to the tensor that owns the memory (a model's buffer, of which
        ``lbs_weights`` may be a new view on every call), its layout and its version
        counter, which in-place operations bump (``load_state_dict`` included; ``.to()``
        and reassignment give another tensor). A write that bypasses the version counter
        (through ``.data``, ``.numpy()``, ``gradcheck``'s perturbations) is not seen
        (``gradcheck`` with respect to the weights perturbs them so: give the function it
        checks no cache, or a fresh one on every call);
        :meth:`~kornia_tpose.kernels.KernelCache.clear` drops the slots. Not kept, but
        made anew on every call, for inference tensors (made under
        ``torch.inference_mode()``: they have no version counter).
        """
        if not _keepable(lbs_weights):
            return skinning_slots(lbs_weights.detach())
        owner = lbs_weights if lbs_weights._base is None else lbs_weights._base
        key = (lbs_weights.data_ptr(), lbs_weights._version, tuple(lbs_weights.shape),
               lbs_weights.stride())
        with self._lock:
            entry = self._entry
            if entry is not None and entry[0]() is owner and entry[1] == key:
                return entry[2]
            slots = skinning_slots(lbs_weights.detach())
            self._entry = (weakref.ref(owner), key, slots)
            return slots

    def run(self, inputs: SkinningInputs) -> tuple[torch.Tensor, torch.Tensor]:
        """Skin and place by the kernel (the values only: no autograd).

        Returns:
            ``(canonical (B, 3, N), vertices (B, N, 3))``; ``canonical`` is a transposed
            view of a contiguous ``(B, N, 3)`` tensor where an AVX2 variant ran (float64
            always).

        Raises:
            ValueError: for inputs :meth:`accepts` refuses (the kernel reads raw memory:
                it never sees them).
        """
        slots = self.accepted_slots(inputs)
        if slots is None:
            raise ValueError(
                "FusedSkinning.run: expected float32 (or, with AVX2, float64) CPU tensors "
                "of one dtype: flat (B*12, J<=32), "
                "v_posed (B, 3, N), lbs_weights (N, J) with at most 8 nonzero weights per "
                "vertex, weight_sums (N,), rotation (B, 3, 3), coefficients (B, 6), and the "
                f"kernel available ({_AVAILABLE}); got {inputs.describe()}"
            )
        return self._launch(inputs, slots)

    def _launch(self, inputs: SkinningInputs,
                slots: SkinningSlots | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """:meth:`run` for inputs :meth:`accepts` has already taken (no second check).

        ``slots``: those :meth:`accepted_slots` gave for ``inputs`` (asked for again
        when not given).
        """
        flat, v_posed = inputs.flat.detach(), inputs.v_posed.detach().contiguous()
        team = parallel.openmp_team()
        b, j, n = v_posed.shape[0], flat.shape[1], v_posed.shape[2]
        if slots is None:
            slots = self.slots(inputs.lbs_weights)
        table = flat.new_zeros(b, 12, MAX_JOINTS)
        table[:, :, :j] = flat.reshape(b, 12, j)
        rotation = inputs.rotation.detach().contiguous()
        shift = inputs.coefficients[:, :3].detach().contiguous()
        transl = inputs.coefficients[:, 3:].detach().contiguous()
        sums = inputs.weight_sums.detach().contiguous()
        pointers = (table.data_ptr(), slots.joints.data_ptr(), slots.weights.data_ptr(),
                    v_posed.data_ptr(), rotation.data_ptr(), shift.data_ptr(),
                    transl.data_ptr(), sums.data_ptr())
        if v_posed.dtype == torch.float64:  # one variant, AVX2 + FMA, (B, N, 3) outputs
            canonical = v_posed.new_empty(b, n, 3)
            vertices = v_posed.new_empty(b, n, 3)
            _native.skin_place_f64(b, n, slots.num_slots, *pointers, canonical.data_ptr(),
                                   vertices.data_ptr(), *team)
            return canonical.transpose(1, 2), vertices
        isa = _ISA if _ISA is not None else _BEST_ISA
        # The AVX2 variant writes the canonical vertices as (B, N, 3), the layout the
        # body's output wants (no transposition afterwards); the AVX-512F one (B, 3, N).
        interleaved = int(isa == _native.ISA_AVX2)
        canonical = v_posed.new_empty((b, n, 3) if interleaved else (b, 3, n))
        vertices = v_posed.new_empty(b, n, 3)
        _native.skin_place(b, n, slots.num_slots, *pointers, canonical.data_ptr(),
                           vertices.data_ptr(), isa, *team)
        return (canonical.transpose(1, 2) if interleaved else canonical), vertices

    def backward(self, flat: torch.Tensor, slots: SkinningSlots, v_posed: torch.Tensor,
                 grad: torch.Tensor, need_vertices: bool
                 ) -> tuple[torch.Tensor, torch.Tensor | None] | None:
        """The skinning's gradients for ``flat`` and ``v_posed`` by the kernel, or ``None``.

        The backward of the blend-and-skin half of :meth:`run` (the placement's is the
        PyTorch path's): from ``grad`` ``(B, 3, N)`` (any strides), the gradient of the
        canonical vertices, ``(grad_flat (B * 12, J), grad_v_posed (B, 3, N) or None)``
        with only each vertex's nonzero weights (``slots``, as the forward took them),
        where the PyTorch path multiplies by all ``J``. Each batch element's sums run
        over the vertices in order, on one thread of the team: the values do not depend
        on the thread count. ``None`` where the kernel does not take the inputs (not
        built or turned off, another dtype or device, a kernel built before it had a
        backward, under graph capture): the caller then takes the PyTorch path. Not
        differentiable (a double backward takes the PyTorch path).
        """
        backward = getattr(_native, "skin_backward", None)
        tensors = (flat, v_posed, grad, slots.weights)
        if (backward is None or not native_available() or capture_active()
                or flat.dtype not in (torch.float32, torch.float64)
                or (flat.dtype == torch.float64 and not _AVAILABLE_F64)
                or any(t.dtype != flat.dtype or t.device.type != "cpu"
                       or t.layout != torch.strided for t in tensors)
                or flat.dim() != 2 or flat.shape[1] > MAX_JOINTS or grad.dim() != 3
                or grad.shape != v_posed.shape or flat.shape[0] != 12 * v_posed.shape[0]
                or slots.joints.shape[1] != v_posed.shape[2]):
            return None
        flat, v_posed = flat.detach().contiguous(), v_posed.detach().contiguous()
        grad = grad.detach()
        b, n, j = v_posed.shape[0], v_posed.shape[2], flat.shape[1]
        grad_flat = torch.empty_like(flat)
        grad_v = torch.empty_like(v_posed) if need_vertices else None
        backward(b, n, slots.num_slots, j, int(flat.dtype == torch.float64), flat.data_ptr(),
                 slots.joints.data_ptr(), slots.weights.data_ptr(), v_posed.data_ptr(),
                 grad.data_ptr(), *grad.stride(), grad_flat.data_ptr(),
                 0 if grad_v is None else grad_v.data_ptr(), *parallel.openmp_team())
        return grad_flat, grad_v

    def __deepcopy__(self, memo: dict) -> FusedSkinning:
        return FusedSkinning()

    def __getstate__(self) -> dict:
        return {}

    def __setstate__(self, state: dict) -> None:
        self.__init__()

    def __repr__(self) -> str:
        return f"FusedSkinning(native={_AVAILABLE})"
