"""Rasterization of triangle meshes and rendering of images, masks, depth and part labels."""

from kornia_tpose.render.fragments import Fragments
from kornia_tpose.render.rasterize import rasterize, rasterize_mesh, screen_vertices_for
from kornia_tpose.render.rasterize_naive import rasterize_naive

__all__ = ["Fragments", "rasterize", "rasterize_mesh", "rasterize_naive", "screen_vertices_for"]
