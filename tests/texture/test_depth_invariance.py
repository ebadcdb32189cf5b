"""The weak-perspective texture maps do not see depth: only the visibility does.

This pins the fact behind the demo's monocular finding (``docs/demo.rst``, the texture
signal): a texel samples the image at ``s * (R X)_{xy} + t``, so moving vertices along
the camera's depth axis leaves the texture maps ``A`` unchanged and the texture term's
gradient has no depth component; the (non-differentiated) visibility ``V`` changes.
A pinhole camera does see depth through ``A``.
"""

import torch
from kornia.geometry.camera import PinholeCamera
from texture_scenes import camera, smooth_images, two_spheres

from kornia_tpose.losses import texture_consistency_loss
from kornia_tpose.texture import UVAtlas, extract_texture_maps


def _scene():
    verts, faces, uv, uv_faces = two_spheres(8, 12)
    atlas = UVAtlas.from_arrays(uv, uv_faces, 32, faces=faces)
    return torch.from_numpy(verts), torch.from_numpy(faces), atlas


def _depth_moved(verts, rotation, depth):
    """Each vertex moved by ``depth`` along the camera's z axis (``R^T e_z``)."""
    axis = rotation[0].transpose(-1, -2) @ torch.tensor([0.0, 0.0, 1.0], dtype=verts.dtype)
    return verts + depth[..., None] * axis


def test_depth_changes_visibility_not_texture():
    verts, faces, atlas = _scene()
    cam = camera(3)
    images = smooth_images(1, (48, 48), torch.float64, "cpu")
    g = torch.Generator().manual_seed(0)
    depth = 0.8 * torch.randn(verts.shape[0], generator=g, dtype=torch.float64)
    before = extract_texture_maps(images, verts[None], faces, cam, atlas)
    after = extract_texture_maps(images, _depth_moved(verts, cam.rotation, depth)[None],
                                 faces, cam, atlas)
    torch.testing.assert_close(after.texture, before.texture, rtol=0, atol=1e-12)
    changed = (after.visibility != before.visibility).sum()
    assert changed > 0.05 * before.visibility.sum()


def test_texture_gradient_has_no_depth_component():
    verts, faces, atlas = _scene()
    cam = camera(4, batch=2)
    images = smooth_images(2, (48, 48), torch.float64, "cpu")
    images = images * torch.tensor([1.0, 0.7], dtype=torch.float64)[:, None, None, None]
    v = verts[None].repeat(2, 1, 1).clone().requires_grad_(True)
    maps = extract_texture_maps(images, v, faces, cam, atlas)
    texture_consistency_loss(maps.texture, maps.visibility, torch.tensor([0, 0])).backward()
    axes = cam.rotation.transpose(-1, -2)[:, :, 2]  # each view's depth axis, world frame
    along_depth = (v.grad * axes[:, None]).sum(-1)
    assert v.grad.norm() > 1e-3
    torch.testing.assert_close(along_depth, torch.zeros_like(along_depth), rtol=0, atol=1e-12)


def test_pinhole_texture_does_see_depth():
    verts, faces, atlas = _scene()
    images = smooth_images(1, (48, 48), torch.float64, "cpu")
    eye = torch.eye(4, dtype=torch.float64)[None]
    intrinsics = eye.clone()
    intrinsics[0, 0, 0] = intrinsics[0, 1, 1] = 60.0
    intrinsics[0, :2, 2] = 24.0
    extrinsics = eye.clone()
    extrinsics[0, 2, 3] = 3.0
    size = torch.tensor([48.0], dtype=torch.float64)
    cam = PinholeCamera(intrinsics, extrinsics, size, size)
    depth = torch.full((verts.shape[0],), 0.3, dtype=torch.float64)
    before = extract_texture_maps(images, verts[None], faces, cam, atlas)
    after = extract_texture_maps(images, (verts + depth[:, None] * torch.tensor(
        [0.0, 0.0, 1.0], dtype=torch.float64))[None], faces, cam, atlas)
    both = (before.visibility * after.visibility).bool().expand_as(before.texture)
    assert (after.texture - before.texture)[both].abs().max() > 1e-3
