"""Optimisation-based fitting: per-frame body parameters from images and 2D keypoints.

Each frame gets its own pose (6D per joint), betas and weak-perspective camera,
optimised with Adam against a weighted sum of the TexturePose terms: 2D keypoint
reprojection, the adversarial prior (a
:class:`~kornia_tpose.models.discriminator.PoseShapeDiscriminator` trained
alongside on real poses, as in HMR), texture consistency and shape consistency
within groups, mesh consistency for multi-view groups, and optionally 3D joints
(the fully supervised reference). It is the demo's experiment and
``kornia-tpose fit``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from functools import partial

import torch
from torch import nn

from kornia_tpose.body.protocol import BodyModel, check_body_model
from kornia_tpose.core.check import (
    ShapeError,
    ValueCheckError,
    check_channels_first,
    check_finite,
    check_floating,
    check_nonnegative,
    check_positive,
    check_range,
    check_shape,
    check_tensor,
    value_checks,
    value_checks_enabled,
)
from kornia_tpose.geometry.camera import WeakPerspectiveCamera
from kornia_tpose.geometry.rotations import (
    axis_angle_to_rotmat,
    rot6d_to_rotmat,
    rotmat_to_rot6d,
)
from kornia_tpose.losses.adversarial import LSGANGeneratorLoss
from kornia_tpose.losses.composite import LossInputs, LossWeights, TexturePoseLoss
from kornia_tpose.losses.keypoints import KeypointLoss, check_normalized_keypoints
from kornia_tpose.losses.mesh_consistency import MeshConsistencyLoss, meshes_in_first_view
from kornia_tpose.losses.pairs import group_pairs
from kornia_tpose.losses.silhouette import SilhouetteLoss, SilhouetteTarget, strided_vertex_ids
from kornia_tpose.losses.supervised import Joints3dLoss
from kornia_tpose.losses.texture_consistency import TextureConsistencyLoss
from kornia_tpose.models.discriminator import PoseShapeDiscriminator
from kornia_tpose.texture.blur import blur_images
from kornia_tpose.training.fitting.depth_ambiguity import (
    consensus_of_others,
    resolve_depth_ambiguities,
    texture_reprojection_error,
)
from kornia_tpose.training.loss_inputs import body_loss_inputs
from kornia_tpose.training.loss_options import check_loss_options, default_weights
from kornia_tpose.training.prior.adversarial import discriminator_scores, discriminator_step
from kornia_tpose.training.prior.real_poses import RealPoseSampler

__all__ = [
    "FitConfig", "FitResult", "fit_frames", "initial_parameters", "mean_real_pose",
]


@dataclass
class FitConfig:
    """Settings of :func:`fit_frames`.

    Attributes:
        steps: Adam steps.
        lr: learning rate of the body parameters.
        weights: the :class:`~kornia_tpose.losses.composite.LossWeights` of the terms
            (the library's one weights type, shared with the training), or a mapping
            term name -> weight, which means what it means to
            :class:`~kornia_tpose.losses.composite.TexturePoseLoss` (the terms it
            names, the others 0; see
            :func:`~kornia_tpose.training.loss_options.check_loss_options`); by default
            keypoints 1 and the shape prior ``betas_norm`` 1e-3. ``"smpl"`` and
            ``"vertices"`` need labels the fitting does not take and must stay 0.
        texture_blur: Gaussian blur (sigma, pixels) of the images before texture
            sampling, which widens the basin of the texture term; 0 for none.
        visibility_every: recompute the texel visibility (a rasterization per image)
            every this many steps and reuse it in between; the visibility is a
            non-differentiated mask (paper §3.3), so only its freshness changes.
        texture_penalty: ``"l1"``, ``"l2"`` or ``"charbonnier"``.
        photometric: fit a gain and bias per pair (illumination changes).
        discriminator_lr: Adam learning rate of the discriminator.
        discriminator_warmup: discriminator steps on real poses vs. the initial
            estimate before fitting starts.
        real_batch: real samples per discriminator step.
        depth_search: at step ``depth_search_step``, search the depth flips of the
            limbs (:func:`~kornia_tpose.training.fitting.depth_ambiguity.resolve_depth_ambiguities`)
            that lower the run's own loss: each frame's flip is kept where it lowers the
            fit's loss with the other frames held, every term computed by the fit's own
            loss functions on the fit's inputs (their per-sample ``reduction="none"``),
            with its weights and ``extrinsics`` (the posed meshes in the first view's
            frame). The texture term alone is replaced, by the texture reprojection
            error of
            :func:`~kornia_tpose.training.fitting.depth_ambiguity.texture_reprojection_error`
            (which needs ``face_uv``; each frame counts its error over the batch size,
            with the texture weight), since texture consistency rewards hiding. The
            optimiser's moments are then reset.
        depth_search_step: the step of the search (``0`` searches from the start).
        depth_search_rounds: passes over the limb bones.
        texture_start: the step from which the texture term counts (before it, the
            fit runs the other terms only, so that texture consistency starts from
            poses that already fit the keypoints); ``0`` counts it from the start.
        silhouette_points: the silhouette term (weight ``silhouette``) compares about
            this many of the posed vertices
            (:func:`~kornia_tpose.losses.silhouette.strided_vertex_ids`) with the person
            masks; all of them when 0.

    Raises:
        ValueError: naming ``FitConfig.<field>``, on a shared field outside what
            :func:`~kornia_tpose.training.loss_options.check_loss_options` accepts (a
            negative ``lr`` or ``discriminator_lr``, an unknown ``texture_penalty``, a
            negative ``texture_blur``, ``texture_start`` or ``silhouette_points``, an
            unknown term or a negative weight in ``weights``), on ``weights`` with
            ``smpl`` or ``vertices`` above 0, and on a ``steps``,
            ``visibility_every``, ``discriminator_warmup``, ``real_batch``,
            ``depth_search_step`` or ``depth_search_rounds`` that is not an integer
            >= 0 (a Python or numpy integer, kept as an ``int``; a bool refused).
        TypeError: naming ``FitConfig.<field>``, on ``weights`` that are neither a
            :class:`~kornia_tpose.losses.composite.LossWeights` nor a mapping (or a
            weight that is no number), and a ``photometric`` or ``depth_search`` that
            is not a bool.
    """

    steps: int = 150
    lr: float = 0.03
    weights: LossWeights = field(default_factory=partial(default_weights, "fitting"))
    texture_blur: float = 1.0
    texture_penalty: str = "l1"
    photometric: bool = False
    visibility_every: int = 5
    discriminator_lr: float = 1e-3
    discriminator_warmup: int = 50
    real_batch: int = 64
    depth_search: bool = False
    depth_search_step: int = 50
    depth_search_rounds: int = 2
    texture_start: int = 0
    silhouette_points: int = 2000

    def __post_init__(self) -> None:
        # the fields shared with TexturePoseConfig, as it checks them (weights given as a
        # mapping: the terms it names, the others 0)
        self.weights = check_loss_options(self, "FitConfig")
        if self.weights.smpl > 0 or self.weights.vertices > 0:
            raise ValueError("FitConfig.weights: the fitting has no SMPL-parameter or vertex "
                             "labels; expected smpl = vertices = 0, got "
                             f"{self.weights.smpl} and {self.weights.vertices}")
        for name in ("steps", "visibility_every", "discriminator_warmup", "real_batch",
                     "depth_search_step", "depth_search_rounds"):
            # a Python or numpy integer (as SyntheticConfig takes them), kept as an int
            setattr(self, name, check_nonnegative(getattr(self, name), f"FitConfig.{name}",
                                                  "an integer >= 0", integer=True))
        if not isinstance(self.depth_search, bool):
            raise TypeError(f"FitConfig.depth_search: expected a bool, got {self.depth_search!r}")


@dataclass
class FitResult:
    """What :func:`fit_frames` returns.

    Attributes:
        rot6d: ``(B, J, 6)`` fitted rotations (interleaved 6D, root first).
        betas: ``(B, K)`` fitted shapes.
        camera: ``(B, 3)`` fitted weak-perspective cameras ``(s, tx, ty)``.
        history: every logged term, one value per step (``"total"`` included; NaN on
            the steps where a term did not run, e.g. texture before
            ``FitConfig.texture_start``).
    """

    rot6d: torch.Tensor
    betas: torch.Tensor
    camera: torch.Tensor
    history: dict[str, list[float]]


def _yaw_rotation(yaw: torch.Tensor) -> torch.Tensor:
    zero = torch.zeros_like(yaw)
    flip = axis_angle_to_rotmat(torch.tensor([math.pi, 0.0, 0.0], dtype=yaw.dtype))
    return flip @ axis_angle_to_rotmat(torch.stack([zero, yaw, zero], -1))


def _fit_scale_translation(
    points: torch.Tensor, keypoints: torch.Tensor, confidence: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Closed-form ``s, t`` minimising ``sum c ||s p + t - x||^2``; returns s, t, cost."""
    w = confidence[..., None]
    keypoints = torch.where(w > 0, keypoints, 0.0)  # selected: missing ones may hold NaN
    total = w.sum(-2).clamp_min(1e-8)
    p_mean = (w * points).sum(-2) / total
    x_mean = (w * keypoints).sum(-2) / total
    p0, x0 = points - p_mean[..., None, :], keypoints - x_mean[..., None, :]
    scale = (w * p0 * x0).sum((-1, -2)) / (w * p0 * p0).sum((-1, -2)).clamp_min(1e-8)
    scale = scale.clamp_min(1e-3)
    trans = x_mean - scale[..., None] * p_mean
    residual = scale[..., None, None] * points + trans[..., None, :] - keypoints
    cost = (w * residual.square()).sum((-1, -2))
    return scale, trans, cost


def initial_parameters(
    body: BodyModel,
    keypoints: torch.Tensor,
    confidence: torch.Tensor,
    keypoint_joints: Sequence[int],
    mean_rotmats: torch.Tensor | None = None,
    yaw_hypotheses: int = 8,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Initial ``rot6d (B, J, 6)``, ``betas (B, K)``, ``camera (B, 3)`` from keypoints.

    The body pose is ``mean_rotmats`` (the rest pose when ``None``); the global
    orientation is the upright yaw, among ``yaw_hypotheses`` evenly spaced ones, whose
    projected joints fit the keypoints best after the closed-form scale and
    translation, which give the camera.

    Convention:
        Upright means ``R_x(pi) @ R_y(yaw)`` (conventions page: the body frame's y up
        maps to the camera's y down). Keypoints are normalised image coordinates.

    Args:
        body: the :class:`~kornia_tpose.body.protocol.BodyModel` (not checked here:
            :func:`fit_frames` checks it).
        keypoints: ``(B, K, 2)`` normalised 2D keypoints.
        confidence: ``(B, K)`` keypoint confidences (0 = missing; the keypoints
            there may be NaN).
        keypoint_joints: the body joint of each keypoint, ``K`` indices.
        mean_rotmats: ``(J, 3, 3)`` the body pose relative to the parents (the
            root's is replaced by each yaw), the rest pose when ``None``.
        yaw_hypotheses: the number of evenly spaced yaws tried.

    Returns:
        ``rot6d (B, J, 6)`` (interleaved), ``betas (B, K_b)`` (zeros) and
        ``camera (B, 3)`` ``(s, tx, ty)``, on the keypoints' device and dtype.

    Raises:
        ShapeError: when ``keypoints`` is not ``(B, K, 2)``, ``confidence`` not
            ``(B, K)`` or ``mean_rotmats`` not ``(J, 3, 3)`` for the body's ``J``.
        TypeError: when one of them is not a tensor.
        ValueError: naming ``keypoint_joints``, when it has not one index per
            keypoint; naming ``yaw_hypotheses``, when it is not an integer >= 1.
        ValueCheckError: on a negative or non-finite ``confidence``, non-finite
            ``keypoints`` where the confidence is > 0, or keypoints of positive
            confidence beyond the normalised bound (in pixels; value checks, see
            :mod:`kornia_tpose.core.check`).
    """
    dims = check_shape(keypoints, ["B", "K", 2], "keypoints")
    check_shape(confidence, ["B", "K"], "confidence", dims)
    check_range(confidence, "confidence", 0.0, None)  # value checks, as in fit_frames
    check_finite(keypoints, "keypoints", (confidence > 0)[..., None],
                 "where the confidence is > 0")
    check_normalized_keypoints(keypoints, confidence > 0)  # not pixels
    yaw_hypotheses = check_positive(yaw_hypotheses, "yaw_hypotheses", "an integer >= 1",
                                    integer=True)
    if len(keypoint_joints) != dims["K"]:
        raise ValueError(
            f"keypoint_joints: expected {dims['K']} joint indices (one per keypoint), "
            f"got {len(keypoint_joints)}"
        )
    batch, dtype, device = dims["B"], keypoints.dtype, keypoints.device
    joints_count = body.num_joints
    if mean_rotmats is None:
        mean_rotmats = torch.eye(3, dtype=dtype).repeat(joints_count, 1, 1)
    check_shape(mean_rotmats, [joints_count, 3, 3], "mean_rotmats")
    yaws = torch.arange(yaw_hypotheses, dtype=dtype) * (2 * math.pi / yaw_hypotheses)
    pose = mean_rotmats.to(dtype).cpu().expand(yaw_hypotheses, -1, -1, -1).clone()
    pose[:, 0] = _yaw_rotation(yaws)
    pose = pose.to(device)
    with torch.no_grad():
        joints = body(pose=pose, pose_type="rotmat").joints[:, list(keypoint_joints), :2]
        scale, trans, cost = _fit_scale_translation(
            joints[None], keypoints[:, None], confidence[:, None].to(dtype)
        )
    best = cost.argmin(1)
    rotmats = pose[best]
    index = torch.arange(batch, device=device)
    camera = torch.cat([scale[index, best, None], trans[index, best]], -1)
    betas = torch.zeros(batch, body.num_betas, dtype=dtype, device=device)
    return rotmat_to_rot6d(rotmats), betas, camera


def mean_real_pose(real: RealPoseSampler, generator: torch.Generator,
                   dtype: torch.dtype = torch.float32) -> torch.Tensor:
    """``(J, 3, 3)``: the identity root, then the chordal mean of 512 of ``real``'s poses.

    The body pose :func:`fit_frames` starts from when it is given ``real`` and no
    ``init``; it draws from ``generator`` exactly as :func:`fit_frames` does, so that::

        init = initial_parameters(body, kp, conf, joints, mean_real_pose(real, g))
        fit_frames(..., init=init, generator=g)

    is the same fit as ``fit_frames(..., generator=g)`` with a fresh ``g`` of the same
    seed (a fit that changes only what is supervised starts where the default one does).

    Args:
        real: the pool of real poses
            (:class:`~kornia_tpose.training.prior.real_poses.RealPoseSampler`).
        generator: the CPU generator the 512 poses are drawn with.
        dtype: the floating dtype of the result.

    Returns:
        ``(J, 3, 3)`` relative rotations on the CPU: the identity root, then the
        chordal mean of each of the pool's joints.
    """
    rotmats = real.sample(512, generator=generator, dtype=dtype, device="cpu").rotmats
    return torch.cat([torch.eye(3, dtype=dtype)[None], _mean_rotation(rotmats)])


def fit_frames(
    body: BodyModel,
    images: torch.Tensor,
    keypoints: torch.Tensor,
    confidence: torch.Tensor,
    group: torch.Tensor,
    keypoint_joints: Sequence[int],
    *,
    config: FitConfig | None = None,
    mapper: nn.Module | None = None,
    real: RealPoseSampler | None = None,
    target_joints: torch.Tensor | None = None,
    person_mask: torch.Tensor | None = None,
    init: tuple[torch.Tensor, torch.Tensor, torch.Tensor] | None = None,
    face_uv: torch.Tensor | None = None,
    extrinsics: torch.Tensor | None = None,
    generator: torch.Generator | None = None,
    progress: Callable[[int, dict[str, float]], None] | None = None,
) -> FitResult:
    """Fit per-frame body parameters to images and keypoints.

    Args:
        body: a :class:`~kornia_tpose.body.protocol.BodyModel` (SMPL, Anny or yours).
        images: ``(B, 3, H, W)`` images in ``[0, 1]`` (used by the texture term).
        keypoints: ``(B, K, 2)`` normalised 2D keypoints.
        confidence: ``(B, K)`` keypoint confidences (0 = missing).
        group: ``(B,)`` group ids (frames of a clip, views of an instant).
        keypoint_joints: index of the body joint of each keypoint.
        config: settings; :class:`FitConfig` defaults when ``None``.
        mapper: a :class:`~kornia_tpose.texture.TextureMapper` for the body's faces;
            required when the texture weight is positive.
        real: the pool of real poses (and shapes) of the adversarial prior; required
            when the adversarial weight is positive.
        target_joints: ``(B, J, 3)`` ground-truth joints for the 3D term.
        person_mask: optional ``(B, 1, H, W)`` (or ``(B, H, W)``) person masks:
            texels whose projection falls outside are not visible (paper §3.6), so
            the texture term cannot be lowered by sampling the background; the
            silhouette term's targets (required when its weight is positive).
        init: ``(rot6d, betas, camera)`` to start from; :func:`initial_parameters`
            (with the mean of ``real``'s poses as the body pose) when ``None``.
        face_uv: ``(F, 3, 2)`` the UV of each face corner of ``mapper``'s faces; the
            texture score of the depth search renders the group's texture with it.
        extrinsics: the calibrated views' world-to-camera transforms, ``(B, 4, 4)`` as
            :class:`~kornia_tpose.training.data.dataset.PoseSample` holds them, or their
            ``(B, 3, 3)`` rotations (the views of an instant share a group). Only the
            rotation is used: a weak-perspective fit has no depth to translate. With
            them the mesh term compares the **posed** meshes moved into the first
            view's frame (paper §3.4, Eq. 6); without them, the canonical
            (unposed-root) meshes.
        generator: random source of the discriminator's initialisation and real batches
            (the fit is deterministic given it).
        progress: called as ``progress(step, terms)`` after every step.

    Returns:
        The fitted parameters and the loss history.

    Raises:
        TypeError: on a ``body`` that lacks a member of the body-model protocol, images
            that are not a floating-point tensor, or a ``config`` whose ``weights``
            were replaced by something other than a
            :class:`~kornia_tpose.losses.composite.LossWeights` after its construction
            (which checks them).
        ValueError: naming the argument, on a ``mapper``, ``real``, ``target_joints``
            or ``person_mask`` missing while the weight of its term (texture,
            adversarial, 3D joints, silhouette) is positive, a ``face_uv`` missing for
            ``config.depth_search`` with a texture weight, and on ``config.weights``
            changed after construction to ``smpl`` or ``vertices`` above 0.
        ShapeError: on mismatched shapes, images laid out channels-last, ``extrinsics``
            neither ``(B, 4, 4)`` nor ``(B, 3, 3)``, or an empty batch (``B = 0``:
            there is nothing to fit).
        ValueCheckError: on negative or non-finite confidences, non-finite keypoints
            where the confidence is positive, keypoints of positive confidence in
            pixels, or ``(B, 4, 4)`` extrinsics whose last row is not ``(0, 0, 0, 1)``
            (value checks).
        FloatingPointError: when a step makes the parameters or the loss non-finite.
    """
    check_body_model(body)
    config = FitConfig() if config is None else config
    w = config.weights
    if not isinstance(w, LossWeights):
        raise TypeError(f"config.weights: expected a LossWeights, got {type(w).__name__}")
    if w.smpl > 0 or w.vertices > 0:
        raise ValueError("config.weights: the fitting has no SMPL-parameter or vertex labels; "
                         f"expected smpl = vertices = 0, got {w.smpl} and {w.vertices}")
    check_floating(images, "images")
    check_channels_first(images, "images")
    dims = check_shape(images, ["B", 3, "H", "W"], "images")
    if dims["B"] == 0:
        raise ShapeError(f"images: expected at least one frame to fit (B >= 1), got shape "
                         f"{tuple(images.shape)}")
    check_shape(keypoints, ["B", "K", 2], "keypoints", dims)
    check_shape(confidence, ["B", "K"], "confidence", dims)
    check_shape(group, ["B"], "group", dims)
    # Value checks (kornia_tpose.core.check): the keypoints that count must be finite.
    check_range(confidence, "confidence", 0.0, None)
    check_finite(keypoints, "keypoints", (confidence > 0)[..., None],
                 "where the confidence is > 0")
    check_normalized_keypoints(keypoints, confidence > 0)  # not pixels
    # A missing keypoint (confidence 0) may hold anything: read as 0 from here on.
    keypoints = torch.where((confidence > 0)[..., None], keypoints, 0.0)
    if extrinsics is not None:
        extrinsics = _extrinsics_rotation(extrinsics, images.dtype, dims)
    if w.texture > 0 and mapper is None:
        raise ValueError("mapper: required when config.weights.texture > 0, got None")
    if w.adversarial > 0 and real is None:
        raise ValueError("real: required when config.weights.adversarial > 0, got None")
    if w.joints3d > 0 and target_joints is None:
        raise ValueError("target_joints: required when config.weights.joints3d > 0, got None")
    if w.silhouette > 0 and person_mask is None:
        raise ValueError("person_mask: required when config.weights.silhouette > 0, got None")
    if person_mask is not None:
        check_tensor(person_mask, "person_mask")
        if person_mask.ndim == 3:  # (B, H, W), as PoseBatch.mask holds it
            check_shape(person_mask, ["B", "H", "W"], "person_mask", dims)
            person_mask = person_mask[:, None]
        check_shape(person_mask, ["B", 1, "H", "W"], "person_mask", dims)
    if config.depth_search and w.texture > 0 and face_uv is None:
        raise ValueError("face_uv: required by the depth search when config.weights.texture "
                         "> 0, got None")
    modules = _term_modules(config, "mean")
    criterion = TexturePoseLoss(w, modules=modules)
    # the steps before config.texture_start run without the texture term
    early = TexturePoseLoss(replace(w, texture=0.0), modules=modules)
    generator = torch.Generator().manual_seed(0) if generator is None else generator
    dtype = images.dtype
    if init is None:
        mean = None if real is None else mean_real_pose(real, generator, dtype)
        init = initial_parameters(body, keypoints, confidence, keypoint_joints, mean)
    rot6d = nn.Parameter(init[0].clone().to(dtype))
    betas = nn.Parameter(init[1].clone().to(dtype))
    camera = nn.Parameter(init[2].clone().to(dtype))
    optimiser = torch.optim.Adam([rot6d, betas, camera], lr=config.lr)
    disc = disc_opt = None
    # the shape's score only with real shapes to learn it from (see discriminator_scores)
    shape = real is None or real.has_betas
    if w.adversarial > 0:
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(int(torch.randint(2**31 - 1, (1,), generator=generator)))
            disc = PoseShapeDiscriminator(body.num_joints - 1, body.num_betas, pose_hidden=256)
        disc = disc.to(images.device, dtype)
        disc_opt = torch.optim.Adam(disc.parameters(), lr=config.discriminator_lr)
        with torch.no_grad():
            fake = body(pose=rot6d, betas=betas, pose_type="rot6d")
        for _ in range(config.discriminator_warmup):
            discriminator_step(disc, disc_opt, real, fake.rotmats[:, 1:], fake.betas,
                               generator, config.real_batch, shape=shape)
    blurred = blur_images(images, config.texture_blur) if w.texture > 0 else images
    silhouette = outline = None
    if w.silhouette > 0:
        silhouette = SilhouetteTarget.from_masks(person_mask)
        outline = strided_vertex_ids(int(body.faces.max()) + 1, config.silhouette_points,
                                     images.device)
    frames = _Frames(group, keypoints, confidence, list(keypoint_joints), target_joints,
                     extrinsics, silhouette, outline)
    history: dict[str, list[float]] = {}
    for step in range(config.steps):
        if config.depth_search and step == config.depth_search_step:
            objective = _SearchObjective(body, config, frames, disc, shape, mapper, blurred,
                                         person_mask, face_uv, betas.detach(), camera.detach())
            found = _depth_search(body, rot6d.detach(), objective, config.depth_search_rounds)
            with torch.no_grad():
                rot6d.copy_(found)
            optimiser = torch.optim.Adam([rot6d, betas, camera], lr=config.lr)
        # fitted parameters, not input (checked above): Adam may step a camera's scale
        # through 0, which the value checks of cameras refuse
        with value_checks(False):
            out = body(pose=rot6d, betas=betas, pose_type="rot6d")
            cam = WeakPerspectiveCamera.from_vector(camera)
            inputs = frames.inputs(out, cam, betas, disc, shape)
            texture_on = w.texture > 0 and step >= config.texture_start
            if texture_on:
                if (step - config.texture_start) % max(config.visibility_every, 1) == 0:
                    maps = mapper(blurred, out.vertices, cam, person_mask=person_mask)
                    texture, visibility = maps.texture, maps.visibility
                else:
                    texture = mapper.sample(blurred, out.vertices, cam)
                inputs.texture, inputs.visibility = texture, visibility
            result = criterion(inputs) if texture_on or w.texture == 0 else early(inputs)
        terms, total = result.terms, result.total
        optimiser.zero_grad(set_to_none=True)
        total.backward()
        optimiser.step()
        if disc is not None:
            discriminator_step(disc, disc_opt, real, out.rotmats[:, 1:], out.betas,
                               generator, config.real_batch, shape=shape)
        logged = {name: float(value.detach()) for name, value in terms.items()}
        logged["total"] = float(total.detach())
        for name in logged.keys() | history.keys():  # NaN: the term did not run that step
            history.setdefault(name, [math.nan] * step).append(logged.get(name, math.nan))
        with torch.no_grad():  # stop at the first non-finite step, naming the frames
            finite = torch.cat([rot6d.flatten(1), betas.flatten(1), camera.flatten(1)],
                               1).isfinite().all(1)
        bad_terms = [name for name, value in logged.items() if not math.isfinite(value)]
        if bad_terms or not bool(finite.all()):
            if bool(finite.all()):  # a non-finite loss alone: find the frames behind it
                with torch.no_grad():
                    residual = (cam.project(inputs.joints) - keypoints).square().sum(-1)
                    finite = (confidence * residual).sum(-1).isfinite()
                    finite &= out.vertices.flatten(1).isfinite().all(1)
                    if inputs.texture is not None:
                        finite &= inputs.texture.flatten(1).isfinite().all(1)
            frames = torch.nonzero(~finite).flatten().tolist()
            error = FloatingPointError(
                f"fit_frames: the fit went non-finite at step {step}: parameters of frames "
                f"{frames}, loss terms {bad_terms}")
            error.frames, error.step, error.terms = frames, step, bad_terms
            raise error
        if progress is not None:
            progress(step, logged)
    return FitResult(rot6d.detach(), betas.detach(), camera.detach(), history)


def _extrinsics_rotation(extrinsics: torch.Tensor, dtype: torch.dtype,
                         dims: dict[str, int]) -> torch.Tensor:
    """``fit_frames``' ``extrinsics``, ``(B, 4, 4)`` or ``(B, 3, 3)``, as ``(B, 3, 3)``."""
    check_tensor(extrinsics, "extrinsics")
    check_floating(extrinsics, "extrinsics", dtype)
    if extrinsics.dim() != 3 or tuple(extrinsics.shape[1:]) not in ((4, 4), (3, 3)):
        raise ShapeError(f"extrinsics: expected shape (B, 4, 4) (world-to-camera transforms) "
                         f"or (B, 3, 3) (their rotations), got {tuple(extrinsics.shape)}")
    if extrinsics.shape[1] == 4:
        if value_checks_enabled() and not extrinsics.is_meta:
            last = extrinsics[:, 3].detach()
            expected = torch.tensor([0.0, 0.0, 0.0, 1.0], dtype=last.dtype, device=last.device)
            if extrinsics.numel() and bool((last - expected).abs().amax() > 1e-6):
                frame = int((last - expected).abs().amax(-1).argmax())
                raise ValueCheckError(
                    "extrinsics: expected rigid 4 x 4 transforms, whose last row is "
                    f"(0, 0, 0, 1), got {last[frame].tolist()} (frame {frame})")
        extrinsics = extrinsics[:, :3, :3]
    check_shape(extrinsics, ["B", 3, 3], "extrinsics", dims)
    return extrinsics


def _term_modules(config: FitConfig, reduction: str) -> dict[str, nn.Module]:
    """The modules of the fit's terms: ``"mean"`` for the fit, ``"none"`` for the search.

    One place for both, so that the depth search scores the fit's own terms with the
    fit's options (the texture term has no per-frame form in the search: it is replaced
    by the texture reprojection error, see :class:`_SearchObjective`).
    """
    return {
        "keypoints": KeypointLoss(reduction=reduction),
        "adversarial": LSGANGeneratorLoss(reduction=reduction),
        "joints3d": Joints3dLoss(root=0, reduction=reduction),
        "mesh": MeshConsistencyLoss(reduction=reduction),
        "silhouette": SilhouetteLoss(reduction=reduction),
        "texture": TextureConsistencyLoss(penalty=config.texture_penalty,
                                          photometric=config.photometric),
    }


@dataclass
class _Frames:
    """What every :class:`LossInputs` of a fit shares, and how a body's output fills one.

    The fit's steps and the depth search build their inputs here, so that both compare
    the same things, filled by
    :func:`~kornia_tpose.training.loss_inputs.body_loss_inputs` as the training fills
    them (the posed meshes in the first view's frame with extrinsics, the canonical ones
    without).
    """

    group: torch.Tensor
    keypoints: torch.Tensor
    confidence: torch.Tensor
    keypoint_joints: list[int]
    target_joints: torch.Tensor | None
    extrinsics: torch.Tensor | None
    silhouette: SilhouetteTarget | None
    outline: torch.Tensor | None

    def inputs(self, out, camera: WeakPerspectiveCamera, betas: torch.Tensor,
               disc: PoseShapeDiscriminator | None, shape: bool) -> LossInputs:
        """The inputs of every term but the texture term for the body output ``out``."""
        inputs = body_loss_inputs(
            out, camera, group=self.group, betas=betas, extrinsics_rotation=self.extrinsics,
            keypoints=self.keypoints, keypoint_confidence=self.confidence,
            keypoint_joints=self.keypoint_joints, silhouette=self.silhouette,
            outline=self.outline)
        inputs.pred_joints3d, inputs.gt_joints3d = out.joints, self.target_joints
        if disc is not None:
            inputs.fake_scores = discriminator_scores(disc, out.rotmats[:, 1:], out.betas,
                                                      shape=shape)
        return inputs


#: The terms of one frame each, scored by the search through their ``"none"`` reduction.
_PER_FRAME_TERMS = ("keypoints", "adversarial", "joints3d", "silhouette")
#: The terms no flip changes (the betas and the cameras are held): a constant of the search.
_HELD_TERMS = ("shape", "betas_norm", "camera_scale")


class _SearchObjective:
    """The fit's own loss per frame, for the depth search (no gradients).

    ``(candidate, current) -> (B,)``. At ``candidate = current`` frame ``i``'s value is
    its share of the fit's loss (its weighted part of each per-frame term's mean, half
    of each pair it belongs to for the mesh term, an equal part of the terms that no
    flip changes), so the values sum to the loss of the fit's terms (all but texture).
    For another ``candidate``, frame ``i``'s value moves by the change of that loss when
    frame ``i`` alone is posed by ``candidate`` (the other frames as in ``current``): a
    flip lowers the score exactly when it lowers the fit's loss.

    The terms are those of the fit (:func:`_term_modules`, the same
    :class:`_Frames` inputs, the extrinsics included), through their ``"none"``
    reductions. The texture term is replaced by the texture reprojection error of
    :func:`~kornia_tpose.training.fitting.depth_ambiguity.texture_reprojection_error`
    (texture consistency rewards hiding), with the texture weight, each frame's share
    being its error over ``B`` (the fit's texture term is a mean as well).
    """

    def __init__(self, body, config, frames, disc, shape, mapper, images, person_mask, face_uv,
                 betas, camera):
        self.body, self.frames, self.disc, self.shape = body, frames, disc, shape
        self.w = w = config.weights
        self.mapper, self.images, self.face_uv = mapper, images, face_uv
        self.mask = person_mask
        if self.mask is None:
            self.mask = images.new_ones(images.shape[0], 1, *images.shape[-2:])
        self.betas = betas
        self.camera = WeakPerspectiveCamera.from_vector(camera)
        modules = _term_modules(config, "none")
        self.per_frame = TexturePoseLoss({name: getattr(w, name) for name in _PER_FRAME_TERMS},
                                         modules=modules)
        self.mesh = modules["mesh"]
        self.pairs = group_pairs(frames.group, self.mesh.pairs)
        self.share = self._shares(frames, images.shape[0], images.dtype)
        with value_checks(False):
            held = TexturePoseLoss({name: getattr(w, name) for name in _HELD_TERMS},
                                   modules=_term_modules(config, "mean"))
            self.held = held(LossInputs(group=frames.group, betas=betas,
                                        camera_scale=self.camera.scale)).total.detach()
        self.held = self.held / images.shape[0]
        self._cache: tuple[torch.Tensor, dict] | None = None

    @staticmethod
    def _shares(frames: _Frames, batch: int, dtype: torch.dtype) -> dict[str, torch.Tensor]:
        """Per term, the ``(B,)`` weights turning its ``"none"`` values into shares of its mean.

        The weighted means of the terms' documentation: the confidence totals of the
        keypoint and 3D joint terms, the images with a mask of the silhouette term, the
        plain mean of the adversarial term.
        """
        def normalised(weight: torch.Tensor) -> torch.Tensor:
            total = weight.sum()
            return weight / torch.where(total > 0, total, torch.ones_like(total))

        conf = frames.confidence.to(dtype)
        plain = conf.new_full((batch,), 1.0 / batch)
        shares = {"keypoints": normalised(conf.sum(-1)), "adversarial": plain,
                  "joints3d": plain}
        target = frames.target_joints
        if target is not None and target.shape[-1] == 4:  # the last column: the confidence
            shares["joints3d"] = normalised(target[..., 3].to(dtype).sum(-1))
        if frames.silhouette is not None:
            target = frames.silhouette
            counted = target.present & (target.boundary_weight.sum(1) > 0)
            shares["silhouette"] = normalised(counted.to(dtype))
        return shares

    def pose(self, rotmats: torch.Tensor):
        return self.body(pose=rotmats, betas=self.betas, pose_type="rotmat")

    def _inputs(self, out) -> LossInputs:
        return self.frames.inputs(out, self.camera, self.betas, self.disc, self.shape)

    def _meshes(self, inputs: LossInputs) -> torch.Tensor:
        """The meshes the mesh term compares: in the first view's frame with extrinsics."""
        if inputs.extrinsics_rotation is None:
            return inputs.mesh_vertices
        return meshes_in_first_view(inputs.mesh_vertices, inputs.group,
                                    inputs.extrinsics_rotation)

    def _pair_values(self, first: torch.Tensor, second: torch.Tensor) -> torch.Tensor:
        """``(P,)`` the mesh term of the fit's pairs ``(i, j)``: ``first[i]`` vs ``second[j]``."""
        i, j = self.pairs
        count = i.shape[0]
        stacked = torch.cat([first.index_select(0, i), second.index_select(0, j)])
        # pair k alone in group k: the pairs come back as (k, P + k), in the order of k
        ids = torch.arange(count, device=stacked.device).repeat(2)
        return self.mesh(stacked, ids)

    def _reference(self, current: torch.Tensor) -> dict:
        if self._cache is not None and self._cache[0] is current:
            return self._cache[1]
        out = self.pose(current)
        ref = {}
        if self.w.mesh > 0:
            ref["meshes"] = self._meshes(self._inputs(out))
            ref["pairs"] = self._pair_values(ref["meshes"], ref["meshes"])
        if self.w.texture > 0:
            maps = self.mapper(self.images, out.vertices, self.camera, person_mask=self.mask)
            ref["texture_sum"], ref["texture_weight"] = consensus_of_others(
                maps.texture, maps.visibility, self.frames.group)
        self._cache = (current, ref)
        return ref

    def __call__(self, candidate: torch.Tensor, current: torch.Tensor) -> torch.Tensor:
        # the parameters are fitted ones, as in the fit's steps (a camera's scale may
        # have been stepped through 0)
        with value_checks(False):
            return self._score(candidate, current)

    def _score(self, candidate: torch.Tensor, current: torch.Tensor) -> torch.Tensor:
        w, ref = self.w, self._reference(current)
        out = self.pose(candidate)
        inputs = self._inputs(out)
        score = self.held.expand(out.joints.shape[0]).clone()
        result = self.per_frame(inputs)
        for name, value in result.terms.items():
            score = score + result.weights[name] * self.share[name] * value
        i, j = self.pairs
        if w.mesh > 0 and i.numel():
            meshes, count = self._meshes(inputs), i.shape[0]
            # pairs (i, j): frame i from candidate, j from current, and the other way round
            moved_first = self._pair_values(meshes, ref["meshes"])
            moved_second = self._pair_values(ref["meshes"], meshes)
            mesh = torch.zeros_like(score).index_add_(0, i, moved_first)
            mesh.index_add_(0, j, moved_second)
            mesh.index_add_(0, i, -0.5 * ref["pairs"]).index_add_(0, j, -0.5 * ref["pairs"])
            score = score + w.mesh * mesh / count
        if w.texture > 0:
            score = score + w.texture * texture_reprojection_error(
                self.images, self.mask, out.vertices, self.camera, self.mapper.faces,
                self.face_uv, ref["texture_sum"], ref["texture_weight"]) / score.shape[0]
        return score


def _depth_search(body, rot6d, objective, rounds) -> torch.Tensor:
    rotmats = rot6d_to_rotmat(rot6d)
    parents = [int(p) for p in body.parents.tolist()]

    def joints(rotmats: torch.Tensor) -> torch.Tensor:
        return objective.pose(rotmats).joints

    found, _ = resolve_depth_ambiguities(objective, rotmats, joints, parents,
                                         rounds=rounds)
    return rotmat_to_rot6d(found)


def _mean_rotation(rotmats: torch.Tensor) -> torch.Tensor:
    """Chordal mean ``(J, 3, 3)`` of rotations ``(M, J, 3, 3)`` (SVD projection)."""
    u, _, vh = torch.linalg.svd(rotmats.mean(0))
    det = torch.linalg.det(u @ vh)
    fix = torch.ones_like(u[..., 0])
    fix[..., -1] = det
    return u @ torch.diag_embed(fix) @ vh
