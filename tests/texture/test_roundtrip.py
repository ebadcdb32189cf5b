"""Round trip: render a textured synthetic body, extract its texture maps, compare.

The images are rendered here from the rasterizer's fragments with an *analytic*
texture: each pixel's UV (barycentric interpolation of the UV corners of the face
it sees) is fed to a smooth colour function, so the rendering itself has no
resampling error. Extraction then samples the image bilinearly between pixel centres.
"""

import math

import pytest
import torch

from kornia_tpose.body.synthetic import synthetic_smpl, synthetic_uv
from kornia_tpose.geometry import WeakPerspectiveCamera, axis_angle_to_rotmat
from kornia_tpose.render.rasterize import rasterize
from kornia_tpose.texture import UVAtlas, extract_texture_maps, texel_points

SIZE = (160, 160)


def colour(uv: torch.Tensor) -> torch.Tensor:
    """A smooth, structured RGB pattern over UV space ``(..., 2) -> (..., 3)``."""
    u, v = uv[..., 0], uv[..., 1]
    return torch.stack([
        0.5 + 0.35 * torch.sin(2 * math.pi * (1.5 * u + 0.5 * v)),
        0.5 + 0.35 * torch.cos(2 * math.pi * (0.5 * u - 1.5 * v)),
        0.5 + 0.3 * torch.sin(2 * math.pi * (u + v) + 1.0),
    ], dim=-1)


def render(vertices, faces, uv, uv_faces, camera):
    frags = rasterize(camera.to_screen(vertices, SIZE), faces, SIZE)
    corners = uv[uv_faces[frags.pix_to_face.clamp_min(0)]]  # (B, H, W, 3, 2)
    pixel_uv = (frags.bary[..., None] * corners).sum(-2)
    image = colour(pixel_uv) * frags.mask[..., None]
    return image.permute(0, 3, 1, 2)


@pytest.fixture(scope="module")
def setup():
    model = synthetic_smpl(dtype=torch.float64)
    uv_np, uv_faces_np = synthetic_uv()
    uv, uv_faces = torch.from_numpy(uv_np), torch.from_numpy(uv_faces_np)
    atlas = UVAtlas.from_arrays(uv_np, uv_faces_np, 96, faces=model.faces.numpy())
    pose = torch.zeros(1, 24, 3, dtype=torch.float64)
    pose[0, 0] = torch.tensor([math.pi, 0.0, 0.0])
    pose[0, 16] = torch.tensor([0.0, 0.0, -0.6])  # left shoulder down a little
    pose[0, 17] = torch.tensor([0.0, 0.0, 0.6])
    rot = axis_angle_to_rotmat(torch.tensor([[0.0, 0.7, 0.0], [0.0, -0.7, 0.0]],
                                            dtype=torch.float64))
    cams = WeakPerspectiveCamera(torch.tensor([0.9, 0.9], dtype=torch.float64),
                                 torch.zeros(2, 2, dtype=torch.float64), rot)
    vertices = model(pose=pose).vertices.expand(2, -1, -1)
    images = render(vertices, model.faces, uv, uv_faces, cams)
    return model, atlas, pose, cams, images, uv, uv_faces


def texel_centre_colours(atlas):
    r = atlas.resolution
    rows, cols = torch.meshgrid(torch.arange(r), torch.arange(r), indexing="ij")
    centres = torch.stack([(cols + 0.5) / r, 1 - (rows + 0.5) / r], -1).double()
    return colour(centres).permute(2, 0, 1)


def extract(model, atlas, cams, images, pose, transl=None, min_cos_angle=None):
    vertices = model(pose=pose.expand(2, -1, -1), transl=transl).vertices
    return extract_texture_maps(images, vertices, model.faces, cams, atlas, erode=1,
                                min_cos_angle=min_cos_angle)


