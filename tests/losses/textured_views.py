"""Rendered views of the textured synthetic body, for the evidence tests of the losses.

The synthetic body with a smooth random texture, rendered by
:func:`kornia_tpose.render.renderer.render_mesh` (texture sampled at the interpolated
UV, unshaded) over a per-view background image.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F

from kornia_tpose.body.synthetic import synthetic_smpl, synthetic_uv
from kornia_tpose.geometry import WeakPerspectiveCamera, axis_angle_to_rotmat
from kornia_tpose.render.renderer import render_mesh


def smooth_colours(generator: torch.Generator, batch: int, control: int, size: int):
    """Smooth random colour images ``(batch, 3, size, size)`` in ``[0, 1]``."""
    coarse = torch.rand(batch, 3, control, control, generator=generator)
    fine = F.interpolate(coarse, size=(size, size), mode="bicubic", align_corners=False)
    return fine.clamp(0, 1)


class TexturedBody:
    """The synthetic body with a smooth random texture, and a renderer for it."""

    def __init__(self, seed: int = 0, texture_size: int = 128, control: int = 8) -> None:
        self.smpl = synthetic_smpl()
        uv, uv_faces = synthetic_uv()
        self.uv = uv
        self.uv_faces = uv_faces
        self._uv = torch.as_tensor(uv, dtype=torch.float32)
        self._uv_faces = torch.as_tensor(uv_faces, dtype=torch.long)
        self.generator = torch.Generator().manual_seed(seed)
        self.texture = smooth_colours(self.generator, 1, control, texture_size)

    @property
    def faces(self) -> torch.Tensor:
        return self.smpl.faces

    def render(
        self, vertices: torch.Tensor, camera: WeakPerspectiveCamera, background: torch.Tensor
    ) -> torch.Tensor:
        """Images ``(B, 3, H, W)`` of the posed ``vertices`` over ``background (B, 3, H, W)``."""
        size = tuple(background.shape[-2:])
        return render_mesh(
            vertices, self.faces, camera, size, texture=self.texture, uv=self._uv,
            uv_faces=self._uv_faces, background=background,
        ).image


def yaw_cameras(yaws: list[float], scale: float = 0.9) -> WeakPerspectiveCamera:
    """Weak-perspective cameras seeing the upright body from the given yaw angles."""
    views = len(yaws)
    upright = axis_angle_to_rotmat(torch.tensor([[math.pi, 0.0, 0.0]]).expand(views, 3))
    yaw = torch.zeros(views, 3)
    yaw[:, 1] = torch.tensor(yaws)
    rotation = upright @ axis_angle_to_rotmat(yaw)
    return WeakPerspectiveCamera(torch.full((views,), scale), torch.zeros(views, 2), rotation)
