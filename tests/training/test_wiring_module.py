"""TexturePoseModule's wiring, value by value: each batch field and config option reaches
its term as the definitions say, checked against loops written here from the paper's
formulas (or a known answer at the ground truth), never against the module's own path.

The regressor is an oracle that answers fixed parameters (the ground truth of the
synthetic scene, or a known perturbation of it), so every expected value is computable
from the batch alone.
"""

from dataclasses import replace

import pytest
import torch

from tests.training.oracle import Oracle

pytest.importorskip("pytorch_lightning")

from kornia_tpose.geometry.camera import WeakPerspectiveCamera  # noqa: E402
from kornia_tpose.geometry.rotations import (  # noqa: E402
    axis_angle_to_rotmat,
    rot6d_to_rotmat,
    rotmat_to_rot6d,
)
from kornia_tpose.losses.composite import LossWeights  # noqa: E402
from kornia_tpose.models import PoseShapeDiscriminator  # noqa: E402
from kornia_tpose.texture import TextureMapper  # noqa: E402
from kornia_tpose.training.data.dataset import collate_samples  # noqa: E402
from kornia_tpose.training.lightning.module import TexturePoseConfig, TexturePoseModule  # noqa: E402
from kornia_tpose.training.prior.real_poses import RealPoseSampler  # noqa: E402
from kornia_tpose.training.synthetic.motion import random_poses  # noqa: E402


def _weights(**on):
    """Every term off except ``on``."""
    return LossWeights(**{name: 0.0 for name in LossWeights().as_dict()} | on)


def _scene(data, labels="keypoints", noise=0.0, seed=0):
    """The test images as one batch, and the truth's parameters (optionally perturbed)."""
    index = data.indices("test")
    batch = collate_samples(data.samples(index, labels=labels))
    rotmats = axis_angle_to_rotmat(data.pose[index])
    if noise:
        g = torch.Generator().manual_seed(seed)
        turn = noise * torch.randn(rotmats.shape[0], rotmats.shape[1], 3, generator=g)
        rotmats = axis_angle_to_rotmat(turn) @ rotmats
    return batch, rotmat_to_rot6d(rotmats), data.betas[index].clone(), data.camera[index].clone()


def _module(body, params, weights, mapper=None, **config):
    rot6d, betas, camera = params
    return TexturePoseModule(Oracle(rot6d, betas, camera), body, mapper=mapper,
                             config=TexturePoseConfig(weights=weights, **config))


def _term(module, batch, name):
    return float(module.loss(batch)[0].terms[name].detach())


def _pooled_l1(texture, visibility, pairs):
    """The texture term by its definition, one texel at a time: the sum over the pairs of
    ``V_i V_j |A_i - A_j|`` over channels and texels, divided by ``C`` times the sum of the
    co-visibility."""
    num, den = 0.0, 0.0
    channels, height, width = texture.shape[1:]
    for i, j in pairs:
        for y in range(height):
            for x in range(width):
                m = float(visibility[i, 0, y, x]) * float(visibility[j, 0, y, x])
                if m == 0.0:
                    continue
                for c in range(channels):
                    num += m * abs(float(texture[i, c, y, x]) - float(texture[j, c, y, x]))
                den += m * channels
    return num / den if den else 0.0


def _members(group):
    """Batch indices of each group, in batch order."""
    ids = group.tolist()
    return [[k for k, g in enumerate(ids) if g == gid] for gid in sorted(set(ids))]


def _all_pairs(group):
    return [(a, b) for m in _members(group) for n, a in enumerate(m) for b in m[n + 1:]]


def _consecutive_pairs(group):
    return [(a, b) for m in _members(group) for a, b in zip(m[:-1], m[1:])]


