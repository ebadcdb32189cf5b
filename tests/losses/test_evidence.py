"""Evidence that the consistency losses supervise the pose (the issue's acceptance tests).

Texture consistency: three cameras see one instant of the textured synthetic body
(a multi-view group with known cameras, each over its own textured background); the
body pose of that instant is the unknown, perturbed on the hips, knees, shoulders and
elbows; with a per-view illumination change, the photometric option keeps the loss
minimal at the true pose. Mesh consistency: each view has its own pose estimate; the
first one is right and held fixed (a labelled or reference view), the others start
perturbed.
"""

from __future__ import annotations

import pytest
import torch
from textured_views import TexturedBody, smooth_colours, yaw_cameras

from kornia_tpose.geometry import axis_angle_to_rotmat
from kornia_tpose.losses import mesh_consistency_loss, texture_consistency_loss
from kornia_tpose.metrics import mpjpe
from kornia_tpose.texture import TextureMapper, UVAtlas

pytestmark = pytest.mark.slow

# body-pose rows (SMPL joint - 1) of the hips, knees, shoulders and elbows
LIMBS = [0, 1, 3, 4, 15, 16, 17, 18]
VIEWS = 3


def _scene(size: int = 96, resolution: int = 32, lighting=None, photometric: bool = False):
    body = TexturedBody(seed=0)
    gen = body.generator
    true_pose = 0.2 * torch.randn(1, 23, 3, generator=gen)
    camera = yaw_cameras([0.0, 0.6, -0.6])
    background = smooth_colours(gen, VIEWS, 8, size)

    def forward(body_pose):
        pose = torch.cat([torch.zeros(1, 1, 3), body_pose], dim=1).expand(VIEWS, -1, -1)
        return body.smpl(pose=pose)

    with torch.no_grad():
        truth = forward(true_pose)
        images = body.render(truth.vertices, camera, background)
        if lighting is not None:  # per-view gain and bias: an illumination change
            gain, bias = lighting
            images = gain[:, None, None, None] * images + bias[:, None, None, None]
    atlas = UVAtlas.from_arrays(body.uv, body.uv_faces, resolution, faces=body.faces)
    mapper = TextureMapper(body.faces, atlas, erode=1)
    group = torch.zeros(VIEWS, dtype=torch.long)

    def loss(body_pose):
        maps = mapper(images, forward(body_pose).vertices, camera)
        return texture_consistency_loss(
            maps.texture, maps.visibility, group, photometric=photometric
        )

    def joint_error(body_pose):
        with torch.no_grad():
            return float(mpjpe(forward(body_pose).canonical_joints[:1], truth.canonical_joints[:1]))

    return true_pose, loss, joint_error


def _with_limbs(true_pose, limbs):
    pose = true_pose.clone()
    pose[:, LIMBS] = limbs
    return pose


def test_texture_consistency_is_minimal_at_the_true_pose():
    true_pose, loss, _ = _scene()
    with torch.no_grad():
        at_truth = float(loss(true_pose))
        gen = torch.Generator().manual_seed(1)
        for scale in (0.05, 0.1, 0.2):
            for _ in range(2):
                noise = scale * torch.randn(1, len(LIMBS), 3, generator=gen)
                perturbed = float(loss(_with_limbs(true_pose, true_pose[:, LIMBS] + noise)))
                assert at_truth < perturbed, (scale, at_truth, perturbed)


def test_photometric_texture_consistency_minimal_at_truth_under_illumination_change():
    lighting = (torch.tensor([1.0, 1.4, 0.6]), torch.tensor([0.0, -0.1, 0.15]))
    true_pose, loss, _ = _scene(lighting=lighting, photometric=True)
    _, plain, _ = _scene(lighting=lighting)
    with torch.no_grad():
        at_truth = float(loss(true_pose))
        # without the gain/bias fit the illumination change dominates the loss
        assert float(plain(true_pose)) > 3 * at_truth
        gen = torch.Generator().manual_seed(2)
        for scale in (0.05, 0.1, 0.2):
            noise = scale * torch.randn(1, len(LIMBS), 3, generator=gen)
            perturbed = float(loss(_with_limbs(true_pose, true_pose[:, LIMBS] + noise)))
            assert at_truth < perturbed, (scale, at_truth, perturbed)