def test_roundtrip_texture_matches_source_on_visible_texels(setup):
    model, atlas, pose, cams, images, uv, uv_faces = setup
    # grazing texels are left out (min_cos_angle): there one pixel spans many texels
    maps = extract(model, atlas, cams, images, pose, min_cos_angle=0.5)
    want = texel_centre_colours(atlas)
    # the pattern is a function of UV, so the image jumps where the surface crosses a UV
    # seam: leave out texels whose four bilinear taps show UVs far from their own (one
    # pixel is ~0.02 in UV here; 0.1 is five pixels, i.e. a jump)
    flat, texel_faces, bary = atlas.texels()
    texel_uv = (bary[..., None] * uv[uv_faces[texel_faces]]).sum(1)
    vertices = model(pose=pose.expand(2, -1, -1)).vertices
    screen = cams.to_screen(texel_points(vertices, model.faces, texel_faces, bary), SIZE)
    frags = rasterize(cams.to_screen(vertices, SIZE), model.faces, SIZE)
    same = torch.ones(2, len(flat), dtype=torch.bool)
    for dx in (0, 1):
        for dy in (0, 1):
            x = (screen[..., 0].floor().long() + dx).clamp(0, SIZE[1] - 1)
            y = (screen[..., 1].floor().long() + dy).clamp(0, SIZE[0] - 1)
            batch = torch.arange(2)[:, None]
            face = frags.pix_to_face[batch, y, x]
            tap_uv = (frags.bary[batch, y, x][..., None] * uv[uv_faces[face.clamp_min(0)]]).sum(-2)
            same &= (face >= 0) & ((tap_uv - texel_uv).norm(dim=-1) < 0.1)
    visible = maps.visibility.reshape(2, -1)[:, flat].bool()
    interior = visible & same
    assert interior.sum() > 2000 and interior.sum() > 0.8 * visible.sum()
    got = maps.texture.reshape(2, 3, -1)[:, :, flat].permute(0, 2, 1)[interior]
    err = (got - want.reshape(3, -1)[:, flat].T.expand(2, -1, -1)[interior]).abs()
    print(f"round trip |A - source| on {int(interior.sum())} of {int(visible.sum())} visible "
          f"texels: mean {err.mean():.2e}, p99 {err.quantile(0.99):.2e}, max {err.max():.2e}")
    # Tolerance: bilinear interpolation between pixel centres reproduces functions that
    # are linear in the image, so where the four taps lie on one face (UV affine in the
    # image) the error is at most M d^2 / 2, with d the UV distance to the farthest tap
    # and M = 0.35 * (2 pi)^2 * 2.5 ~ 35 the pattern's largest second derivative: with
    # d ~ 0.02-0.03, about 1e-2. Across face edges the image-to-UV map bends, adding a
    # term of the same order; the measured figures (mean 1.1e-3, p99 1.6e-2, max
    # 2.8e-2) sit within 2x of these bounds.
    assert err.mean() < 2e-3
    assert err.quantile(0.99) < 2e-2
    assert err.max() < 4e-2


def disagreement(maps):
    both = maps.visibility[0, 0] * maps.visibility[1, 0]
    diff = (maps.texture[0] - maps.texture[1]).abs().mean(0)
    return (both * diff).sum() / both.sum().clamp_min(1)


def test_roundtrip_perturbed_pose_disagrees_and_gradient_restores(setup):
    model, atlas, pose, cams, images, _, _ = setup
    truth = disagreement(extract(model, atlas, cams, images, pose))
    offset = torch.tensor([[0.03, -0.02, 0.02]], dtype=torch.float64)
    wrong = disagreement(extract(model, atlas, cams, images, pose, offset.expand(2, -1)))
    print(f"two-view disagreement: true pose {truth:.4f}, perturbed {wrong:.4f}")
    assert wrong > 2 * truth
    transl = offset.clone().requires_grad_(True)
    loss = disagreement(extract(model, atlas, cams, images, pose, transl.expand(2, -1)))
    loss.backward()
    assert torch.isfinite(transl.grad).all()
    # the descent direction points back toward the true translation (0)
    cosine = torch.nn.functional.cosine_similarity(-transl.grad, -offset).item()
    print(f"cosine(descent direction, direction to the truth) = {cosine:.3f}")
    assert cosine > 0.5
    step = transl.detach() - 0.01 * transl.grad / transl.grad.norm()
    assert step.norm() < offset.norm()
    after = disagreement(extract(model, atlas, cams, images, pose, step.expand(2, -1)))
    assert after < wrong
