"""Save rendered images (OpenCV) and textured meshes (trimesh: OBJ + MTL + PNG)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from kornia_tpose.core.check import (
    ShapeError,
    check_faces,
    check_finite,
    check_floating,
    check_positive,
    check_shape,
    check_tensor,
)

__all__ = ["image_to_uint8", "encode_image", "save_image", "export_textured_mesh",
           "PART_COLORS", "colorize_parts"]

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


def image_to_uint8(image: torch.Tensor | np.ndarray) -> np.ndarray:
    """An RGB (or grey) float image in ``[0, 1]`` as an OpenCV ``uint8`` array.

    The library's one conversion of images for files and OpenCV drawing.

    Convention:
        ``image`` is a float tensor ``(C, H, W)`` with ``C`` = 3 (RGB) or 1 (grey), or
        ``(H, W)``; values are clipped to ``[0, 1]`` and rounded (``round(255 * x)``).
        The result is ``(H, W, 3)`` in OpenCV's **BGR** channel order, or ``(H, W)``
        for grey. A ``uint8`` numpy array ``(H, W, 3)`` (BGR) or ``(H, W)`` is taken
        as already converted and returned as it is (so that pictures composed with
        OpenCV go through the same functions).

    Args:
        image: a float tensor ``(C, H, W)`` or ``(H, W)`` in ``[0, 1]``, or a ``uint8``
            numpy array ``(H, W, 3)`` (BGR) or ``(H, W)``.

    Returns:
        The ``uint8`` array ``(H, W, 3)`` (BGR) or ``(H, W)``.

    Raises:
        TypeError: when ``image`` is neither a floating-point tensor nor a ``uint8``
            array ``(H, W, 3)`` or ``(H, W)``.
        ShapeError: when a tensor ``image`` is not ``(C, H, W)`` or ``(H, W)``, or
            ``image`` has no pixel (``H`` or ``W`` zero).
        ValueError: when a tensor ``image`` has a number of channels ``C`` other than
            1 or 3.

    Example:
        >>> import torch
        >>> image_to_uint8(torch.tensor([[[1.0]], [[0.5]], [[0.0]]])).tolist()
        [[[0, 128, 255]]]
    """
    if isinstance(image, np.ndarray):
        if image.dtype != np.uint8 or not (
            image.ndim == 2 or (image.ndim == 3 and image.shape[2] == 3)
        ):
            raise TypeError(f"image: expected a float tensor or a uint8 array (H, W, 3) or "
                            f"(H, W), got an array {image.dtype} of shape {image.shape}")
        if 0 in image.shape[:2]:
            raise ShapeError(f"image: expected at least 1 x 1 pixels, got shape {image.shape}")
        return image
    check_floating(image, "image")
    if image.ndim == 2:
        image = image[None]
    dims = check_shape(image, ["C", "H", "W"], "image")
    if dims["C"] not in (1, 3):
        raise ValueError(f"image: expected 1 or 3 channels, got {dims['C']}")
    if not (dims["H"] and dims["W"]):
        raise ShapeError(
            f"image: expected at least 1 x 1 pixels, got shape {tuple(image.shape)}"
        )
    array = (image.detach().clamp(0, 1) * 255).round().to(torch.uint8).cpu().numpy()
    if dims["C"] == 1:
        return array[0]
    return np.ascontiguousarray(array[::-1].transpose(1, 2, 0))


def encode_image(image: torch.Tensor | np.ndarray, suffix: str = ".png", *,
                 scale: int = 1) -> bytes:
    """The bytes of an image file, as :func:`save_image` writes them.

    Args:
        image: see :func:`image_to_uint8`.
        suffix: the format (``".png"``, ``".jpg"``, ...).
        scale: an integer ``>= 1``: every pixel becomes a ``scale x scale`` block
            (nearest neighbour), so that small images stay sharp when enlarged.

    Returns:
        The encoded file's bytes.

    Raises:
        ValueError: when ``scale`` is not an integer ``>= 1``, OpenCV cannot encode
            the format ``suffix``, or ``image`` has a channel count other than 1 or 3.
        TypeError: when ``image`` is neither a floating-point tensor nor a ``uint8``
            array (see :func:`image_to_uint8`).
        ShapeError: when ``image`` is not ``(C, H, W)`` or ``(H, W)``, or has no pixel.
    """
    import cv2

    scale = check_positive(scale, "scale", "an integer >= 1", integer=True)
    array = image_to_uint8(image)
    if scale > 1:
        array = np.repeat(np.repeat(array, scale, axis=0), scale, axis=1)
    try:
        ok, encoded = cv2.imencode(suffix, array)
    except cv2.error:  # no encoder for that suffix
        ok = False
    if not ok:
        raise ValueError(f"suffix: OpenCV could not encode an image as {suffix!r}")
    return encoded.tobytes()


def save_image(path: str | Path, image: torch.Tensor | np.ndarray, *, scale: int = 1) -> Path:
    """Write an RGB / grey float image in ``[0, 1]`` as an 8-bit file with OpenCV.

    The library's one image writer. See :func:`image_to_uint8` for the layout (RGB
    in, BGR on disk, as OpenCV expects, so the file shows the right colours; a
    ``uint8`` BGR array is written as it is) and :func:`encode_image` for ``scale``.
    The format follows the suffix (``.png``); missing parent folders are created.

    Args:
        path: the file to write; its suffix (``.png``, ``.jpg``, ...) picks the format.
        image: see :func:`image_to_uint8`.
        scale: an integer ``>= 1``, see :func:`encode_image`.

    Returns:
        The path written.

    Raises:
        ValueError: when OpenCV cannot write the format of ``path``'s suffix,
            ``scale`` is not an integer ``>= 1``, or ``image`` has a channel count
            other than 1 or 3.
        TypeError: when ``image`` is neither a floating-point tensor nor a ``uint8``
            array (see :func:`image_to_uint8`).
        ShapeError: when ``image`` is not ``(C, H, W)`` or ``(H, W)``, or has no pixel.
    """
    path = Path(path)
    try:
        data = encode_image(image, path.suffix, scale=scale)
    except ValueError as error:
        if str(error).startswith("suffix:"):
            raise ValueError(f"path: OpenCV could not write an image to {str(path)!r} "
                             f"(unknown format {path.suffix!r})") from None
        raise
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(data)
    return path


def colorize_parts(labels: torch.Tensor) -> torch.Tensor:
    """Part-label image ``(H, W)`` to an RGB image ``(3, H, W)`` with :data:`PART_COLORS`.

    ``labels`` is an integer tensor of any integer dtype (``uint8`` ... ``int64``; not
    bool nor float) holding part ids in ``[0, 6]``. An empty image (``H`` or ``W``
    zero) gives an empty ``(3, H, W)`` image. The result is float32 on the labels'
    device.

    Args:
        labels: ``(H, W)`` integer part ids in ``[0, 6]``.

    Returns:
        ``(3, H, W)`` float32 RGB colours in ``[0, 1]``.

    Raises:
        TypeError: when ``labels`` is not an integer tensor.
        ShapeError: when it is not ``(H, W)``.
        ValueError: when a part id is out of ``[0, 6]``.

    Example:
        >>> import torch
        >>> colorize_parts(torch.tensor([[0, 2]]))[:, 0, 1]
        tensor([0.2000, 0.6000, 0.9000])
    """
    check_tensor(labels, "labels")
    check_shape(labels, ["H", "W"], "labels")
    last = len(PART_COLORS) - 1
    if labels.is_floating_point() or labels.is_complex() or labels.dtype == torch.bool:
        raise TypeError(f"labels: expected an integer tensor of part ids in [0, {last}], got "
                        f"{labels.dtype}")
    # int64 indices: a uint8 index tensor would be taken as a mask.
    labels = labels.to(torch.int64)
    if labels.numel():
        low, high = (int(v) for v in torch.aminmax(labels))
        if low < 0 or high > last:
            raise ValueError(f"labels: expected part ids in [0, {last}], got values in "
                             f"[{low}, {high}]")
    palette = torch.tensor(PART_COLORS, dtype=torch.float32, device=labels.device)
    return palette[labels].permute(2, 0, 1)


def _check_texture_name(path: Path) -> None:
    """Refuse to replace a ``<name>.png`` that is not this mesh's texture.

    The texture of ``<name>.obj`` is ``<name>.png``; an existing one is this mesh's
    (an earlier export, replaced) only when ``<name>.mtl`` names it.
    """
    image, mtl = path.with_suffix(".png"), path.with_suffix(".mtl")
    if not (image.exists() or image.is_symlink()):
        return
    try:
        records = [line.split(None, 1) for line in mtl.read_text(errors="replace").splitlines()]
    except OSError:
        records = []
    if not any(len(r) == 2 and r[0] == "map_Kd" and r[1].strip() == image.name
               for r in records):
        raise FileExistsError(
            f"path: the texture of {path.name} would be written to {image}, which exists "
            f"and is not that mesh's texture (no {mtl.name} naming it); move it or choose "
            "another mesh name"
        )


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
        path: the ``.obj`` file; the ``.mtl`` and the ``.png`` are written beside it,
            named after it (``a.obj``: ``a.mtl``, ``a.png``, material ``a``), so
            meshes exported into one folder do not share (overwrite) a texture.
        vertices: ``(N, 3)``, finite.
        faces: ``(F, 3)`` int64.
        uv: ``(T, 2)`` UV coordinates, finite.
        uv_faces: ``(F, 3)`` int64 rows of ``uv`` per face corner.
        texture: ``(3, R, R')`` RGB in ``[0, 1]``, finite.

    Returns:
        The path of the OBJ file.

    Raises:
        ShapeError: when an argument does not have the shape above (``uv_faces`` not
            one row per row of ``faces``, a texture with other than 3 channels).
        TypeError: when ``vertices``, ``uv`` or ``texture`` is not floating point, or
            ``faces`` or ``uv_faces`` not ``int64``.
        ValueError: when a face index is out of range (of ``vertices`` or ``uv``), or
            ``path`` is not a ``.obj`` file or its name has white space (which the
            ``mtllib`` / ``map_Kd`` records cannot hold).
        FileExistsError: ``<name>.png`` exists and is not this mesh's texture (no
            ``<name>.mtl`` names it): another file is not replaced.
        ValueCheckError: on non-finite vertices, UV coordinates or texture values
            (value checks, see :mod:`kornia_tpose.core.check`). Every argument is
            checked before a file or folder is written.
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
    # Value checks, before anything is written: OBJ readers choke on "nan" vertices and
    # a NaN texel has no 8-bit colour.
    check_finite(vertices, "vertices")
    check_finite(uv, "uv")
    check_finite(texture, "texture")
    path = Path(path)
    if path.suffix.lower() != ".obj":
        raise ValueError(f"path: expected a .obj file, got {str(path)!r}")
    if any(c.isspace() for c in path.stem):
        raise ValueError(f"path: expected a file name without white space (the .obj names "
                         f"its .mtl and the .mtl its .png by that name), got {path.name!r}")
    _check_texture_name(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    corners = torch.stack([faces.reshape(-1), uv_faces.reshape(-1)], 1).cpu()
    pairs, new_faces = torch.unique(corners, dim=0, return_inverse=True)
    # The material, hence the .mtl and the .png (trimesh names the image after the
    # material), is named after the mesh file: meshes exported into one folder keep
    # their own textures (trimesh's default name, "material_0", is one for all).
    material = trimesh.visual.material.SimpleMaterial(
        image=Image.fromarray(image_to_uint8(texture)[..., ::-1].copy()), name=path.stem)
    mesh = trimesh.Trimesh(
        vertices=vertices.detach().cpu().double().numpy()[pairs[:, 0].numpy()],
        faces=new_faces.view(-1, 3).numpy(),
        visual=trimesh.visual.TextureVisuals(
            uv=uv.detach().cpu().double().numpy()[pairs[:, 1].numpy()], material=material),
        process=False,
    )
    mesh.export(path, mtl_name=path.with_suffix(".mtl").name)
    return path
