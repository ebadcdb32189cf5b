"""What the kernels keep between calls for one body model.

What is kept is made from a model's constant tensors (the blend-shape matrix, the
skinning weights and their row sums) and tied to each tensor: to the object itself
(held weakly), its address, shape, strides and its **version counter**, which PyTorch
bumps on every in-place operation. So the kept state is remade, and results stay those
of the plain expressions, after

* an in-place operation on the tensor (``buf.mul_(2)``, ``buf[0] += 1`` or
  ``buf.copy_(other)``, under ``torch.no_grad()`` or not), an optimizer's step on a
  parameter, ``load_state_dict`` (which copies into the buffers in place);
* ``.to()`` / ``.double()`` / ``.cuda()`` and reassignment of a buffer (another tensor).

It is **not** remade after a write that bypasses the version counter: through
``tensor.data`` (``buf.data[0] += 1``, ``buf.data.copy_(...)``), through a numpy array
sharing the memory (``buf.numpy()[...] = ...``, ``torch.from_numpy``), through
``gradcheck``'s perturbation of its inputs (which writes through ``.data``: the function
a gradcheck with respect to the skinning weights checks must use no cache, or a fresh
one on every call), or through DLPack / raw pointers. Checking the contents on every
call would cost a pass over the 18 MB matrix; instead, after such a write call
:meth:`KernelCache.clear` or :func:`clear_caches` on the model, e.g.
``kornia_tpose.kernels.cache.clear_caches(body)``, and the next call remakes
everything from the current values.

Inference tensors (made under ``torch.inference_mode()``, e.g. a body built or
converted with ``.to()`` there) have no version counter and may be written in place
inside inference mode: nothing is kept for them, it is made anew on every call (the
blend-shape matrix is not packed: the product is the plain one, equal to the native
panels' up to float32 rounding; the native kernel's slots cost a sort of the weights
per call). Build a model outside inference mode, and call it inside, to keep the speed.
(Gradients through such a model are refused by PyTorch itself: inference tensors cannot
be saved for backward.)
"""

from __future__ import annotations

import threading
import weakref

import torch

from kornia_tpose.kernels._capture import capture_active, functorch_active
from kornia_tpose.kernels._dense import offset_basis
from kornia_tpose.kernels._native import FusedSkinning
from kornia_tpose.kernels._packed import PackedRightOperand

__all__ = ["KernelCache", "clear_caches"]


