"""Whether a view's projection is resolved by its dtype (a value check of the texture maps).

Private: :mod:`kornia_tpose.texture.mapper` is the public face. The occlusion test of
:func:`~kornia_tpose.texture.mapper.extract_texture_maps` runs on the mesh's screen
coordinates and depths; a view whose projected mesh spans only a few of the dtype's
spacings there would give rounding noise for a visibility, and is refused by
:func:`check_resolved` with an error naming the camera's parameter. The threshold is
the public :data:`~kornia_tpose.texture.mapper.MIN_SPAN_SPACINGS`, documented there.
"""

from __future__ import annotations

from typing import NamedTuple

import torch

from kornia_tpose.core.check import ValueCheckError
from kornia_tpose.geometry.camera_model import Camera

#: See :data:`kornia_tpose.texture.mapper.MIN_SPAN_SPACINGS`, which is this value.
MIN_SPAN_SPACINGS = 2**16


class Unresolved(NamedTuple):
    """The first view whose ``span`` is too few spacings of ``magnitude`` (:func:`unresolved`).

    Attributes:
        view: its index in the batch.
        span: what had to be resolved (pixels of the mesh's screen box, or the mesh's
            bounding-box diagonal against its depths).
        magnitude: the largest magnitude of the coordinates it is measured in.
        spacing: the dtype's spacing at ``magnitude``.
        dtype: the dtype's name (``"float32"``).
    """

    view: int
    span: float
    magnitude: float
    spacing: float
    dtype: str


def check_resolved(
    camera: Camera, mesh_screen: torch.Tensor, diagonal: torch.Tensor, queried: torch.Tensor,
    image_size: tuple[int, int],
) -> None:
    """A value check: refuse views whose projection the dtype cannot resolve.

    The occlusion test runs on the screen coordinates ``(u, v)``. A weak-perspective
    camera maps the mesh to ``u = s x W / 2 + c`` with ``c`` near the image centre: for
    a scale ``s`` so small that the mesh spans only a few of the dtype's spacings at
    ``|u|``, the coordinates collapse to ``c`` plus rounding, and the visibility
    becomes noise (float32, a body at ``s = 1e-6``: a tenth of the visible texels,
    at ``1e-8`` every texel, back-facing ones included). A perspective camera,
    ``u = fx X / Z + cx``, does the same at a tiny focal length ``fx`` (float32, two
    spheres 3 m away at ``fx = 0.01``: a third as many wrong as visible); and its depth
    test, on ``1 / Z``, fails once the depth tolerance is only a few spacings of ``Z``
    (the same spheres at 300 m, at a focal length that keeps their size in the image).
    The test itself depends on neither the scale nor the focal length (occlusion along
    the same rays), so such a view is refused rather than answered: among the views
    with a texel in the image (``queried``, ``(B,)``), one whose projected mesh spans
    fewer than :data:`MIN_SPAN_SPACINGS` spacings of its screen coordinates' largest
    magnitude, or, for a perspective camera, whose size (``diagonal``, ``(B,)``, the
    bounding-box diagonal the tolerance is a fraction of) spans fewer than as many
    spacings of its largest depth. A perspective view counts only its vertices in front
    of the camera. The caller skips it when the value checks are off.

    Raises:
        ValueCheckError: on such a view (:func:`screen_error`, :func:`depth_error`).
    """
    if mesh_screen.is_meta or not bool(queried.any()):
        return
    xy, depth = mesh_screen[..., :2], mesh_screen[..., 2]
    if not camera.perspective:
        span = (xy.amax(1) - xy.amin(1)).amax(-1)  # (B,) the larger side of the box
        found = unresolved(span, xy.abs().amax(1).amax(-1), queried)
        if found is not None:
            raise screen_error(camera, image_size, found)
        return
    front = depth > 0  # vertices behind the camera project nowhere
    queried = queried & front.any(1)
    inside = front[..., None]
    span = (xy.masked_fill(~inside, -torch.inf).amax(1)
            - xy.masked_fill(~inside, torch.inf).amin(1)).amax(-1)
    found = unresolved(span, xy.abs().masked_fill(~inside, 0).amax(1).amax(-1), queried)
    if found is not None:
        raise screen_error(camera, image_size, found)
    found = unresolved(diagonal.to(depth.dtype), depth.masked_fill(~front, 0).amax(1),
                       queried)
    if found is not None:
        raise depth_error(camera, found)


