"""Rasterization of triangle meshes and rendering of images, masks, depth and part labels."""

from kornia_tpose.render.fragments import Fragments
from kornia_tpose.render.rasterize import rasterize
from kornia_tpose.render.rasterize_naive import rasterize_naive

__all__ = ["Fragments", "rasterize", "rasterize_naive"]
