"""The depth search scores the fit's own loss (fit.py's ``_SearchObjective``).

The reference is the fit's loss composed here as ``fit_frames`` composes it (a
:class:`TexturePoseLoss` of the run's weights on the :class:`LossInputs` of the posed
body), itself checked against the loss ``fit_frames`` logs at its first step.
"""

import copy
import math

import pytest
import torch

from kornia_tpose.geometry.camera import WeakPerspectiveCamera
from kornia_tpose.geometry.rotations import axis_angle_to_rotmat, rotmat_to_rot6d
from kornia_tpose.losses.composite import LossInputs, LossWeights, TexturePoseLoss
from kornia_tpose.losses.silhouette import SilhouetteTarget, strided_vertex_ids
from kornia_tpose.losses.supervised import Joints3dLoss
from kornia_tpose.models.discriminator import PoseShapeDiscriminator
from kornia_tpose.training.fitting.fit import FitConfig, _Frames, _SearchObjective, fit_frames
from kornia_tpose.training.prior.adversarial import discriminator_scores

DTYPE = torch.float64
# (the camera-scale term exp(-10 s)^2 is ~1e-7 at the scenes' scales 0.8-1.2: weighted
# so that its part, ~1e-4, is far above the comparisons' tolerances)
ALL_TERMS = LossWeights(keypoints=1.0, adversarial=0.05, joints3d=2.0, mesh=1.5, shape=0.3,
                        betas_norm=1e-2, silhouette=0.7, camera_scale=1e3)


@pytest.fixture(scope="module")
def body(synthetic_body_and_layout):
    return copy.deepcopy(synthetic_body_and_layout[0]).to(DTYPE)  # the fixture's stays float32


def _scene(body, seed, calibrated):
    """Random parameters and data of 4 frames: two groups, ragged confidences."""
    g = torch.Generator().manual_seed(seed)
    b, joints = 4, body.num_joints
    rotmats = axis_angle_to_rotmat(0.5 * torch.randn(b, joints, 3, generator=g, dtype=DTYPE))
    rotmats[:, 0] = axis_angle_to_rotmat(torch.randn(b, 3, generator=g, dtype=DTYPE))
    betas = 0.5 * torch.randn(b, body.num_betas, generator=g, dtype=DTYPE)
    camera = torch.cat([0.8 + 0.4 * torch.rand(b, 1, generator=g, dtype=DTYPE),
                        0.1 * torch.randn(b, 2, generator=g, dtype=DTYPE)], 1)
    keypoints = torch.rand(b, joints, 2, generator=g, dtype=DTYPE) * 2 - 1
    confidence = torch.rand(b, joints, generator=g, dtype=DTYPE)
    confidence[confidence < 0.4] = 0.0  # each frame its own confidence total
    keypoints = torch.where((confidence > 0)[..., None], keypoints, 0.0)  # as fit_frames reads
    target = 0.3 * torch.randn(b, joints, 3, generator=g, dtype=DTYPE)
    masks = torch.zeros(b, 1, 16, 16, dtype=DTYPE)
    for i in range(b):
        top, left = torch.randint(0, 6, (2,), generator=g).tolist()
        masks[i, 0, top:top + 9, left:left + 7] = 1.0
    group = torch.tensor([3, 3, 1, 1]) if calibrated else torch.tensor([5, 5, 5, 2])
    extrinsics = None
    if calibrated:
        extrinsics = axis_angle_to_rotmat(torch.randn(b, 3, generator=g, dtype=DTYPE))
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        disc = PoseShapeDiscriminator(joints - 1, body.num_betas, pose_hidden=64).to(DTYPE)
    return dict(rotmats=rotmats, betas=betas, camera=camera, keypoints=keypoints,
                confidence=confidence, target=target, masks=masks, group=group,
                extrinsics=extrinsics, disc=disc)


def _fit_loss(body, scene, weights, rotmats, outline):
    """The fit's loss at ``rotmats``, composed as fit_frames composes it."""
    out = body(pose=rotmats, betas=scene["betas"], pose_type="rotmat")
    cam = WeakPerspectiveCamera.from_vector(scene["camera"])
    inputs = LossInputs(
        group=scene["group"], betas=scene["betas"], mesh_vertices=out.canonical_vertices,
        joints=out.joints, camera=cam, keypoints=scene["keypoints"],
        keypoint_confidence=scene["confidence"], pred_joints3d=out.joints,
        gt_joints3d=scene["target"],
        projected_vertices=cam.project(out.vertices[:, outline]),
        silhouette=SilhouetteTarget.from_masks(scene["masks"]), camera_scale=cam.scale,
    )
    if scene["extrinsics"] is not None:
        inputs.mesh_vertices = out.vertices - out.joints[:, :1]
        inputs.extrinsics_rotation = scene["extrinsics"]
    if weights.adversarial > 0:
        inputs.fake_scores = discriminator_scores(scene["disc"], out.rotmats[:, 1:], out.betas)
    loss = TexturePoseLoss(weights, modules={"joints3d": Joints3dLoss(root=0)})
    return loss(inputs).total


def _objective(body, scene, config, outline):
    silhouette = SilhouetteTarget.from_masks(scene["masks"]) if config.weights.silhouette else None
    frames = _Frames(scene["group"], scene["keypoints"], scene["confidence"],
                     list(range(body.num_joints)), scene["target"], scene["extrinsics"],
                     silhouette, outline if silhouette is not None else None)
    disc = scene["disc"] if config.weights.adversarial > 0 else None
    images = torch.zeros(4, 3, 16, 16, dtype=DTYPE)
    return _SearchObjective(body, config, frames, disc, True, None, images, scene["masks"],
                            None, scene["betas"], scene["camera"])