def unresolved(
    span: torch.Tensor, magnitude: torch.Tensor, queried: torch.Tensor
) -> Unresolved | None:
    """The first queried view whose ``span`` ``(B,)`` is too few spacings of ``magnitude``.

    The criterion of :func:`check_resolved`: ``span`` below :data:`MIN_SPAN_SPACINGS`
    spacings of the dtype at ``magnitude`` ``(B,)`` (both ``>= 0``). Returns that
    view's :class:`Unresolved`, or ``None``.
    """
    spacing = torch.nextafter(magnitude, magnitude.new_tensor(torch.inf)) - magnitude
    bad = (span < MIN_SPAN_SPACINGS * spacing) & queried
    if not bool(bad.any()):
        return None
    view = int(bad.nonzero()[0, 0])
    return Unresolved(view, float(span[view]), float(magnitude[view]), float(spacing[view]),
                      str(span.dtype).replace("torch.", ""))


def screen_error(
    camera: Camera, image_size: tuple[int, int], found: Unresolved
) -> ValueCheckError:
    """The error for a projected mesh too small to resolve, naming the camera's parameter."""
    view, span, magnitude, gap, dtype = found
    need = MIN_SPAN_SPACINGS * gap
    factor = need / max(span, 1e-300)
    what = (f"the mesh spans {span:.3g} pixels of the {image_size[0]}x{image_size[1]} "
            f"image, where its {dtype} screen coordinates (up to {magnitude:.3g} pixels) "
            f"are spaced {gap:.3g} pixels apart; the occlusion test needs a span of at "
            f"least {MIN_SPAN_SPACINGS} spacings ({need:.3g} pixels)")
    scale = getattr(camera, "scale", None)
    if not camera.perspective and isinstance(scale, torch.Tensor) \
            and scale.shape == (camera.batch_size,):
        s = float(scale[view])
        return ValueCheckError(
            f"camera.scale: expected a weak-perspective scale at which {dtype} resolves "
            f"the projected mesh, got {s:.3g} at index {view}: {what}, which needs a scale "
            f"of at least about {s * factor:.3g} (or float64 inputs)"
        )
    pinhole = getattr(camera, "pinhole", None)  # kornia's, adapted (PinholeAdapter)
    if pinhole is not None:
        fx, fy = float(pinhole.fx[view]), float(pinhole.fy[view])
        return ValueCheckError(
            f"camera.intrinsics: expected focal lengths at which {dtype} resolves the "
            f"projected mesh, got fx = {fx:.3g}, fy = {fy:.3g} at index {view}: {what}, "
            f"which needs focal lengths of at least about {fx * factor:.3g}, "
            f"{fy * factor:.3g} (or the mesh nearer the camera, or float64 inputs)"
        )
    return ValueCheckError(
        f"camera: expected a projection that {dtype} resolves, got one of the mesh at "
        f"index {view} too small: {what} (or pass float64 inputs)"
    )


def depth_error(camera: Camera, found: Unresolved) -> ValueCheckError:
    """The error for a mesh too far from a perspective camera for its depths to resolve."""
    view, span, magnitude, gap, dtype = found
    need = MIN_SPAN_SPACINGS * gap
    what = (f"the mesh's size (bounding-box diagonal {span:.3g}) spans fewer than "
            f"{MIN_SPAN_SPACINGS} spacings of its {dtype} depths (up to {magnitude:.3g}, "
            f"spaced {gap:.3g} apart; {need:.3g} needed), so that the depth test cannot "
            f"tell it from rounding; depths up to about {magnitude * span / need:.3g} "
            f"resolve it")
    name = "camera.extrinsics" if getattr(camera, "pinhole", None) is not None else "camera"
    return ValueCheckError(
        f"{name}: expected the mesh at a depth that {dtype} resolves, got one at index "
        f"{view} too far: {what} (move the camera or the vertices nearer, or pass float64 "
        f"inputs)"
    )
