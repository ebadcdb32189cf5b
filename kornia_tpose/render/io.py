"""Save rendered images (OpenCV) and textured meshes (trimesh: OBJ + MTL + PNG)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from kornia_tpose.core.check import check_faces, check_floating, check_shape, check_tensor

__all__ = ["image_to_uint8", "save_image", "export_textured_mesh", "PART_COLORS",
           "colorize_parts"]

#: RGB colour of each part id (0 background, 1 head, 2 torso, 3/4 left/right arm,
#: 5/6 left/right leg), in [0, 1].
PART_COLORS = (
    (0.0, 0.0, 0.0),
    (0.95, 0.80, 0.20),
    (0.20, 0.60, 0.90),
    (0.90, 0.30, 0.30),
    (0.30, 0.80, 0.35),
    (0.80, 0.40, 0.85),
    (0.95, 0.55, 0.15),
)


def image_to_uint8(image: torch.Tensor) -> np.ndarray:
    """An RGB (or grey) float image in ``[0, 1]`` as an OpenCV ``uint8`` array.

    Convention:
        ``image`` is ``(C, H, W)`` with ``C`` = 3 (RGB) or 1 (grey), or ``(H, W)``;
        values are clipped to ``[0, 1]`` and rounded (``round(255 * x)``). The result is
        ``(H, W, 3)`` in OpenCV's **BGR** channel order, or ``(H, W)`` for grey.

    Example:
        >>> import torch
        >>> image_to_uint8(torch.tensor([[[1.0]], [[0.5]], [[0.0]]])).tolist()
        [[[0, 128, 255]]]
    """
    check_floating(image, "image")
    if image.ndim == 2:
        image = image[None]
    dims = check_shape(image, ["C", "H", "W"], "image")
    if dims["C"] not in (1, 3):
        raise ValueError(f"image: expected 1 or 3 channels, got {dims['C']}")
    array = (image.detach().clamp(0, 1) * 255).round().to(torch.uint8).cpu().numpy()
    if dims["C"] == 1:
        return array[0]
    return np.ascontiguousarray(array[::-1].transpose(1, 2, 0))


def save_image(path: str | Path, image: torch.Tensor) -> Path:
    """Write an RGB / grey float image in ``[0, 1]`` as an 8-bit file with OpenCV.

    See :func:`image_to_uint8` for the layout (RGB in, BGR on disk, as OpenCV expects,
    so the file shows the right colours). The format follows the suffix (``.png``).

    Returns:
        The path written.
    """
    import cv2

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), image_to_uint8(image)):
        raise ValueError(f"path: OpenCV could not write an image to {str(path)!r}")
    return path


def colorize_parts(labels: torch.Tensor) -> torch.Tensor:
    """Part-label image ``(H, W)`` int64 to an RGB image ``(3, H, W)`` with :data:`PART_COLORS`.

    Example:
        >>> import torch
        >>> colorize_parts(torch.tensor([[0, 2]]))[:, 0, 1]
        tensor([0.2000, 0.6000, 0.9000])
    """
    check_tensor(labels, "labels")
    check_shape(labels, ["H", "W"], "labels")
    if labels.is_floating_point() or int(labels.min()) < 0 or int(labels.max()) >= len(
        PART_COLORS
    ):
        raise ValueError(f"labels: expected integer part ids in [0, {len(PART_COLORS) - 1}]")
    palette = torch.tensor(PART_COLORS, dtype=torch.float32, device=labels.device)
    return palette[labels].permute(2, 0, 1)


def export_textured_mesh(
    path: str | Path,
    vertices: torch.Tensor,
    faces: torch.Tensor,
    uv: torch.Tensor,
    uv_faces: torch.Tensor,
    texture: torch.Tensor,
) -> Path:
    """Write a textured mesh as OBJ + MTL + PNG with trimesh.

    Vertices are split where a vertex has several UV coordinates (seams), as OBJ
    viewers need one UV per mesh vertex through trimesh; faces keep their order.

    Convention:
        UV origin at the bottom-left, ``v`` up (the OBJ convention); the texture
        ``(C, R, R')`` has row 0 at the top, so the PNG opens the right way up.

    Args:
        path: the ``.obj`` file; the ``.mtl`` and the ``.png`` are written beside it.
        vertices: ``(N, 3)``.
        faces: ``(F, 3)`` int64.
        uv: ``(T, 2)`` UV coordinates.
        uv_faces: ``(F, 3)`` int64 rows of ``uv`` per face corner.
        texture: ``(3, R, R')`` RGB in ``[0, 1]``.

    Returns:
        The path of the OBJ file.
    """
    import trimesh
    from PIL import Image

    check_floating(vertices, "vertices")
    check_shape(vertices, ["N", 3], "vertices")
    num_faces = check_faces(faces, vertices.shape[0], "faces")
    check_floating(uv, "uv")
    check_shape(uv, ["T", 2], "uv")
    check_shape(uv_faces, [num_faces, 3], "uv_faces")
    check_faces(uv_faces, uv.shape[0], "uv_faces")
    check_floating(texture, "texture")
    check_shape(texture, [3, "R", "S"], "texture")
    path = Path(path)
    if path.suffix.lower() != ".obj":
        raise ValueError(f"path: expected a .obj file, got {str(path)!r}")
    path.parent.mkdir(parents=True, exist_ok=True)
    corners = torch.stack([faces.reshape(-1), uv_faces.reshape(-1)], 1).cpu()
    pairs, new_faces = torch.unique(corners, dim=0, return_inverse=True)
    mesh = trimesh.Trimesh(
        vertices=vertices.detach().cpu().double().numpy()[pairs[:, 0].numpy()],
        faces=new_faces.view(-1, 3).numpy(),
        visual=trimesh.visual.TextureVisuals(
            uv=uv.detach().cpu().double().numpy()[pairs[:, 1].numpy()],
            image=Image.fromarray(image_to_uint8(texture)[..., ::-1].copy()),
        ),
        process=False,
    )
    mesh.export(path, mtl_name=path.with_suffix(".mtl").name)
    return path
