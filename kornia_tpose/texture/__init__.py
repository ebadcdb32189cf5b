"""UV layouts, the texel atlas, texel visibility and texture maps sampled from images."""

from kornia_tpose.texture.atlas import UVAtlas, clear_atlas_cache, uv_to_texel
from kornia_tpose.texture.blur import blur_images
from kornia_tpose.texture.mapper import (
    TextureMapper,
    TextureMaps,
    extract_texture_maps,
    texel_points,
)
from kornia_tpose.texture.obj import OBJFileError, UVLayout, layout_digest, load_uv_obj
from kornia_tpose.texture.visibility import (
    front_facing,
    inside_image,
    texel_occlusion,
    texel_occlusion_naive,
)

__all__ = [
    "OBJFileError",
    "TextureMapper",
    "TextureMaps",
    "UVAtlas",
    "UVLayout",
    "blur_images",
    "clear_atlas_cache",
    "extract_texture_maps",
    "front_facing",
    "inside_image",
    "layout_digest",
    "load_uv_obj",
    "texel_occlusion",
    "texel_occlusion_naive",
    "texel_points",
    "uv_to_texel",
]
