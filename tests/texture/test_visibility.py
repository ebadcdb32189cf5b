import numpy as np
import open3d as o3d
import pytest
import torch
from texture_scenes import camera, two_spheres

from kornia_tpose.render.rasterize import rasterize
from kornia_tpose.texture import (
    UVAtlas,
    extract_texture_maps,
    front_facing,
    inside_image,
    texel_occlusion,
    texel_occlusion_naive,
    texel_points,
)


def test_texel_occlusion_matches_naive_loop():
    verts, faces, uv, uv_faces = two_spheres(6, 8)
    atlas = UVAtlas.from_arrays(uv, uv_faces, 24, faces=faces)
    _, texel_faces, bary = atlas.texels()
    v = torch.from_numpy(verts)[None].expand(2, -1, -1)
    f = torch.from_numpy(faces)
    cam = camera(3, batch=2)
    size = (40, 40)
    screen = cam.to_screen(v, size)
    texels = cam.to_screen(texel_points(v, f, texel_faces, bary), size)
    frags = rasterize(screen, f, size)
    tol = torch.tensor([0.01, 0.03], dtype=torch.float64)
    fast = texel_occlusion(texels, texel_faces, screen, f, frags.pix_to_face, frags.zbuf, tol)
    slow = texel_occlusion_naive(texels, texel_faces, screen, f, frags.pix_to_face, frags.zbuf,
                                 tol)
    assert slow.any() and not slow.all()
    torch.testing.assert_close(fast, slow)


def test_convention_front_facing_ccw_outward_faces_camera():
    # a CCW triangle in the body frame whose normal points at the camera (-z, OpenCV)
    verts = torch.tensor([[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, -1.0, 0.0]]])
    normal = torch.linalg.cross(verts[0, 1] - verts[0, 0], verts[0, 2] - verts[0, 0])
    assert normal[2] < 0
    cam = camera(0).to(dtype=torch.float32)
    cam = type(cam)(cam.scale, cam.translation, None)
    screen = cam.to_screen(verts, (8, 8))
    faces = torch.tensor([[0, 1, 2], [0, 2, 1]])
    assert front_facing(screen, faces).tolist() == [[True, False]]


def test_convention_inside_image_pixel_centres():
    pts = torch.tensor([[0.0, 0.0], [9.0, 4.0], [9.01, 4.0], [-0.01, 2.0], [4.0, 4.01]])
    assert inside_image(pts, (5, 10)).tolist() == [True, True, False, False, False]


@pytest.mark.parametrize("seed", [0, 1])
def test_visibility_agrees_with_open3d_ray_casting(seed):
    verts, faces, uv, uv_faces = two_spheres(24, 32)
    atlas = UVAtlas.from_arrays(uv, uv_faces, 128, faces=faces)
    v = torch.from_numpy(verts)[None]
    f = torch.from_numpy(faces)
    cam = camera(seed)
    size = (224, 224)
    maps = extract_texture_maps(torch.zeros(1, 1, *size, dtype=torch.float64), v, f, cam, atlas)
    flat, texel_faces, bary = atlas.texels()
    ours = maps.visibility.reshape(-1)[flat].bool().numpy()
    points = texel_points(v, f, texel_faces, bary)
    cam_pts = (points @ cam.rotation.transpose(1, 2))[0].numpy()
    cam_verts = (v @ cam.rotation.transpose(1, 2))[0].numpy()
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(cam_verts.astype(np.float32)),
                        o3d.core.Tensor(faces.astype(np.uint32)))
    origins = cam_pts - [0.0, 0.0, 1e-4]
    rays = np.concatenate([origins, np.tile([0.0, 0.0, -1.0], (len(origins), 1))], 1)
    hit = scene.cast_rays(o3d.core.Tensor(rays.astype(np.float32)))["t_hit"].numpy()
    ref = ~np.isfinite(hit) & inside_image(cam.to_screen(points, size)[0], size).numpy()
    assert 0.3 < ref.mean() < 0.7
    agreement = (ours == ref).mean()
    print(f"visibility agreement with open3d: {agreement:.4%}")
    assert agreement >= 0.99