def test_a_sample_without_a_mask_keeps_every_texel_the_others_keep_their_mask(
        tiny_benchmark, synthetic_body_and_layout, synthetic_paths):
    body, _ = synthetic_body_and_layout
    batch, *params = _scene(tiny_benchmark)
    has_mask = batch.has_mask.clone()
    has_mask[1] = False  # sample 1 has no mask: its zeros must not hide anything
    mask = batch.mask.clone()
    mask[1] = 0.0
    batch = replace(batch, mask=mask, has_mask=has_mask)
    mapper = TextureMapper.from_obj(synthetic_paths.obj, 12)
    module = _module(body, params, _weights(texture=1.0), mapper=mapper)
    term = _term(module, batch, "texture")
    # one frame at a time: the mapper with that frame's mask, or with none
    rot6d, betas, cam = params
    verts = body(pose=rot6d, betas=betas, pose_type="rot6d").vertices
    textures, visibilities = [], []
    for b in range(len(batch)):
        person = batch.mask[b][None, None] if bool(batch.has_mask[b]) else None
        maps = mapper(batch.images[b:b + 1], verts[b:b + 1],
                      WeakPerspectiveCamera.from_vector(cam[b:b + 1]), person_mask=person)
        textures.append(maps.texture)
        visibilities.append(maps.visibility)
    texture, visibility = torch.cat(textures), torch.cat(visibilities)
    assert float(visibility[1].sum()) > 0  # the maskless frame does see texels
    expected = _pooled_l1(texture, visibility, _all_pairs(batch.group))
    assert term == pytest.approx(expected, rel=1e-5, abs=1e-7)


def test_texture_pairs_follow_the_config(tiny_benchmark, synthetic_body_and_layout,
                                         synthetic_paths):
    body, _ = synthetic_body_and_layout
    batch, *params = _scene(tiny_benchmark)
    assert max(len(m) for m in _members(batch.group)) >= 3  # consecutive != all
    mapper = TextureMapper.from_obj(synthetic_paths.obj, 12)
    rot6d, betas, cam = params
    verts = body(pose=rot6d, betas=betas, pose_type="rot6d").vertices
    maps = mapper(batch.images, verts, WeakPerspectiveCamera.from_vector(cam),
                  person_mask=batch.mask[:, None])
    every = _pooled_l1(maps.texture, maps.visibility, _all_pairs(batch.group))
    for pairs, loop in (("consecutive", _consecutive_pairs), ("all", _all_pairs)):
        module = _module(body, params, _weights(texture=1.0), mapper=mapper, pairs=pairs)
        term = _term(module, batch, "texture")
        expected = _pooled_l1(maps.texture, maps.visibility, loop(batch.group))
        assert term == pytest.approx(expected, rel=1e-5, abs=1e-7), pairs
        if pairs == "consecutive":
            assert abs(expected - every) > 1e-4  # the scene tells the two apart


def test_keypoint_joints_select_the_body_joints_of_the_keypoints(
        tiny_benchmark, synthetic_body_and_layout):
    """The synthetic keypoints are the body's 24 joints, projected by our camera without
    noise: given a subset of them, with the joint of each, the term is 0 at the truth."""
    body, _ = synthetic_body_and_layout
    batch, *params = _scene(tiny_benchmark)
    joints = [12, 3, 20, 7, 16, 0, 22]
    batch = replace(batch, keypoints=batch.keypoints[:, joints],
                    keypoint_confidence=batch.keypoint_confidence[:, joints])
    module = _module(body, params, _weights(keypoints=1.0), keypoint_joints=joints)
    assert _term(module, batch, "keypoints") < 1e-8
    # the first seven joints are other joints: the scene tells them apart
    module = _module(body, params, _weights(keypoints=1.0),
                     keypoint_joints=list(range(len(joints))))
    assert _term(module, batch, "keypoints") > 1e-3


@pytest.mark.parametrize("pool_shapes", [True, False])
def test_the_adversarial_term_scores_the_non_root_rotations(
        tiny_benchmark, synthetic_body_and_layout, pool_shapes):
    body, _ = synthetic_body_and_layout
    batch, *params = _scene(tiny_benchmark, noise=0.3)
    rot6d, betas, camera = params
    torch.manual_seed(0)
    disc = PoseShapeDiscriminator(pose_hidden=16)
    poses = random_poses(16, torch.Generator().manual_seed(0))
    real = (RealPoseSampler(poses, torch.randn(16, 10, generator=torch.Generator().manual_seed(1)))
            if pool_shapes else RealPoseSampler(poses))
    module = TexturePoseModule(Oracle(rot6d, betas, camera), body, discriminator=disc,
                               real_poses=real,
                               config=TexturePoseConfig(weights=_weights(adversarial=1.0)))
    term = _term(module, batch, "adversarial")
    # HMR's prior: the 23 relative rotations after the global orientation, and the shape
    # (its score, the last, only when the pool has real shapes to learn it from)
    with torch.no_grad():
        scores = disc(rot6d_to_rotmat(rot6d)[:, 1:], betas)
    if not pool_shapes:
        scores = scores[:, :-1]
    expected = sum(
        sum((float(scores[b, k]) - 1.0) ** 2 for b in range(scores.shape[0])) / scores.shape[0]
        for k in range(scores.shape[1])
    )
    assert term == pytest.approx(expected, rel=1e-5)


