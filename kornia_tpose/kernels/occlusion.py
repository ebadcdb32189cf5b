"""Per-texel occlusion on the CPU by the native kernel (``kornia_tpose.kernels._occlusion``).

:func:`kornia_tpose.texture.texel_occlusion` asks :func:`native_occlusion` first and
takes its PyTorch path where it declines (other devices, the kernel not built,
``KORNIA_TPOSE_NATIVE=0``, graph capture). The kernel runs the loop reference,
:func:`kornia_tpose.texture.visibility.texel_occlusion_naive`, in float64 with that
loop's operations in its order, and finds each texel's candidate faces through a grid
over the texels: its result is the reference's, bit for bit (tested on random scenes,
both cameras, float32 and float64), the views shared out over the calling thread's
OpenMP team (:func:`~kornia_tpose.kernels.parallel.openmp_team`).
"""

from __future__ import annotations

import os

import torch

from kornia_tpose.kernels import parallel
from kornia_tpose.kernels._capture import capture_active

try:
    from kornia_tpose.kernels import _occlusion as _native
except ImportError:  # not built (no compiler at install, another architecture)
    _native = None

__all__ = ["native_occlusion", "native_occlusion_available"]


def native_occlusion_available() -> bool:
    """Whether the occlusion kernel is built and not turned off (``KORNIA_TPOSE_NATIVE=0``)."""
    return _native is not None and os.environ.get("KORNIA_TPOSE_NATIVE", "1") != "0"


def native_occlusion(
    texel_screen: torch.Tensor,
    screen_vertices: torch.Tensor,
    faces: torch.Tensor,
    tolerance: torch.Tensor,
    perspective: bool,
    query: torch.Tensor,
) -> torch.Tensor | None:
    """Occlusion of the queried texels by the native kernel, or ``None`` where it does not run.

    Arguments as :func:`kornia_tpose.texture.texel_occlusion`'s, already checked by it
    (``faces`` within the vertices), with ``query`` ``(B, M)`` bool the texels to look
    at. It runs for float32 and float64 CPU tensors outside graph capture, with the
    kernel available.

    Returns:
        ``(B, M)`` bool, ``True`` where a face hides a queried texel; ``None`` where the
        kernel does not run (the caller's PyTorch path then does).
    """
    tensors = (texel_screen, screen_vertices, tolerance)
    if (not native_occlusion_available() or capture_active()
            or texel_screen.dtype not in (torch.float32, torch.float64)
            or any(t.dtype != texel_screen.dtype or t.device.type != "cpu" for t in tensors)
            or faces.device.type != "cpu" or query.device.type != "cpu"):
        return None
    texel_screen, screen_vertices, tolerance = (t.detach().contiguous() for t in tensors)
    faces = faces.to(torch.int64).contiguous()
    query = query.to(torch.bool).contiguous()
    batch, count = texel_screen.shape[:2]
    out = torch.zeros(batch, count, dtype=torch.bool)
    _native.occlude(batch, count, screen_vertices.shape[1], faces.shape[0],
                    texel_screen.data_ptr(), screen_vertices.data_ptr(), faces.data_ptr(),
                    tolerance.data_ptr(), query.data_ptr(), out.data_ptr(),
                    int(texel_screen.dtype == torch.float64), int(perspective),
                    *parallel.openmp_team())
    return out
