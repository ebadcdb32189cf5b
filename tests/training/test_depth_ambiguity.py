import math

import pytest
import torch

from kornia_tpose.geometry.camera import WeakPerspectiveCamera
from kornia_tpose.geometry.rotations import axis_angle_to_rotmat
from kornia_tpose.losses.composite import LossWeights
from kornia_tpose.render.renderer import render_mesh
from kornia_tpose.texture import TextureMapper
from kornia_tpose.texture.atlas import UVAtlas
from kornia_tpose.training.fitting.depth_ambiguity import (
    LIMB_BONES,
    consensus_of_others,
    flip_bone_depth,
    global_rotations,
    resolve_depth_ambiguities,
    texture_reprojection_error,
)
from kornia_tpose.training.fitting.fit import FitConfig, fit_frames
from kornia_tpose.training.synthetic.motion import random_poses


def _posed(body, count=3, seed=0):
    pose = random_poses(count, torch.Generator().manual_seed(seed))
    pose[:, 0] = torch.tensor([math.pi, 0.0, 0.0])
    rotmats = axis_angle_to_rotmat(pose)
    return rotmats, body(pose=rotmats, pose_type="rotmat").joints


def _world_loop(rotmats, parents):
    """World rotations by an explicit walk up the tree (no shared code)."""
    out = torch.empty_like(rotmats)
    for j in range(len(parents)):
        chain, k = [], j
        while k >= 0:
            chain.append(k)
            k = parents[k]
        total = torch.eye(3, dtype=rotmats.dtype).expand(rotmats.shape[0], 3, 3)
        for k in reversed(chain):
            total = total @ rotmats[:, k]
        out[:, j] = total
    return out


def test_global_rotations_match_the_walk_up_the_tree(synthetic_body_and_layout):
    body, _ = synthetic_body_and_layout
    parents = body.parents.tolist()
    rotmats, _ = _posed(body)
    torch.testing.assert_close(global_rotations(rotmats, parents), _world_loop(rotmats, parents))


@pytest.mark.parametrize("bone", LIMB_BONES)
def test_flip_keeps_the_image_and_mirrors_the_bone(synthetic_body_and_layout, bone):
    body, _ = synthetic_body_and_layout
    parents = body.parents.tolist()
    rotmats, joints = _posed(body)
    flipped = flip_bone_depth(rotmats, joints, parents, bone)
    new = body(pose=flipped, pose_type="rotmat").joints
    # No joint moves in the image (x, y); the bone's depth changes sign.
    torch.testing.assert_close(new[..., :2], joints[..., :2], atol=2e-6, rtol=0)
    joint, child = bone
    torch.testing.assert_close(new[:, child, 2] - new[:, joint, 2],
                               -(joints[:, child, 2] - joints[:, joint, 2]), atol=2e-6, rtol=0)
    # Every other bone keeps its world direction.
    world_old, world_new = _world_loop(rotmats, parents), _world_loop(flipped, parents)
    others = [k for k in range(len(parents)) if k != joint]
    torch.testing.assert_close(world_new[:, others], world_old[:, others], atol=1e-5, rtol=0)
    # Flipping twice gives the pose back.
    again = flip_bone_depth(flipped, new, parents, bone)
    torch.testing.assert_close(body(pose=again, pose_type="rotmat").joints, joints, atol=2e-6,
                               rtol=0)


def test_flip_selected_frames_and_bad_bone(synthetic_body_and_layout):
    body, _ = synthetic_body_and_layout
    parents = body.parents.tolist()
    rotmats, joints = _posed(body)
    frames = torch.tensor([True, False, True])
    flipped = flip_bone_depth(rotmats, joints, parents, (16, 18), frames)
    torch.testing.assert_close(flipped[1], rotmats[1])
    assert not torch.allclose(flipped[0], rotmats[0])
    with pytest.raises(ValueError, match="bone"):
        flip_bone_depth(rotmats, joints, parents, (16, 19))


def test_search_recovers_planted_flips_with_an_oracle(synthetic_body_and_layout):
    body, _ = synthetic_body_and_layout
    parents = body.parents.tolist()
    rotmats, truth = _posed(body, count=4, seed=3)
    wrong = rotmats
    planted = {0: (1, 4), 1: (16, 18), 3: (19, 21)}
    for frame, bone in planted.items():
        mask = torch.zeros(4, dtype=torch.bool)
        mask[frame] = True
        wrong = flip_bone_depth(wrong, body(pose=wrong, pose_type="rotmat").joints, parents,
                                bone, mask)

    def joints(r):
        return body(pose=r, pose_type="rotmat").joints

    def objective(candidate, current):
        return (joints(candidate) - truth).norm(dim=-1).mean(-1)

    found, flips = resolve_depth_ambiguities(objective, wrong, joints, parents, rounds=1)
    torch.testing.assert_close(joints(found), truth, atol=1e-5, rtol=0)
    for frame, bone in planted.items():
        assert flips[frame, LIMB_BONES.index(bone)] == 1
    assert int(flips.sum()) == len(planted)