def test_descent_on_texture_consistency_alone_reduces_joint_error():
    true_pose, loss, joint_error = _scene()
    gen = torch.Generator().manual_seed(10)
    limbs = true_pose[:, LIMBS] + 0.12 * torch.randn(1, len(LIMBS), 3, generator=gen)
    limbs.requires_grad_()
    optimizer = torch.optim.Adam([limbs], lr=0.01)
    before = joint_error(_with_limbs(true_pose, limbs.detach()))
    start_loss = float(loss(_with_limbs(true_pose, limbs.detach())).detach())
    for _ in range(25):
        optimizer.zero_grad()
        value = loss(_with_limbs(true_pose, limbs))
        value.backward()
        optimizer.step()
    after = joint_error(_with_limbs(true_pose, limbs.detach()))
    end_loss = float(loss(_with_limbs(true_pose, limbs.detach())).detach())
    print(f"texture consistency {start_loss:.4f} -> {end_loss:.4f}, "
          f"MPJPE {before:.1f} -> {after:.1f} mm")
    assert end_loss < start_loss
    assert after < 0.7 * before


def _multiview_meshes(seed: int):
    body = TexturedBody(seed=seed)
    gen = body.generator
    true_pose = 0.2 * torch.randn(1, 23, 3, generator=gen)
    camera = yaw_cameras([0.0, 1.2, 2.5])  # world-to-camera rotations (extrinsics)
    extrinsics = camera.rotation

    def forward(root_cam, body_pose):
        """Posed vertices in each camera's frame: global orientation = the camera's."""
        root = torch.linalg.matrix_exp(_skew(root_cam)) @ extrinsics
        rest = axis_angle_to_rotmat(body_pose)
        return body.smpl(pose=torch.cat([root[:, None], rest], dim=1), pose_type="rotmat")

    return true_pose, extrinsics, forward


def _skew(w):
    zero = torch.zeros_like(w[:, 0])
    return torch.stack([
        torch.stack([zero, -w[:, 2], w[:, 1]], -1),
        torch.stack([w[:, 2], zero, -w[:, 0]], -1),
        torch.stack([-w[:, 1], w[:, 0], zero], -1),
    ], dim=1)


def test_mesh_consistency_minimal_at_truth_and_descent_reduces_joint_error():
    true_pose, extrinsics, forward = _multiview_meshes(seed=3)
    group = torch.zeros(VIEWS, dtype=torch.long)
    gen = torch.Generator().manual_seed(4)
    truth = forward(torch.zeros(VIEWS, 3), true_pose.expand(VIEWS, -1, -1))
    world_truth = (truth.joints[:1] @ extrinsics[:1]).expand(VIEWS - 1, -1, -1)

    def estimates(root, pose):
        """View 0 is the reference estimate (right, held fixed); views 1, 2 vary."""
        return torch.cat([torch.zeros(1, 3), root]), torch.cat([true_pose, pose])

    def errors(root, pose):
        with torch.no_grad():
            out = forward(*estimates(root, pose))
            canonical = mpjpe(out.canonical_joints[1:], truth.canonical_joints[1:])
            world = out.joints @ extrinsics  # X_world = R^T X_cam, as rows
            return float(canonical), float(mpjpe(world[1:], world_truth, root=0))

    for extrinsic in (False, True):
        kwargs = {"rotation": extrinsics, "center": True} if extrinsic else {}

        def loss(root, pose, kwargs=kwargs):
            out = forward(*estimates(root, pose))
            vertices = out.vertices if kwargs else out.canonical_vertices
            return mesh_consistency_loss(vertices, group, **kwargs)

        right = (torch.zeros(VIEWS - 1, 3), true_pose.expand(VIEWS - 1, -1, -1))
        at_truth = float(loss(*right).detach())
        assert at_truth < 1e-6
        # views 1 and 2 start from perturbed poses (and orientations, with extrinsics)
        pose = true_pose.expand(VIEWS - 1, -1, -1) + 0.15 * torch.randn(
            VIEWS - 1, 23, 3, generator=gen
        )
        root = 0.2 * torch.randn(VIEWS - 1, 3, generator=gen) if extrinsic else right[0]
        pose.requires_grad_()
        root.requires_grad_(extrinsic)
        start = errors(root, pose)
        assert float(loss(root, pose).detach()) > at_truth + 1e-3
        optimizer = torch.optim.Adam([pose, root] if extrinsic else [pose], lr=0.03)
        for _ in range(40):
            optimizer.zero_grad()
            loss(root, pose).backward()
            optimizer.step()
        end = errors(root, pose)
        print(f"extrinsics={extrinsic}: canonical MPJPE {start[0]:.1f} -> {end[0]:.1f} mm, "
              f"world MPJPE {start[1]:.1f} -> {end[1]:.1f} mm")
        assert end[0] < 0.25 * start[0]
        if extrinsic:
            assert end[1] < 0.25 * start[1]
