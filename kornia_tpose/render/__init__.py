"""Rasterization of triangle meshes and rendering of images, masks, depth and part labels."""

from kornia_tpose.geometry.camera_model import screen_vertices_for
from kornia_tpose.render.fragments import Fragments
from kornia_tpose.render.io import (
    PART_COLORS,
    colorize_parts,
    encode_image,
    export_textured_mesh,
    image_to_uint8,
    save_image,
)
from kornia_tpose.render.rasterize import rasterize, rasterize_mesh
from kornia_tpose.render.rasterize_naive import rasterize_naive
from kornia_tpose.render.renderer import (
    Lighting,
    MeshRenderer,
    RenderOutput,
    interpolate_face_attributes,
    render_mesh,
)

__all__ = [
    "PART_COLORS",
    "Fragments",
    "Lighting",
    "MeshRenderer",
    "RenderOutput",
    "colorize_parts",
    "encode_image",
    "export_textured_mesh",
    "image_to_uint8",
    "interpolate_face_attributes",
    "rasterize",
    "rasterize_mesh",
    "rasterize_naive",
    "render_mesh",
    "save_image",
    "screen_vertices_for",
]