@pytest.fixture(scope="module")
def rendered(synthetic_body_and_layout):
    body, layout = synthetic_body_and_layout
    rotmats, _ = _posed(body, count=2, seed=1)
    vertices = body(pose=rotmats, pose_type="rotmat").vertices
    camera = WeakPerspectiveCamera.from_vector(torch.tensor([[0.9, 0.0, 0.0]] * 2))
    g = torch.Generator().manual_seed(0)
    texture = torch.rand(1, 3, 8, 8, generator=g)
    texture = torch.nn.functional.interpolate(texture, size=64, mode="nearest").repeat(2, 1, 1, 1)
    uv = torch.from_numpy(layout.uv).float()
    uv_faces = torch.from_numpy(layout.uv_faces)
    out = render_mesh(vertices, body.faces, camera, (64, 64), texture=texture, uv=uv,
                      uv_faces=uv_faces)
    face_uv = uv[uv_faces]
    return body, vertices, camera, out.image, out.mask, face_uv, texture


def test_reprojection_error_is_lowest_at_the_rendering_pose(rendered):
    body, vertices, camera, images, masks, face_uv, texture = rendered
    weight = torch.ones(2, 1, 64, 64)
    args = (body.faces, face_uv, texture, weight)
    at_truth = texture_reprojection_error(images, masks, vertices, camera, *args)
    moved = WeakPerspectiveCamera.from_vector(torch.tensor([[0.9, 0.06, 0.0]] * 2))
    shifted = texture_reprojection_error(images, masks, vertices, moved, *args)
    assert (at_truth < 0.02).all()
    assert (shifted > 2 * at_truth + 0.02).all()


def test_reprojection_error_counts_unexplained_person_pixels(rendered):
    body, vertices, camera, images, masks, face_uv, texture = rendered
    # No texel defined anywhere: every person pixel is unexplained.
    nothing = torch.zeros(2, 1, 64, 64)
    error = texture_reprojection_error(images, masks, vertices, camera, body.faces, face_uv,
                                       texture, nothing, unexplained_cost=0.3)
    torch.testing.assert_close(error, torch.full((2,), 0.3))
    # A mesh moved out of the image explains nothing either; an empty mask scores 0.
    away = WeakPerspectiveCamera.from_vector(torch.tensor([[0.9, 5.0, 0.0]] * 2))
    weight = torch.ones(2, 1, 64, 64)
    error = texture_reprojection_error(images, masks, vertices, away, body.faces, face_uv,
                                       texture, weight, unexplained_cost=0.3)
    torch.testing.assert_close(error, torch.full((2,), 0.3))
    empty = texture_reprojection_error(images, torch.zeros_like(masks), vertices, camera,
                                       body.faces, face_uv, texture, weight)
    torch.testing.assert_close(empty, torch.zeros(2))


def test_fit_with_depth_search_needs_face_uv_and_runs(tiny_benchmark, synthetic_body_and_layout):
    body, layout = synthetic_body_and_layout
    data = tiny_benchmark
    test = data.indices("test")
    atlas = UVAtlas.from_arrays(layout.uv, layout.uv_faces, 16, faces=layout.faces)
    mapper = TextureMapper(body.faces, atlas)
    config = FitConfig(steps=3, depth_search=True, depth_search_step=1,
                       weights=LossWeights(texture=1.0))
    args = (body, data.images[test], data.keypoints[test], data.confidence[test],
            data.groups("clip")[test], list(range(24)))
    with pytest.raises(ValueError, match="face_uv"):
        fit_frames(*args, config=config, mapper=mapper)
    face_uv = torch.from_numpy(layout.uv[layout.uv_faces]).float()
    result = fit_frames(*args, config=config, mapper=mapper, face_uv=face_uv,
                        person_mask=data.masks[test][:, None].float())
    assert torch.isfinite(result.rot6d).all()
    assert len(result.history["total"]) == 3


def test_consensus_of_others_sums_the_other_frames_of_each_group():
    g = torch.Generator().manual_seed(0)
    texture = torch.rand(5, 3, 4, 4, generator=g, dtype=torch.float64)
    visibility = (torch.rand(5, 1, 4, 4, generator=g) > 0.4).double()
    group = torch.tensor([7, 2, 7, 7, 2])
    total, weight = consensus_of_others(texture, visibility, group)
    for i in range(5):
        others = [j for j in range(5) if j != i and group[j] == group[i]]
        expected = sum(texture[j] * visibility[j] for j in others)
        torch.testing.assert_close(total[i], expected, rtol=0, atol=1e-12)
        torch.testing.assert_close(weight[i], sum(visibility[j] for j in others),
                                   rtol=0, atol=1e-12)
    with pytest.raises(ValueError, match="visibility"):
        consensus_of_others(texture, visibility[:, :, :2], group)