class KernelCache:
    """The state the kernels keep for one body model: a body owns one beside its buffers.

    It holds the packs of the blend-shape matrix (the native blend kernel's panels, or
    MKL's packs for the batch sizes in use: see
    :func:`~kornia_tpose.kernels.blend_product`), the nonzero skinning weights of the
    native kernel, their row sums and the basis of the placement offsets (see
    :func:`~kornia_tpose.kernels.skin_and_place`). Each entry is tied to the tensor it was
    made from and remade when that tensor is another object (``.to()``, a new buffer) or
    was changed in place by an operation that bumps its version counter (``load_state_dict``
    included); nothing here changes a result, only how fast it comes. A write that bypasses
    the version counter (``.data``, numpy, ``gradcheck``) is not seen: call :meth:`clear`
    after one (see the module docstring). Nothing is kept for inference tensors. Copies
    and pickles start empty.

    Example:
        >>> import torch
        >>> from kornia_tpose.kernels import blend_product
        >>> cache = KernelCache()
        >>> x, matrix = torch.randn(8, 5), torch.randn(5, 7)
        >>> torch.allclose(blend_product(x, matrix, cache=cache), x @ matrix, atol=1e-5)
        True
    """

    def __init__(self) -> None:
        self._packs = PackedRightOperand()
        self._skinning = FusedSkinning()
        self._basis: tuple[weakref.ref, tuple, torch.Tensor] | None = None
        self._sums: tuple[weakref.ref, tuple, torch.Tensor] | None = None
        self._lock = threading.Lock()

    def weight_sums(self, lbs_weights: torch.Tensor) -> torch.Tensor:
        """The ``(N,)`` row sums ``lbs_weights.sum(-1)`` of ``lbs_weights`` ``(N, J)``, kept.

        Remade, like everything kept here, when the weights are another tensor or were
        changed in place (so a model's skinning stays that of its current weights). Made
        anew, and differentiable, for weights that need a gradient; made anew too under
        graph capture, inside ``torch.func`` transforms and for inference tensors (then
        as an inference tensor, so that nothing derived from it is kept either).

        Args:
            lbs_weights: ``(N, J)`` skinning weights.

        Returns:
            ``(N,)`` the row sums, the kept tensor when it is still current.
        """
        if lbs_weights.is_inference():
            with torch.inference_mode():
                return lbs_weights.sum(-1)
        if lbs_weights.requires_grad or capture_active() or functorch_active():
            return lbs_weights.sum(-1)
        owner, key = _owner_and_key(lbs_weights)
        with self._lock:
            entry = self._sums
            if entry is not None and entry[0]() is owner and entry[1] == key:
                return entry[2]
        with torch.inference_mode(False), torch.no_grad():
            sums = lbs_weights.sum(-1)
        with self._lock:
            self._sums = (weakref.ref(owner), key, sums)
        return sums

    def offset_basis(self, weight_sums: torch.Tensor) -> torch.Tensor:
        """The ``(6, 3 * N)`` placement basis of ``weight_sums`` ``(N,)``, kept between calls.

        Kept only for a tensor that needs no gradient and is no inference tensor, outside
        graph capture and function transforms; otherwise made anew.

        Args:
            weight_sums: ``(N,)`` the row sums of the skinning weights
                (:meth:`weight_sums`).

        Returns:
            ``(6, 3 * N)`` the basis, the kept tensor when it is still current.
        """
        if weight_sums.requires_grad or weight_sums.is_inference() or capture_active():
            return offset_basis(weight_sums)
        owner, key = _owner_and_key(weight_sums)
        with self._lock:
            entry = self._basis
            if entry is not None and entry[0]() is owner and entry[1] == key:
                return entry[2]
        with torch.inference_mode(False), torch.no_grad():
            basis = offset_basis(weight_sums)
        with self._lock:
            self._basis = (weakref.ref(owner), key, basis)
        return basis

    def clear(self) -> None:
        """Drop everything kept (the memory of the packs is freed); the next call remakes it.

        The way to refresh the cache after a write its version checks do not see (through
        ``.data``, numpy or ``gradcheck``; see the module docstring).
        """
        self._packs.clear()
        self._skinning = FusedSkinning()
        with self._lock:
            self._basis = None
            self._sums = None

    def __deepcopy__(self, memo: dict) -> KernelCache:
        return KernelCache()

    def __getstate__(self) -> dict:
        return {}

    def __setstate__(self, state: dict) -> None:
        self.__init__()

    def __repr__(self) -> str:
        return f"KernelCache(packs={self._packs!r}, skinning={self._skinning!r})"


def _owner_and_key(tensor: torch.Tensor) -> tuple[torch.Tensor, tuple]:
    """The tensor owning ``tensor``'s storage (held weakly) and what ties an entry to it.

    The key holds the address, version counter (shared by a view and its base), shape,
    strides, dtype and device, so that an entry is remade after an in-place change or
    for another view.
    """
    owner = tensor if tensor._base is None else tensor._base
    return owner, (tensor.data_ptr(), tensor._version, tuple(tensor.shape), tensor.stride(),
                   tensor.dtype, tensor.device)


def clear_caches(module: torch.nn.Module) -> int:
    """Clear the :class:`KernelCache` of every body model in ``module`` (submodules included).

    After a model's tensors were written in a way the caches do not see (through
    ``.data``, numpy or ``gradcheck``: see the module docstring), the next call then
    remakes what they keep from the current values.

    Args:
        module: a body model, or any module that holds some.

    Returns:
        How many caches were cleared.

    Raises:
        TypeError: when ``module`` is not a ``torch.nn.Module``.

    Example:
        >>> from kornia_tpose.body.synthetic import synthetic_smpl
        >>> body = synthetic_smpl()
        >>> body.blend_dirs.data[0] += 0.1  # moves the template: no version bump
        >>> clear_caches(body)
        1
    """
    if not isinstance(module, torch.nn.Module):
        raise TypeError(f"module: expected a torch.nn.Module, got {type(module).__name__}")
    count = 0
    for sub in module.modules():
        for value in list(vars(sub).values()):
            if isinstance(value, KernelCache):
                value.clear()
                count += 1
    return count