def _logged_fit_loss(body, scene, config):
    """The total fit_frames logs at its first step, started at the scene's parameters."""
    extrinsics = None
    if scene["extrinsics"] is not None:
        extrinsics = torch.eye(4, dtype=DTYPE).repeat(4, 1, 1)
        extrinsics[:, :3, :3] = scene["extrinsics"]
    result = fit_frames(
        body, torch.zeros(4, 3, 16, 16, dtype=DTYPE), scene["keypoints"], scene["confidence"],
        scene["group"], list(range(body.num_joints)), config=_first_step(config),
        target_joints=scene["target"], person_mask=scene["masks"], extrinsics=extrinsics,
        init=(rotmat_to_rot6d(scene["rotmats"]), scene["betas"], scene["camera"]))
    return result.history


def _first_step(config):
    return FitConfig(steps=1, lr=0.0, weights=config.weights,
                     silhouette_points=config.silhouette_points)


def test_the_reproducer_turned_views_give_a_positive_mesh_score(body):
    """Two views 90 degrees apart, identity extrinsics: the posed meshes differ."""
    rotmats = torch.eye(3, dtype=DTYPE).repeat(2, body.num_joints, 1, 1)
    upright = axis_angle_to_rotmat(torch.tensor([math.pi, 0.0, 0.0], dtype=DTYPE))
    turn = axis_angle_to_rotmat(torch.tensor([0.0, math.pi / 2, 0.0], dtype=DTYPE))
    rotmats[0, 0], rotmats[1, 0] = upright, upright @ turn
    scene = dict(rotmats=rotmats, betas=torch.zeros(2, body.num_betas, dtype=DTYPE),
                 camera=torch.tensor([[1.0, 0.0, 0.0]] * 2, dtype=DTYPE),
                 keypoints=torch.zeros(2, body.num_joints, 2, dtype=DTYPE),
                 confidence=torch.ones(2, body.num_joints, dtype=DTYPE), target=None,
                 masks=torch.ones(2, 1, 16, 16, dtype=DTYPE), group=torch.tensor([0, 0]),
                 extrinsics=torch.eye(3, dtype=DTYPE).repeat(2, 1, 1), disc=None)
    config = FitConfig(weights=LossWeights(keypoints=0.0, mesh=1.0))
    score = _objective(body, scene, config, None)(rotmats, rotmats)
    extrinsics = torch.eye(4, dtype=DTYPE).repeat(2, 1, 1)
    history = fit_frames(body, torch.zeros(2, 3, 16, 16, dtype=DTYPE), scene["keypoints"],
                         scene["confidence"], scene["group"], list(range(body.num_joints)),
                         config=FitConfig(steps=1, lr=0.0, weights=config.weights),
                         extrinsics=extrinsics,
                         init=(rotmat_to_rot6d(rotmats), scene["betas"], scene["camera"])).history
    assert history["mesh"][0] > 0.05  # the fit compares the turned posed meshes
    assert (score > 0).all()
    torch.testing.assert_close(score.sum(), torch.tensor(history["mesh"][0], dtype=DTYPE),
                               rtol=1e-9, atol=0)


@pytest.mark.parametrize("calibrated", [False, True])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_search_objective_sums_to_the_fit_loss(body, calibrated, seed):
    scene = _scene(body, seed, calibrated)
    config = FitConfig(weights=ALL_TERMS, silhouette_points=60)
    outline = strided_vertex_ids(int(body.faces.max()) + 1, 60)
    rotmats = scene["rotmats"]
    score = _objective(body, scene, config, outline)(rotmats, rotmats)
    expected = _fit_loss(body, scene, ALL_TERMS, rotmats, outline)
    torch.testing.assert_close(score.sum(), expected, rtol=1e-10, atol=0)
    # the composition above is the fit's: fit_frames logs it (its own discriminator is
    # another, so without the adversarial term)
    weights = LossWeights(**{**ALL_TERMS.as_dict(), "adversarial": 0.0})
    config = FitConfig(weights=weights, silhouette_points=60)
    logged = _logged_fit_loss(body, scene, config)
    reference = _fit_loss(body, scene, weights, rotmats, outline)
    torch.testing.assert_close(torch.tensor(logged["total"][0], dtype=DTYPE), reference,
                               rtol=1e-9, atol=0)
    assert set(logged) >= {"keypoints", "joints3d", "mesh", "shape", "betas_norm", "silhouette",
                           "camera_scale"}
    score = _objective(body, scene, config, outline)(rotmats, rotmats)
    torch.testing.assert_close(score.sum(), reference, rtol=1e-9, atol=0)


@pytest.mark.parametrize("calibrated", [False, True])
def test_a_candidate_scores_the_change_of_the_fit_loss_with_the_others_held(body, calibrated):
    """Frame i's score moves by F(frame i from candidate, the others current) - F(current)."""
    scene = _scene(body, 7, calibrated)
    config = FitConfig(weights=ALL_TERMS, silhouette_points=60)
    outline = strided_vertex_ids(int(body.faces.max()) + 1, 60)
    current = scene["rotmats"]
    candidate = _scene(body, 8, calibrated)["rotmats"]
    objective = _objective(body, scene, config, outline)
    moved = objective(candidate, current) - objective(current, current)
    at_current = _fit_loss(body, scene, ALL_TERMS, current, outline)
    for i in range(4):
        mixed = current.clone()
        mixed[i] = candidate[i]
        change = _fit_loss(body, scene, ALL_TERMS, mixed, outline) - at_current
        torch.testing.assert_close(moved[i], change, rtol=1e-9, atol=1e-12)
