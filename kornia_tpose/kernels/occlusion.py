"""Per-texel occlusion on the CPU by the native kernel (``kornia_tpose.kernels._occlusion``).

:func:`kornia_tpose.texture.texel_occlusion` asks :func:`native_occlusion` first and
takes its PyTorch path where it declines (other devices, the kernel not built,
``KORNIA_TPOSE_NATIVE=0``, graph capture). The kernel runs the loop reference,
:func:`kornia_tpose.texture.visibility.texel_occlusion_naive`, in float64 with that
loop's operations in its order, and finds each texel's candidate faces through a grid
over the texels: its result is the reference's, bit for bit (tested on random scenes,
both cameras, float32 and float64), the views shared out over the calling thread's
OpenMP team (:func:`~kornia_tpose.kernels.parallel.openmp_team`).

:func:`native_occlusion` checks what the kernel reads before it runs, a direct call
included: the shapes (metadata) and, by one ``aminmax`` over the faces, that every
corner names a vertex; a mistake raises an error that names the argument.
"""

from __future__ import annotations

import os

import torch

from kornia_tpose.core.check import check_faces, check_shape, check_tensor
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

    The arguments are those of :func:`kornia_tpose.texture.texel_occlusion` (see
    there), with ``query`` for its ``active`` and no image size: every queried texel is
    tested, wherever it projects. It runs for float32 and float64 CPU tensors (all three
    floating ones of one dtype) outside graph capture, with the kernel available.

    Args:
        texel_screen: ``(B, M, 3)`` texel ``(u, v, depth)`` (OpenCV pixels, camera
            depth).
        screen_vertices: ``(B, N, 3)`` the mesh's ``(u, v, depth)``, one mesh per view.
        faces: ``(F, 3)`` integer indices into the ``N`` vertices (any integer dtype;
            converted to int64).
        tolerance: ``(B,)`` depth slack: a face occludes a texel only where it is nearer
            than the texel's depth by more than this.
        perspective: whether the depth is a perspective camera's z (faces with a
            corner at ``z <= 0`` are skipped) or a weak-perspective depth.
        query: ``(B, M)`` the texels to look at (converted to bool); the others are
            reported as not occluded.

    Returns:
        ``(B, M)`` bool, ``True`` where a face hides a queried texel; ``None`` where the
        kernel does not run (the caller's PyTorch path then does).

    Raises:
        ShapeError: on shapes other than these.
        TypeError: on faces that are not integers, or an argument that is no tensor.
        ValueError: on a face index outside ``[0, N - 1]``.

    Example:
        >>> screen = torch.tensor([[[0.0, 0.0, 1.0], [4.0, 0.0, 1.0], [0.0, 4.0, 1.0]]])
        >>> texels = torch.tensor([[[1.0, 1.0, 2.0], [1.0, 1.0, 1.0]]])
        >>> out = native_occlusion(texels, screen, torch.tensor([[0, 1, 2]]),
        ...                        torch.tensor([0.01]), False, torch.ones(1, 2, dtype=torch.bool))
        >>> out is None or out.tolist() == [[True, False]]
        True
    """
    dims = _check_shapes(texel_screen, screen_vertices, faces, tolerance, query)
    if not _takes(texel_screen, screen_vertices, faces, tolerance, query):
        return None
    faces = faces.to(torch.int64).contiguous()
    check_faces(faces, dims["N"], "faces")  # the kernel indexes the vertices with them
    return _prepare_and_occlude(texel_screen, screen_vertices, faces, tolerance, perspective,
                                query)


def occlusion_of_checked_inputs(
    texel_screen: torch.Tensor,
    screen_vertices: torch.Tensor,
    faces: torch.Tensor,
    tolerance: torch.Tensor,
    perspective: bool,
    query: torch.Tensor,
) -> torch.Tensor | None:
    """:func:`native_occlusion` for a caller that has checked every input already.

    :func:`~kornia_tpose.texture.visibility.texel_occlusion` checks the shapes and the
    faces' index range before it asks the kernel; this skips checking them again.
    """
    if not _takes(texel_screen, screen_vertices, faces, tolerance, query):
        return None
    return _prepare_and_occlude(texel_screen, screen_vertices,
                                faces.to(torch.int64).contiguous(), tolerance, perspective,
                                query)


def _takes(texel_screen, screen_vertices, faces, tolerance, query) -> bool:
    """Whether the kernel runs these inputs (dtypes, CPU, strided; not under capture)."""
    tensors = (texel_screen, screen_vertices, tolerance)
    return not (
        not native_occlusion_available() or capture_active()
        or texel_screen.dtype not in (torch.float32, torch.float64)
        or any(t.dtype != texel_screen.dtype or t.device.type != "cpu"
               or t.layout != torch.strided for t in tensors)
        or faces.device.type != "cpu" or query.device.type != "cpu"
        or faces.layout != torch.strided or query.layout != torch.strided
    )


def _prepare_and_occlude(texel_screen, screen_vertices, faces, tolerance, perspective, query):
    """Contiguous, detached kernel inputs (faces already int64 and in range), then the call."""
    texel_screen, screen_vertices, tolerance = (
        t.detach().contiguous() for t in (texel_screen, screen_vertices, tolerance))
    return _occlude(texel_screen, screen_vertices, faces, tolerance, perspective,
                    query.to(torch.bool).contiguous())


def _check_shapes(texel_screen, screen_vertices, faces, tolerance, query) -> dict[str, int]:
    """The shape checks of :func:`native_occlusion` (metadata only); the named sizes."""
    for name, t in (("texel_screen", texel_screen), ("screen_vertices", screen_vertices),
                    ("faces", faces), ("tolerance", tolerance), ("query", query)):
        check_tensor(t, name)
    dims = check_shape(texel_screen, ["B", "M", 3], "texel_screen")
    check_shape(screen_vertices, ["B", "N", 3], "screen_vertices", dims)
    check_shape(faces, ["F", 3], "faces", dims)
    check_shape(tolerance, ["B"], "tolerance", dims)
    check_shape(query, ["B", "M"], "query", dims)
    if faces.dtype == torch.bool or faces.is_floating_point() or faces.is_complex():
        raise TypeError(f"faces: expected an integer tensor (int64), got {faces.dtype}")
    return dims


def _occlude(texel_screen, screen_vertices, faces, tolerance, perspective, query):
    """The kernel's call on checked, contiguous CPU tensors (int64 faces, bool query)."""
    batch, count = texel_screen.shape[:2]
    out = torch.zeros(batch, count, dtype=torch.bool)
    _native.occlude(batch, count, screen_vertices.shape[1], faces.shape[0],
                    texel_screen.data_ptr(), screen_vertices.data_ptr(), faces.data_ptr(),
                    tolerance.data_ptr(), query.data_ptr(), out.data_ptr(),
                    int(texel_screen.dtype == torch.float64), int(perspective),
                    *parallel.openmp_team())
    return out