def test_smpl_term_uses_the_samples_with_both_pose_and_betas(
        tiny_benchmark, synthetic_body_and_layout):
    body, _ = synthetic_body_and_layout
    batch, *params = _scene(tiny_benchmark, labels="3d", noise=0.2)
    has_betas = batch.has_betas.clone()
    has_betas[1] = False  # a pose label without a shape label
    gt_betas = batch.betas.clone()
    gt_betas[1] = 5.0  # what stands in an unlabelled slot must not count
    batch = replace(batch, betas=gt_betas, has_betas=has_betas)
    rot6d, betas, _ = params
    betas = betas + 0.1  # a shape error on every sample
    params = (rot6d, betas, params[2])
    module = _module(body, params, _weights(smpl=1.0))
    term = _term(module, batch, "smpl")
    pred = rot6d_to_rotmat(rot6d)
    both = [b for b in range(len(batch)) if bool(batch.has_pose[b]) and bool(batch.has_betas[b])]
    assert 1 not in both and len(both) >= 2
    pose_sq = [float(v) ** 2 for b in both for v in (pred[b] - batch.pose[b]).flatten()]
    betas_sq = [float(v) ** 2 for b in both for v in (betas[b] - batch.betas[b])]
    expected = sum(pose_sq) / len(pose_sq) + sum(betas_sq) / len(betas_sq)
    assert term == pytest.approx(expected, rel=1e-5)


@pytest.mark.parametrize("root", [0, (1, 2)])
def test_joints3d_term_centres_on_the_configured_root_over_labelled_samples(
        tiny_benchmark, synthetic_body_and_layout, root):
    body, _ = synthetic_body_and_layout
    batch, *params = _scene(tiny_benchmark, labels="3d", noise=0.2, seed=1)
    has = batch.has_joints3d.clone()
    has[2] = False
    gt = batch.joints3d.clone()
    gt[2] = 7.0  # an unlabelled sample's slot
    batch = replace(batch, joints3d=gt, has_joints3d=has)
    module = _module(body, params, _weights(joints3d=1.0), joints_root=root)
    term = _term(module, batch, "joints3d")
    rot6d, betas, _ = params
    pred = body(pose=rot6d, betas=betas, pose_type="rot6d").joints
    index = [root] if isinstance(root, int) else list(root)
    total, count = 0.0, 0
    for b in range(len(batch)):
        if not bool(batch.has_joints3d[b]):
            continue
        p_root = [sum(float(pred[b, r, d]) for r in index) / len(index) for d in range(3)]
        g_root = [sum(float(gt[b, r, d]) for r in index) / len(index) for d in range(3)]
        for j in range(pred.shape[1]):
            for d in range(3):
                total += abs((float(pred[b, j, d]) - p_root[d]) - (float(gt[b, j, d]) - g_root[d]))
                count += 1
    assert term == pytest.approx(total / count, rel=1e-5)


def test_validation_mpjpe_centres_on_the_configured_root(
        tiny_benchmark, synthetic_body_and_layout):
    """Ground truth = the oracle's joints shifted by a translation per sample: centred on
    the root, MPJPE and PA-MPJPE are 0."""
    body, _ = synthetic_body_and_layout
    batch, *params = _scene(tiny_benchmark, labels="3d")
    rot6d, betas, _ = params
    joints = body(pose=rot6d, betas=betas, pose_type="rot6d").joints
    shift = torch.tensor([0.3, -0.2, 2.0]) * torch.arange(1, len(batch) + 1)[:, None]
    batch = replace(batch, joints3d=joints + shift[:, None])
    logged = {}
    for root in (0, (1, 2)):
        module = _module(body, params, _weights(keypoints=1.0), joints_root=root)
        module.log = lambda name, value, **kw: logged.__setitem__(name, float(value.detach()))
        module.on_validation_epoch_start()
        module.validation_step(batch, 0)
        module.on_validation_epoch_end()  # logs the epoch's means
        assert logged["val/mpjpe"] < 1e-3, root  # millimetres
        assert logged["val/pa_mpjpe"] < 1e-3, root


