"""The speed machinery, behind a few narrow functions.

Everything here makes results come faster without changing them: each public function
documents the plain PyTorch expression it equals and is tested against it, and every
fast path has a PyTorch fallback that runs wherever it does not apply (other devices
and dtypes, ``torch.compile``, ``torch.jit`` tracing, ``torch.func`` transforms, a
machine without the native kernel, ``KORNIA_TPOSE_NATIVE=0``).

* :func:`blend_product`: ``coefficients @ matrix`` with a constant model matrix (a
  kept pack of the matrix on the CPU: the native blend kernel's panels, or MKL's packs;
  :func:`blend_path` says which);
* :func:`skin` and :func:`skin_and_place`: linear blend skinning, and skinning with the
  placement of the posed body (the native sparse kernel, or blocked dense products
  with hand-written backwards);
* :func:`native_occlusion`: the per-texel occlusion of
  :func:`kornia_tpose.texture.texel_occlusion` by a native kernel on the CPU (the loop
  reference's result, bit for bit);
* :func:`~kornia_tpose.kernels.pairs.pair_residual_sums`: the texture-consistency
  loss's sums over pairs of frames (a native kernel on the CPU, forward and backward);
* :func:`run_chunks`: independent chunks of work on a few CPU threads;
* :class:`KernelCache`: what these keep between calls for one body model (a body owns
  one; it sees in-place changes that bump a tensor's version counter, not writes through
  ``.data`` or numpy: :func:`kornia_tpose.kernels.cache.clear_caches` refreshes a model
  after those, see :mod:`kornia_tpose.kernels.cache`);
* :func:`native_available` and :func:`native_path`: whether the native *skinning*
  kernel (``_skinning``, x86-64 with AVX2 + FMA or AVX-512F) runs here, and which
  variant a dtype gets;
* :func:`native_occlusion_available`: whether the native occlusion kernel
  (``_occlusion``) is built and not turned off;
* :func:`native_pairs_available`: whether the native pair-sums kernel (``_pairs``) is
  built and not turned off;
* :func:`native_blend_available` and :func:`blend_path`: whether the native blend
  kernel (``_blend``, x86-64 with AVX2 + FMA) runs here, and which packed product a
  float32 CPU blend gets.

Each of the four kernels is optional and checked on its own: a machine may have one
without another (the skinning and blend kernels are built on x86-64 only, the other two
wherever a C compiler is found), and ``KORNIA_TPOSE_NATIVE=0`` turns all four off.

The public functions that hand raw pointers to a native kernel
(:func:`native_occlusion`, :func:`~kornia_tpose.kernels.pairs.pair_residual_sums`) check
shapes, devices and index ranges first (metadata and one ``aminmax`` over the indices),
so that no call can make a kernel read or write out of bounds.

No function here changes global state (torch's thread counts included).
"""

from kornia_tpose.kernels._native import native_available, native_path
from kornia_tpose.kernels._packed import blend_path, native_blend_available
from kornia_tpose.kernels.blend import blend_product
from kornia_tpose.kernels.cache import KernelCache, clear_caches
from kornia_tpose.kernels.occlusion import native_occlusion, native_occlusion_available
from kornia_tpose.kernels.pairs import native_pairs_available
from kornia_tpose.kernels.parallel import run_chunks
from kornia_tpose.kernels.skinning import skin, skin_and_place

__all__ = [
    "KernelCache",
    "blend_path",
    "blend_product",
    "clear_caches",
    "native_available",
    "native_blend_available",
    "native_occlusion",
    "native_occlusion_available",
    "native_pairs_available",
    "native_path",
    "run_chunks",
    "skin",
    "skin_and_place",
]