def test_validation_on_confidence_joints_leaves_out_each_samples_missing_joints(
        tiny_benchmark, synthetic_body_and_layout):
    """``(B, J, 4)`` ground truth: a joint missing (confidence 0) in one sample is left
    out of that sample's error; the others are the oracle's joints shifted, so the error
    is 0 (tests/training/test_validation_metrics.py checks non-zero errors against a
    per-sample reference at several batch sizes)."""
    body, _ = synthetic_body_and_layout
    batch, *params = _scene(tiny_benchmark, labels="3d")
    rot6d, betas, _ = params
    joints = body(pose=rot6d, betas=betas, pose_type="rot6d").joints
    gt = torch.cat([joints + torch.tensor([0.1, 0.2, 3.0]), torch.ones_like(joints[..., :1])], -1)
    gt[0, 5, :3] = 9.0  # sample 0 lacks joint 5: whatever stands there must not count
    gt[0, 5, 3] = 0.0
    batch = replace(batch, joints3d=gt)
    logged = {}
    module = _module(body, params, _weights(keypoints=1.0), joints_root=0)
    module.log = lambda name, value, **kw: logged.__setitem__(name, float(value.detach()))
    module.on_validation_epoch_start()
    module.validation_step(batch, 0)
    module.on_validation_epoch_end()  # logs the epoch's means
    assert logged["val/mpjpe"] < 1e-3
    assert logged["val/pa_mpjpe"] < 1e-3


def test_multiview_mesh_term_moves_each_view_with_its_world_to_camera_rotation(
        tiny_benchmark, synthetic_body_and_layout):
    """One body seen by three calibrated views at general angles (``X_cam = E X_world``):
    the truth, root ``E_b R``, costs 0 in the first view's frame, and a turn of one view's
    root does not. (Two views half a turn apart would not tell ``E`` from ``E^T``.)"""
    body, _ = synthetic_body_and_layout
    data = tiny_benchmark
    first = int(data.indices("test")[0])
    batch = collate_samples(data.samples(data.indices("test")[:3], labels="keypoints"))
    views = axis_angle_to_rotmat(torch.tensor([[0.0, 0.0, 0.0], [0.2, 0.9, 0.1],
                                               [-0.4, -1.7, 0.5]]))
    extrinsics = torch.eye(4).repeat(3, 1, 1)
    extrinsics[:, :3, :3] = views
    batch = replace(batch, group=torch.zeros(3, dtype=torch.int64), extrinsics=extrinsics,
                    has_extrinsics=torch.ones(3, dtype=torch.bool))
    rotmats = axis_angle_to_rotmat(data.pose[first]).repeat(3, 1, 1, 1)
    rotmats[:, 0] = views @ rotmats[:, 0]
    betas, camera = data.betas[[first] * 3], data.camera[[first] * 3]

    def mesh_term(rotmats):
        params = (rotmat_to_rot6d(rotmats), betas, camera)
        return _term(_module(body, params, _weights(mesh=1.0)), batch, "mesh")

    assert mesh_term(rotmats) < 1e-6
    turned = rotmats.clone()
    turned[2, 0] = axis_angle_to_rotmat(torch.tensor([0.0, 0.0, 0.3])) @ turned[2, 0]
    assert mesh_term(turned) > 1e-3


def test_texture_blur_blurs_the_images_the_texture_term_samples(
        tiny_benchmark, synthetic_body_and_layout, synthetic_paths):
    import cv2
    import numpy as np

    body, _ = synthetic_body_and_layout
    batch, *params = _scene(tiny_benchmark)
    mapper = TextureMapper.from_obj(synthetic_paths.obj, 12)
    rot6d, betas, cam = params
    verts = body(pose=rot6d, betas=betas, pose_type="rot6d").vertices
    sigma = 1.5
    size = 2 * int(np.ceil(2 * sigma)) + 1
    blurred = torch.stack([
        torch.from_numpy(cv2.GaussianBlur(img.permute(1, 2, 0).numpy(), (size, size), sigma,
                                          borderType=cv2.BORDER_REFLECT_101)).permute(2, 0, 1)
        for img in batch.images])
    sharp_maps = mapper(batch.images, verts, WeakPerspectiveCamera.from_vector(cam),
                        person_mask=batch.mask[:, None])
    maps = mapper(blurred, verts, WeakPerspectiveCamera.from_vector(cam),
                  person_mask=batch.mask[:, None])
    pairs = _all_pairs(batch.group)
    expected = _pooled_l1(maps.texture, maps.visibility, pairs)
    sharp = _pooled_l1(sharp_maps.texture, sharp_maps.visibility, pairs)
    assert abs(expected - sharp) > 1e-4  # the scene tells blurred from sharp apart
    module = _module(body, params, _weights(texture=1.0), mapper=mapper, texture_blur=sigma)
    assert _term(module, batch, "texture") == pytest.approx(expected, rel=1e-4, abs=1e-6)
    module = _module(body, params, _weights(texture=1.0), mapper=mapper)
    assert _term(module, batch, "texture") == pytest.approx(sharp, rel=1e-5, abs=1e-7)


def test_texture_start_counts_the_texture_term_from_that_regressor_update(
        tiny_benchmark, synthetic_body_and_layout, synthetic_paths, monkeypatch):
    body, _ = synthetic_body_and_layout
    batch, *params = _scene(tiny_benchmark, noise=0.1)
    mapper = TextureMapper.from_obj(synthetic_paths.obj, 12)
    module = _module(body, params, _weights(keypoints=1.0, texture=1.0), mapper=mapper,
                     texture_start=3)
    for updates, counted in ((0, False), (2, False), (3, True), (7, True)):
        monkeypatch.setattr(TexturePoseModule, "regressor_updates",
                            property(lambda s, u=updates: u))
        terms = module.loss(batch)[0].terms
        assert ("texture" in terms) == counted, updates
        assert "keypoints" in terms


@pytest.mark.parametrize("field, value", [("texture_blur", -0.5), ("texture_blur", float("nan")),
                                          ("texture_start", -1), ("texture_start", 2.5)])
def test_texture_blur_and_start_are_checked_by_name(field, value):
    with pytest.raises(ValueError, match=f"TexturePoseConfig.{field}"):
        TexturePoseConfig(**{field: value})


def test_the_silhouette_term_uses_each_samples_mask_and_skips_samples_without_one(
        tiny_benchmark, synthetic_body_and_layout):
    """The term equals the slow loop's value over the samples that have a mask, each on its
    own mask, for the vertices ``silhouette_points`` selects."""
    from kornia_tpose.losses.silhouette import silhouette_loss_naive

    body, _ = synthetic_body_and_layout
    batch, *params = _scene(tiny_benchmark)
    has_mask = batch.has_mask.clone()
    has_mask[1] = False  # sample 1 has no mask: what its slot holds must not count
    mask = batch.mask.clone()
    mask[1] = batch.mask[0]
    batch = replace(batch, mask=mask, has_mask=has_mask)
    module = _module(body, params, _weights(silhouette=1.0), silhouette_points=250)
    term = _term(module, batch, "silhouette")
    rot6d, betas, cam = params
    with torch.no_grad():
        vertices = body(pose=rot6d, betas=betas, pose_type="rot6d").vertices
        stride = -(-vertices.shape[1] // 250)
        points = WeakPerspectiveCamera.from_vector(cam).project(vertices[:, ::stride])
    keep = [b for b in range(len(batch)) if bool(has_mask[b])]
    expected = float(silhouette_loss_naive(points[keep].double(), batch.mask[keep][:, None]))
    assert term == pytest.approx(expected, rel=1e-5)
    everyone = _term(_module(body, params, _weights(silhouette=1.0), silhouette_points=250),
                     replace(batch, has_mask=torch.ones_like(has_mask)), "silhouette")
    assert abs(everyone - expected) > 1e-2 * expected  # the wrong mask would count
