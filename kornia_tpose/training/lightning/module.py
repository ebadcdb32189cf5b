"""A Lightning module that trains any pose regressor with the TexturePose losses.

Per batch of :class:`~kornia_tpose.training.data.dataset.PoseBatch` (built with the
group-aware sampler so that the frames of a clip or the views of an instant share
the batch): regressor forward, body model, weak-perspective camera, then the terms
whose inputs the batch has (paper §3.3-3.5): keypoints, texture / shape / mesh
consistency within groups, the adversarial prior with its own discriminator step
(as in HMR: two optimisers, manual optimisation), and the fully supervised terms on
the samples that carry 3D labels. Every term is logged; validation logs MPJPE and
PA-MPJPE (millimetres), the means over all the validation samples with 3D joints (every
process's under DDP, at the epoch's end).

Mesh consistency compares the canonical meshes (no global rotation) of a group;
when every sample of the batch carries its view's ``extrinsics`` (calibrated
multi-view data), it compares the posed meshes moved into the first view's frame
with the extrinsics' rotations instead (paper §3.4, Eq. 6).

Checkpoints hold neither the body model (with a real SMPL it is a licensed file) nor
anything else the constructor is given again when loading; they record the body's
identity (kind, sizes and a fingerprint of its values), so that loading refuses another
body, and hold the random state of every process, so that ``trainer.fit(...,
ckpt_path=...)`` goes on as the uninterrupted run would have (with a
:class:`~kornia_tpose.training.data.loader.ResumableDataLoader` for the data's position).
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping
from dataclasses import asdict, fields
from os import PathLike

import pytorch_lightning as pl
import torch
from pytorch_lightning.utilities import rank_zero_warn
from torch import nn

from kornia_tpose.body.protocol import BodyModel, body_identity, check_body_model
from kornia_tpose.core.check import (
    check_finite,
    check_range,
    value_checks,
)
from kornia_tpose.geometry.camera import WeakPerspectiveCamera
from kornia_tpose.losses.composite import LossOutput, TexturePoseLoss
from kornia_tpose.losses.mesh_consistency import MeshConsistencyLoss
from kornia_tpose.losses.shape_consistency import ShapeConsistencyLoss
from kornia_tpose.losses.silhouette import SilhouetteTarget, strided_vertex_ids
from kornia_tpose.losses.supervised import Joints3dLoss
from kornia_tpose.losses.texture_consistency import TextureConsistencyLoss
from kornia_tpose.metrics.mpjpe import mpjpe, pa_mpjpe, root_indices
from kornia_tpose.models.outputs import (
    OUTPUT_LAYOUTS,
    BodyParameters,
    RegressorOutputError,
    read_iterations,
    read_regressor_output,
)
from kornia_tpose.texture.blur import blur_images
from kornia_tpose.texture.mapper import TextureMapper
from kornia_tpose.texture.obj import UVLayout
from kornia_tpose.training.data.dataset import PoseBatch
from kornia_tpose.training.lightning.random_state import (
    gather_random_states,
    random_state,
    set_random_state,
)
from kornia_tpose.training.loss_inputs import body_loss_inputs
from kornia_tpose.training.prior.adversarial import (
    discriminator_scores,
    discriminator_step,
    iteration_samples,
)
from kornia_tpose.training.prior.real_poses import RealPoseSampler

__all__ = ["TexturePoseModule"]  # and TexturePoseConfig, from .config, as before

from kornia_tpose.training.lightning.checkpoint import (
    _BODY,
    _RANDOM_STATE,
    _check_body,
    _check_discriminator,
    _check_loading_arguments,
    _peek_checkpoint,
    _reopen_stopped_epoch,
)
from kornia_tpose.training.lightning.config import TexturePoseConfig, _merge_config
from kornia_tpose.training.lightning.validation import _ValidationErrors


def _check_batch_values(batch: PoseBatch) -> None:
    """The value checks of a batch's inputs (skipped when the value checks are off)."""
    check_finite(batch.images, "batch.images")
    if batch.keypoints is not None:
        counted = (batch.keypoint_confidence > 0)[..., None]
        check_finite(batch.keypoints, "batch.keypoints", where=counted,
                     what="where the confidence is positive")
        check_finite(batch.keypoint_confidence, "batch.keypoint_confidence")
        check_range(batch.keypoint_confidence, "batch.keypoint_confidence", low=0.0)


def _check_keypoint_range(joints, count: int) -> None:
    """``config.keypoint_joints`` against the ``count`` joints the body returned."""
    if joints is None:
        return
    bad = [int(j) for j in joints if not -count <= int(j) < count]
    if bad:
        raise ValueError(
            f"TexturePoseConfig.keypoint_joints: expected joint indices in [0, {count - 1}] "
            f"(or from -{count}, counted from the end; the body returns {count} joints), got "
            f"{sorted(set(bad))}")


def _kind(value: object) -> str:
    """``value``'s type, and the value itself when it is short, for error messages."""
    shown = repr(value)
    return f"{type(value).__name__} {shown}" if len(shown) <= 60 else type(value).__name__


def _check_mapper(mapper: object) -> None:
    """A clear error when ``mapper`` is neither ``None`` nor a :class:`TextureMapper`."""
    if mapper is None or isinstance(mapper, TextureMapper):
        return
    hint = ""
    if isinstance(mapper, UVLayout):
        hint = ("; a UVLayout (the second value load_body returns) is the UV map the mapper "
                "is built from: make_mapper(body, layout) "
                "(kornia_tpose.training.lightning.protocol) builds kornia-tpose train's")
    elif isinstance(mapper, (str, PathLike)):
        hint = "; for a UV map's .obj file, TextureMapper.from_obj(path, resolution)"
    raise TypeError(f"mapper: expected a TextureMapper (kornia_tpose.texture) or None, got "
                    f"{_kind(mapper)}{hint}")


class TexturePoseModule(pl.LightningModule):
    """Train ``regressor`` with the TexturePose losses.

    Args:
        regressor: the network trained, an ``nn.Module`` called with the batch fields
            of ``config.regressor_inputs`` (in order), whose output ``config.output``
            reads (pose, betas, camera).
        body: the :class:`~kornia_tpose.body.protocol.BodyModel` the estimates are
            posed with (not stored in checkpoints).
        mapper: a :class:`~kornia_tpose.texture.TextureMapper` for the body's faces;
            required when ``config.weights.texture > 0``.
            :func:`~kornia_tpose.training.lightning.protocol.make_mapper` builds one from
            the body and its UV layout (``kornia-tpose train``'s).
        discriminator: a :class:`~kornia_tpose.models.PoseShapeDiscriminator` (or
            another module scoring ``(rotmats, betas)``), or ``None`` for no
            adversarial prior.
        real_poses: the pool of real poses the discriminator learns from; required
            with a discriminator. A pool without shapes leaves the discriminator's shape
            score (its last column) out of the generator's term and of the
            discriminator's loss (with a warning), instead of teaching it that only the
            mean shape is real.
        config: loss weights and optimiser settings.

    Raises:
        TypeError: ``body`` lacks a member of the body-model protocol (see
            :func:`~kornia_tpose.body.protocol.check_body_model`); ``mapper`` is not a
            ``TextureMapper`` (a ``UVLayout``, a path, ...), ``discriminator`` or
            ``regressor`` is not a module, ``real_poses`` is not a ``RealPoseSampler``
            (a tensor pool, ...); ``config`` is of another type.
        ValueError: ``mapper`` is missing with a texture weight, ``real_poses`` with a
            discriminator; ``config`` names unknown fields, or (a dict) holds values
            :class:`~kornia_tpose.training.lightning.config.TexturePoseConfig`
            refuses (its ``pairs``, ``joints_root``, ``keypoint_joints``, ... included).

    Checkpoints leave the body out: load one with the body (and the regressor)
    again, ``TexturePoseModule.load_from_checkpoint(path, regressor=..., body=...)``
    with the training's other arguments (to go on training), or
    :meth:`load_for_inference` (the regressor's weights alone, to predict and validate).
    The random state a training step starts from is the one the previous step left
    (validation in between draws nothing from it); checkpoints save it per process
    and resuming restores it.
    """

    def __init__(
        self,
        regressor: nn.Module,
        body: BodyModel,
        *,
        mapper: nn.Module | None = None,
        discriminator: nn.Module | None = None,
        real_poses: RealPoseSampler | None = None,
        config: TexturePoseConfig | None = None,
        _inference_only: bool = False,
    ) -> None:
        super().__init__()
        check_body_model(body)
        if isinstance(config, dict):
            # load_from_checkpoint passes the saved hyperparameters: asdict(config)
            known = {f.name for f in fields(TexturePoseConfig)}
            unknown = sorted(set(config) - known)
            if unknown:
                raise ValueError(f"config: unknown TexturePoseConfig fields {unknown}; "
                                 f"known: {sorted(known)}")
            config = TexturePoseConfig(**config)
        elif config is not None and not isinstance(config, TexturePoseConfig):
            raise TypeError(f"config: expected a TexturePoseConfig, a dict of its fields or "
                            f"None, got {type(config).__name__}")
        self.config = TexturePoseConfig() if config is None else config
        self._inference_only = bool(_inference_only)  # load_for_inference: no training
        _check_mapper(mapper)
        if discriminator is not None and not isinstance(discriminator, nn.Module):
            raise TypeError(
                "discriminator: expected a discriminator module (an nn.Module scoring "
                "(rotmats, betas), e.g. PoseShapeDiscriminator(body.num_joints - 1, "
                f"body.num_betas)) or None, got {_kind(discriminator)}")
        if self.config.weights.texture > 0 and mapper is None and not self._inference_only:
            raise ValueError("mapper: required when config.weights.texture > 0, got None")
        if discriminator is not None and real_poses is None:
            raise ValueError("real_poses: required with a discriminator, got None")
        if real_poses is not None and not isinstance(real_poses, RealPoseSampler):
            hint = ("; a pool of poses (and betas) as tensors goes in RealPoseSampler(poses, "
                    "betas) (kornia_tpose.training.prior.real_poses)"
                    if isinstance(real_poses, (torch.Tensor, tuple, list)) else "")
            raise TypeError(f"real_poses: expected a RealPoseSampler or None, got "
                            f"{_kind(real_poses)}{hint}")
        if not isinstance(regressor, nn.Module):
            raise TypeError(f"regressor: expected an nn.Module (the network whose output "
                            f"config.output reads), got {_kind(regressor)}")
        self.regressor = regressor
        self.body = body
        self.mapper = mapper
        self.discriminator = discriminator
        self.real_poses = real_poses
        # the shape's score is trained and counted only with real shapes to learn from
        self._real_shapes = real_poses is None or bool(real_poses.has_betas)
        if discriminator is not None and not self._real_shapes and not self._inference_only:
            rank_zero_warn(
                "real_poses: the pool has no shapes (betas), so the discriminator's shape "
                "score is left out of the adversarial prior (the generator's term and the "
                "discriminator's loss); give the pool betas to train it", stacklevel=5)
        self.automatic_optimization = False
        self._generator = torch.Generator().manual_seed(0)
        self._step_random_state: dict | None = None  # as the last training step left it
        self._ended_fit: dict | None = None  # how the last fit ended, for a later checkpoint
        self._loaded_random_states: list | None = None  # from a checkpoint, until resumed
        self._resume_random_state = False
        self._rank_seeded = False  # on_train_start gives each process its own stream
        cfg = self.config
        self.criterion = TexturePoseLoss(
            cfg.weights,
            modules={
                "texture": TextureConsistencyLoss(
                    pairs=cfg.pairs, penalty=cfg.texture_penalty, photometric=cfg.photometric
                ),
                "shape": ShapeConsistencyLoss(pairs=cfg.pairs),
                "mesh": MeshConsistencyLoss(pairs=cfg.pairs),
                "joints3d": Joints3dLoss(root=cfg.joints_root),
            },
        )
        # the validation's sums (no parameters, no checkpoint entries), summed over the
        # processes at the epoch's end
        self.val_errors = _ValidationErrors()
        self.save_hyperparameters({"config": asdict(cfg)})

    def forward(self, *inputs: torch.Tensor):
        """Run the regressor on its inputs (``config.regressor_inputs``, in order).

        Args:
            *inputs: the regressor's inputs, as :meth:`predict` takes them from a batch.

        Returns:
            The regressor's output, as it returns it.
        """
        return self.regressor(*inputs)

    @property
    def regressor_updates(self) -> int:
        """The regressor's optimiser steps so far (training batches)."""
        return int(self.global_step) // (2 if self.discriminator is not None else 1)

    def trainer_steps(self, regressor_updates: int) -> int:
        """``Trainer(max_steps=...)`` for ``regressor_updates`` regressor updates.

        Under manual optimisation Lightning's ``global_step`` counts every
        optimiser's steps: with the discriminator's, two per training batch.

        Args:
            regressor_updates: the number of regressor updates (training batches).

        Returns:
            The ``max_steps`` to give the ``Trainer``.
        """
        return int(regressor_updates) * (2 if self.discriminator is not None else 1)

    def predict(self, batch: PoseBatch):
        """The regressor's output on ``batch`` (its ``config.regressor_inputs`` fields).

        Args:
            batch: a :class:`~kornia_tpose.training.data.dataset.PoseBatch`.

        Returns:
            The regressor's output, as it returns it.

        Raises:
            ValueError: naming ``batch``, when it lacks a field of
                ``config.regressor_inputs`` (``keypoints`` for a keypoint regressor on
                a batch without them, ...).
        """
        inputs = [getattr(batch, name) for name in self.config.regressor_inputs]
        missing = [n for n, x in zip(self.config.regressor_inputs, inputs) if x is None]
        if missing:
            raise ValueError(f"batch: the regressor needs {missing}, which this batch lacks")
        return self.regressor(*inputs)

    def body_parameters(self, pred: object) -> BodyParameters:
        """The pose, betas and camera in the regressor's output ``pred`` (``config.output``).

        Args:
            pred: the regressor's output (:meth:`predict`).

        Returns:
            The :class:`~kornia_tpose.models.BodyParameters` read from it.

        Raises:
            RegressorOutputError: ``pred`` does not hold what ``config.output`` says;
                the message says to declare the regressor's layout in
                ``TexturePoseConfig.output``.
        """
        layout = self.config.output
        try:
            return read_regressor_output(pred, layout, num_joints=int(self.body.num_joints))
        except RegressorOutputError as error:
            shipped = [name for name, make in OUTPUT_LAYOUTS.items() if make() == layout]
            current = repr(shipped[0]) if shipped else repr(layout)
            raise RegressorOutputError(
                f"{error}. TexturePoseModule reads the regressor's output with "
                f"TexturePoseConfig.output = {current}: declare the regressor's layout "
                "there, TexturePoseConfig(output=OutputLayout(pose=..., pose_type=..., "
                f"betas=..., camera=..., ...)) or one of {sorted(OUTPUT_LAYOUTS)}") from None

    def loss(self, batch: PoseBatch) -> tuple[LossOutput, object]:
        """The composite loss of ``batch`` (every applicable term) and the body output.

        Args:
            batch: a :class:`~kornia_tpose.training.data.dataset.PoseBatch`.

        Returns:
            The :class:`~kornia_tpose.losses.composite.LossOutput` and the body's output
            at the estimated parameters.

        Raises:
            ValueError: naming ``batch``, when it lacks a field of
                ``config.regressor_inputs``; naming
                ``TexturePoseConfig.keypoint_joints``, on an index out of range of the
                joints the body returns.
            RegressorOutputError: the regressor's output does not hold what
                ``config.output`` says (see :meth:`body_parameters`), or, with
                ``config.adversarial_iterations="all"``, keeps no IEF iterations.
            ValueCheckError: on non-finite ``batch.images``, non-finite
                ``batch.keypoints`` where the confidence is positive, or a non-finite or
                negative ``batch.keypoint_confidence`` (value checks, see
                :mod:`kornia_tpose.core.check`); the losses' own checks of the
                estimates run with the value checks off.
        """
        result, out, _ = self._losses(batch)
        return result, out

    def _losses(self, batch: PoseBatch):
        """:meth:`loss`, and the estimates the adversarial prior scored (or ``None``)."""
        _check_batch_values(batch)
        pred = self.predict(batch)
        # The losses then see predictions, not input: a predicted camera may have s <= 0
        # early in training (the keypoint term turns it back, as in HMR), which the
        # value checks of cameras refuse; the batch's own values were checked above.
        with value_checks(False):
            return self._loss(batch, pred)

    def _adversarial_estimates(self, pred, params: BodyParameters,
                               out) -> tuple[torch.Tensor, torch.Tensor]:
        """The rotations (non-root) and betas the adversarial prior scores.

        ``config.adversarial_iterations``: the final estimate's, or every iteration's
        stacked (``(T * B, J - 1, 3, 3)`` and ``(T * B, K)``, iteration by iteration).
        """
        if self.config.adversarial_iterations == "final":
            return out.rotmats[:, 1:], out.betas
        num_joints = int(self.body.num_joints)
        iterations = read_iterations(
            pred, params, num_joints, "TexturePoseConfig.adversarial_iterations='all' "
            "(use 'final' with a regressor that keeps no IEF iterations)")
        return iteration_samples(iterations, num_joints, params.betas.shape[1])

    def _loss(self, batch: PoseBatch, pred):
        cfg = self.config
        params = self.body_parameters(pred)
        out = self.body(**params.body_kwargs())
        _check_keypoint_range(cfg.keypoint_joints, int(out.joints.shape[1]))
        camera = WeakPerspectiveCamera.from_vector(params.camera_vector)
        rotation = None
        if batch.extrinsics is not None and bool(batch.has_extrinsics.all()):
            rotation = batch.extrinsics[:, :3, :3]  # calibrated views
        silhouette = outline = None
        if cfg.weights.silhouette > 0 and batch.mask is not None:
            outline = strided_vertex_ids(out.vertices.shape[1], cfg.silhouette_points,
                                         out.vertices.device)
            silhouette = SilhouetteTarget.from_masks(batch.mask[:, None], present=batch.has_mask)
        inputs = body_loss_inputs(
            out, camera, group=batch.group, betas=params.betas, extrinsics_rotation=rotation,
            keypoints=batch.keypoints, keypoint_confidence=batch.keypoint_confidence,
            keypoint_joints=cfg.keypoint_joints, silhouette=silhouette, outline=outline)
        if cfg.weights.texture > 0 and self.regressor_updates >= cfg.texture_start:
            images = blur_images(batch.images, cfg.texture_blur)
            maps = self.mapper(images, out.vertices, camera, person_mask=batch.mask,
                               person_mask_present=batch.has_mask)
            inputs.texture, inputs.visibility = maps.texture, maps.visibility
        fakes = None
        if self.discriminator is not None:
            fakes = self._adversarial_estimates(pred, params, out)
            inputs.fake_scores = discriminator_scores(self.discriminator, *fakes,
                                                      shape=self._real_shapes)
        if batch.pose is not None and batch.betas is not None:
            inputs.pred_rotmats, inputs.gt_rotmats = out.rotmats, batch.pose
            inputs.gt_betas = batch.betas
            inputs.smpl_mask = batch.has_pose & batch.has_betas
        if batch.joints3d is not None:
            inputs.pred_joints3d, inputs.gt_joints3d = out.joints, batch.joints3d
            inputs.joints3d_mask = batch.has_joints3d
        if batch.vertices is not None:
            inputs.pred_vertices, inputs.gt_vertices = out.vertices, batch.vertices
            inputs.vertices_mask = batch.has_vertices
        return self.criterion(inputs), out, fakes

    def training_step(self, batch: PoseBatch, batch_idx: int) -> torch.Tensor:
        """One generator step (and one discriminator step when there is one).

        Args:
            batch: a :class:`~kornia_tpose.training.data.dataset.PoseBatch`.
            batch_idx: its index in the epoch (Lightning's; not used).

        Returns:
            The total loss, detached.

        Raises:
            ValueError: naming ``batch``, when no loss term applies to it (no
                keypoints, no 3D labels and every consistency weight 0), or as
                :meth:`loss`.
            RegressorOutputError: as :meth:`loss`.
            ValueCheckError: as :meth:`loss`.
            ShapeError: naming ``real``, when the real-pose pool does not fit the
                discriminator (see
                :func:`~kornia_tpose.training.prior.adversarial.discriminator_step`).
        """
        optimisers = self.optimizers()
        opt_g = optimisers[0] if isinstance(optimisers, list) else optimisers
        result, _, fakes = self._losses(batch)
        if not result.terms:
            raise ValueError(
                "batch: no loss term applies (no keypoints, no 3D labels and every "
                "consistency weight 0); check the dataset and the config"
            )
        opt_g.zero_grad()
        self.manual_backward(result.total)
        opt_g.step()
        size = len(batch)
        for name, value in result.terms.items():
            self.log(f"train/{name}", value.detach(), batch_size=size)
        self.log("train/total", result.total.detach(), prog_bar=True, batch_size=size)
        if self.discriminator is not None:
            opt_d = optimisers[1]
            # as many real samples as estimates: T * B with adversarial_iterations="all"
            d_loss = discriminator_step(
                self.discriminator, opt_d, self.real_poses, *fakes, self._generator,
                shape=self._real_shapes,
            )
            self.log("train/discriminator", d_loss, batch_size=size)
        self._step_random_state = random_state({"module": self._generator})
        return result.total.detach()

    def validation_step(self, batch: PoseBatch, batch_idx: int) -> None:
        """Add the MPJPE and PA-MPJPE (mm) of the samples with 3D joints to the epoch's.

        ``val/mpjpe`` and ``val/pa_mpjpe`` are logged at the epoch's end
        (:meth:`on_validation_epoch_end`): the means over all the validation samples
        scored, those of every process under DDP. Each sample is scored on its own
        joints: with ``(J, 4)`` joints (SPIN's ``S``, the confidence last) on those
        with a positive confidence, so that the scores are the mean over the samples
        of each one's error and do not depend on how the validation set is cut into
        batches nor shared among processes. A sample with no joint of positive
        confidence is not scored; one whose root joint (``config.joints_root``) has
        confidence 0 is an error (MPJPE centres on it).

        Args:
            batch: a :class:`~kornia_tpose.training.data.dataset.PoseBatch`; one
                without ``joints3d`` adds nothing.
            batch_idx: its index in the epoch (Lightning's; not used).

        Raises:
            ValueError: naming ``batch.joints3d``, when it has another number of joints
                than the body, or a scored sample has confidence 0 at a root joint;
                naming ``batch``, when it lacks a field of ``config.regressor_inputs``.
            RegressorOutputError: as :meth:`body_parameters`.
        """
        if batch.joints3d is None or not bool(batch.has_joints3d.any()):
            return
        out = self.body(**self.body_parameters(self.predict(batch)).body_kwargs())
        keep = batch.has_joints3d
        gt = batch.joints3d[keep]
        joints = out.joints[keep]
        if joints.shape[1] != gt.shape[1]:
            raise ValueError(
                f"batch.joints3d: expected the body's {joints.shape[1]} joints, "
                f"got {gt.shape[1]}"
            )
        root = self.config.joints_root
        if gt.shape[-1] == 4:  # per-joint confidences: each sample on its own joints
            valid = gt[..., 3] > 0
            gt = gt[..., :3]
            scored = valid.any(1)
            roots = root_indices(root) or []
            lacking = scored & ~valid[:, roots].all(1) if roots else torch.zeros_like(scored)
            if bool(lacking.any()):
                samples = torch.nonzero(keep).flatten()[lacking].tolist()
                raise ValueError(
                    f"batch.joints3d: samples {samples[:5]} of the batch have confidence 0 "
                    f"at the root joint(s) {root} (config.joints_root), which MPJPE centres "
                    "on; give such samples no joints3d, or all-zero confidences")
            valid, gt, joints = valid[scored], gt[scored], joints[scored]
            if len(gt) == 0:
                return
            # the metrics score each sample on its joints of positive confidence
            errors = mpjpe(joints, gt, root=root, confidence=valid, reduction="none")
            aligned = pa_mpjpe(joints, gt, confidence=valid, reduction="none")
        else:
            errors = mpjpe(joints, gt, root=root, reduction="none")
            aligned = pa_mpjpe(joints, gt, reduction="none")
        self.val_errors.to(errors.device).update(errors, aligned)

    def on_validation_epoch_start(self) -> None:
        """Start the validation's sums afresh."""
        self.val_errors.reset()

    def on_validation_epoch_end(self) -> None:
        """Log ``val/mpjpe`` and ``val/pa_mpjpe``: the means over every process's samples.

        Every process takes part in the one sum of the errors and counts, whatever its
        share of the validation set held (under DDP with a split validation set, a
        process may have no sample with 3D joints), so all of them log the same values,
        or none does when no process scored a sample.
        """
        scores = self.val_errors.scores()
        self.val_errors.reset()
        for name, value in scores.items():
            # the same value on every process already: "max" keeps it exactly as it is
            # (Lightning reduces epoch-level values over the processes)
            self.log(f"val/{name}", value.float(), sync_dist=True, reduce_fx="max")

    @classmethod
    def load_from_checkpoint(cls, checkpoint_path, map_location=None, hparams_file=None,
                             strict=None, **kwargs):
        """Load a checkpoint to go on training; the regressor and the body must be given again.

        Checkpoints hold the regressor's (and discriminator's) weights but not the
        modules themselves, nor the body model, which is never stored: pass
        ``regressor=`` (the architecture, its weights come from the checkpoint),
        ``body=`` (the model trained with) and the other constructor arguments the
        training had: ``mapper`` when the saved config has a texture weight,
        ``discriminator`` and ``real_poses`` when the checkpoint holds a discriminator
        (``kornia-tpose train``'s default, ``--adversarial-weight 0.01``). To predict
        or validate only, :meth:`load_for_inference` needs neither.

        ``config`` is the saved configuration unless given: a dict is merged into the
        saved one, field by field (``weights`` and ``output`` term by term), e.g.
        ``config={"weights": {"texture": 0.0}}`` switches the texture term off and
        keeps the rest; a
        :class:`~kornia_tpose.training.lightning.config.TexturePoseConfig` replaces it
        whole.

        ``body`` must be the body the checkpoint was trained with: the checkpoint records
        its kind, numbers of vertices, joints and betas and a fingerprint of its values
        (template, shape directions, faces, tree), and another body is refused even when
        the regressor's shapes would fit it (another gender of SMPL, the synthetic body
        for a real one). A float64 copy of the training's body is the same body. A
        checkpoint written before this was recorded loads with any body, with a warning
        that it cannot be checked.

        Args:
            checkpoint_path: the checkpoint (a local path, a file object or a URL, as
                Lightning reads it).
            map_location: where the tensors are loaded (as ``torch.load``'s).
            hparams_file: an optional ``.yaml`` of hyperparameters that replaces the
                saved ones (Lightning's).
            strict: whether the weights must match the module's exactly (Lightning's);
                ``False`` also lets a discriminator be missing or extra.
            **kwargs: the constructor's arguments: ``regressor=`` and ``body=``
                (required), and ``mapper``, ``discriminator``, ``real_poses`` and
                ``config`` as the training had them.

        Returns:
            The :class:`TexturePoseModule`, its weights those of the checkpoint.

        Raises:
            TypeError: ``regressor`` or ``body`` is missing; ``mapper`` is missing while
                the config has a texture weight; ``discriminator`` is missing while the
                checkpoint holds one (unless ``strict=False``).
            ValueError: ``discriminator`` is given but the checkpoint holds none (unless
                ``strict=False``); ``config`` names unknown fields; ``body`` is not the
                one the checkpoint was trained with; a local ``checkpoint_path`` is a
                folder, cannot be read as a checkpoint (a text file, a truncated one) or
                holds no Lightning checkpoint (weights and step count), see
                :func:`~kornia_tpose.training.lightning.checkpoint.read_checkpoint`.
            FileNotFoundError: a local ``checkpoint_path`` does not exist.
        """
        missing = [name for name in ("regressor", "body") if kwargs.get(name) is None]
        if missing:
            raise TypeError(
                f"TexturePoseModule.load_from_checkpoint: {' and '.join(missing)} required; "
                "checkpoints do not store the body model (a licensed SMPL file must not end "
                "up in every checkpoint) nor the regressor's architecture: pass them again, "
                "e.g. load_from_checkpoint(path, regressor=PoseRegressor(...), body=SMPL(...))")
        saved = _peek_checkpoint(checkpoint_path, lenient=True)
        if saved is not None:
            hparams = saved.get("hyper_parameters") or {}
            if hparams_file is not None:
                from pytorch_lightning.core.saving import load_hparams_from_yaml

                if str(hparams_file).endswith((".yaml", ".yml")):
                    hparams = load_hparams_from_yaml(hparams_file) or {}
            saved_config = hparams.get("config") if isinstance(hparams, Mapping) else None
            if isinstance(kwargs.get("config"), Mapping) and isinstance(saved_config, Mapping):
                kwargs["config"] = _merge_config(saved_config, kwargs["config"])
            effective = kwargs.get("config", saved_config)
            _check_loading_arguments(effective, saved.get("state_dict") or {}, kwargs, strict)
        return super().load_from_checkpoint(checkpoint_path, map_location=map_location,
                                            hparams_file=hparams_file, strict=strict, **kwargs)

    @classmethod
    def load_for_inference(cls, checkpoint_path, *, regressor: nn.Module, body: BodyModel,
                           map_location=None) -> TexturePoseModule:
        """The trained regressor of a checkpoint, in a module to predict and validate with.

        Only the regressor's weights are loaded (into ``regressor``, which must be the
        training's architecture: for ``kornia-tpose train``,
        ``kornia_tpose.training.lightning.protocol.make_regressor(kind, body)[0]`` with
        the ``--regressor`` kind, ``"keypoints"`` by default); the configuration is the
        saved one, so :meth:`predict`, :meth:`body_parameters` and ``trainer.validate``
        read the regressor's output as in training. No mapper, discriminator nor real
        poses are needed, and the module cannot be trained (``trainer.fit`` raises; use
        :meth:`load_from_checkpoint` with them to go on training). Returned in eval mode.

        ``body`` must be the one the checkpoint was trained with (as in
        :meth:`load_from_checkpoint`).

        Args:
            checkpoint_path: a local checkpoint file or a file object.
            regressor: the training's architecture; its weights are loaded in place.
            body: the body the checkpoint was trained with.
            map_location: where the tensors are loaded (as ``torch.load``'s).

        Returns:
            The module, in eval mode, that cannot be trained.

        Raises:
            FileNotFoundError: no such checkpoint.
            ValueError: the file cannot be read as a checkpoint or is no checkpoint of this
                module (no weights and step count, no regressor weights), a remote path,
                ``body`` is not the training's, or ``regressor``'s parameters do not match
                the saved ones.
        """
        saved = _peek_checkpoint(checkpoint_path, map_location=map_location)
        if saved is None:
            raise ValueError(f"checkpoint_path: expected a local checkpoint file or a file "
                             f"object, got {checkpoint_path}")
        weights = saved.get("state_dict") or {}
        own = {k[len("regressor."):]: v for k, v in weights.items() if k.startswith("regressor.")}
        if not own:
            raise ValueError(f"checkpoint_path: {checkpoint_path} holds no regressor weights "
                             "(regressor.*): not a TexturePoseModule checkpoint")
        hparams = saved.get("hyper_parameters") or {}
        config = hparams.get("config") if isinstance(hparams, Mapping) else None
        module = cls(regressor, body, config=config, _inference_only=True)
        _check_body(saved, body)
        try:
            regressor.load_state_dict(own, strict=True)
        except RuntimeError as error:
            raise ValueError(
                "regressor: its parameters do not match the checkpoint's regressor; build "
                "the architecture the training used (kornia-tpose train: make_regressor(kind, "
                "body) from kornia_tpose.training.lightning.protocol, with its --regressor "
                f"kind). {str(error).splitlines()[0]} ...") from None
        return module.eval()

    def setup(self, stage: str) -> None:
        """Refuse to train a module loaded for inference.

        Args:
            stage: Lightning's stage (``"fit"``, ``"validate"``, ...).

        Raises:
            RuntimeError: with ``stage="fit"``, on a module of
                :meth:`load_for_inference` (the message says how to load one to train).
        """
        if stage == "fit" and self._inference_only:
            raise RuntimeError(
                "TexturePoseModule: loaded with load_for_inference (the regressor alone, no "
                "mapper nor discriminator), it cannot be trained; load the checkpoint with "
                "load_from_checkpoint(path, regressor=..., body=..., mapper=..., "
                "discriminator=..., real_poses=...) to go on training")

    def on_save_checkpoint(self, checkpoint: dict) -> None:
        """Drop the body's tensors; record its identity; save every process's random state.

        The body's identity (its kind, sizes and a fingerprint of its template, shape
        directions, faces and tree) is what loading checks the body given against. Saving
        the random states is a collective under DDP.

        A checkpoint saved once ``fit`` stopped within an epoch (``max_steps``), e.g.
        ``trainer.save_checkpoint(...)`` after ``fit`` returned, gets the loop counters
        of that epoch's last trained batch, so that resuming from it trains the rest of
        the epoch as the uninterrupted run does (Lightning would count the epoch as done
        and skip its remaining batches).

        Args:
            checkpoint: Lightning's checkpoint dict, changed in place.
        """
        weights = checkpoint["state_dict"]
        for key in [k for k in weights if k.startswith("body.")]:
            del weights[key]
        checkpoint[_BODY] = body_identity(self.body)
        ended = self._ended_fit
        if ended is not None and checkpoint.get("global_step") != ended["global_step"]:
            ended = None  # trained since (e.g. another fit): not that fit's end
        own = (self._step_random_state or (ended or {}).get("random_state")
               or random_state({"module": self._generator}))
        checkpoint[_RANDOM_STATE] = gather_random_states(own)
        trainer = getattr(self, "_trainer", None)
        if trainer is None:
            return
        batches_per_epoch = trainer.num_training_batches
        loop = checkpoint.get("loops", {}).get("fit_loop")
        if ended is not None and ended["loaders"] and isinstance(loop, dict) \
                and isinstance(loop.get("state_dict"), dict) \
                and "combined_loader" not in loop["state_dict"]:
            # trainer.validate(...) after fit detaches the training loader: Lightning's
            # checkpoint would then hold no position and a resumed run would start the
            # epoch again from its first batch
            loop["state_dict"]["combined_loader"] = ended["loaders"]
            batches_per_epoch = ended["batches_per_epoch"]
        _reopen_stopped_epoch(checkpoint, batches_per_epoch)

    def on_load_checkpoint(self, checkpoint: dict) -> None:
        """Check the body given against the checkpoint's; take its tensors; keep the random states.

        Args:
            checkpoint: Lightning's checkpoint dict, changed in place.

        Raises:
            ValueError: the module's body is not the one the checkpoint was trained with
                (a checkpoint of an earlier version, which records none, is not checked:
                a warning says so); naming ``discriminator``, when resuming
                (``trainer.fit(..., ckpt_path=...)``, strict loading) a module with a
                discriminator from a checkpoint that holds none.
            TypeError: naming ``discriminator``, when resuming (strict loading) a
                module without a discriminator from a checkpoint that holds one.
        """
        _check_body(checkpoint, self.body)
        weights = checkpoint["state_dict"]
        if getattr(self, "_trainer", None) is not None and getattr(self, "strict_loading", True):
            # trainer.fit(..., ckpt_path=...): the same discriminator check as loading
            _check_discriminator(weights, self.discriminator is not None,
                                 "the module resumed has none" if self.discriminator is None
                                 else "the module resumed")
        for key in [k for k in weights if k.startswith("body.")]:
            del weights[key]  # a checkpoint from before the body was left out
        weights.update({f"body.{k}": v for k, v in self.body.state_dict().items()})
        self._loaded_random_states = checkpoint.get(_RANDOM_STATE)

    def on_train_start(self) -> None:
        """Give each process its own random stream; when resuming, its saved state.

        The module's generator draws the real poses of the adversarial prior. Every
        process of a data-parallel run builds the module with the same seed, so without
        this each would draw the same real batches (the prior would see ``1 /
        world_size`` of the real poses it should): process ``r`` continues from seed
        ``r`` instead (process 0, and a single-process run, keep seed 0). When resuming
        (``fit(..., ckpt_path=...)``) each process takes the state it saved.
        """
        states, self._loaded_random_states = self._loaded_random_states, None
        self._ended_fit = None
        if not self._rank_seeded:
            self._rank_seeded = True
            if self.global_rank > 0:
                self._generator.manual_seed(self._generator.initial_seed() + self.global_rank)
        if states is None or self.trainer.ckpt_path is None:
            return
        if len(states) != self.trainer.world_size:
            warnings.warn(
                f"the checkpoint holds the random states of {len(states)} processes, this run "
                f"has {self.trainer.world_size}: the random state is not restored, so the run "
                "does not repeat the interrupted one", stacklevel=2)
            return
        self._step_random_state = states[self.global_rank]
        self._resume_random_state = True  # restored right before the first step

    def on_train_batch_start(self, batch, batch_idx: int) -> None:
        """The first step after resuming starts from the saved random state.

        Args:
            batch: the batch (Lightning's; not used).
            batch_idx: its index (Lightning's; not used).

        Raises:
            ValueError: naming ``state``, when the random state the checkpoint saved
                for this process is not a
                :func:`~kornia_tpose.training.lightning.random_state.random_state` (a
                damaged checkpoint).
        """
        # after Lightning's restart work, which draws from torch's generator (it starts
        # the iterator of the validation it skips)
        if self._resume_random_state:
            self._resume_random_state = False
            set_random_state(self._step_random_state, {"module": self._generator})

    def on_train_epoch_start(self) -> None:
        """Give the training batch samplers the epoch (``set_epoch``), for their shuffle.

        Lightning calls ``set_epoch`` on a data loader's sampler but not on its batch
        sampler, such as :class:`~kornia_tpose.training.data.sampler.GroupBatchSampler`.
        """
        loaders = self.trainer.train_dataloader
        if isinstance(loaders, dict):
            loaders = list(loaders.values())
        for loader in loaders if isinstance(loaders, (list, tuple)) else [loaders]:
            batch_sampler = getattr(loader, "batch_sampler", None)
            if callable(getattr(batch_sampler, "set_epoch", None)):
                batch_sampler.set_epoch(self.current_epoch)

    def on_validation_end(self) -> None:
        """Within training, give the next training step the state the last one left.

        Raises:
            ValueError: naming ``state``, when that state (restored from a checkpoint)
                is not a :func:`~kornia_tpose.training.lightning.random_state.random_state`.
        """
        if self.trainer.training or self.trainer.state.fn != "fit":
            return
        if self._step_random_state is not None:
            set_random_state(self._step_random_state, {"module": self._generator})

    def on_train_end(self) -> None:
        """Forget the training steps' random state (a checkpoint saved after ``fit`` keeps it).

        A checkpoint saved after ``fit`` returned (``trainer.save_checkpoint``) gets the
        random state and the training loaders' positions as the last step left them,
        even after a ``trainer.validate`` in between.
        """
        loaders = self.trainer.train_dataloader
        if isinstance(loaders, Mapping):
            loaders = None  # Lightning's order of several named loaders: not guessed here
        elif not isinstance(loaders, (list, tuple)):
            loaders = [] if loaders is None else [loaders]
        states = [dl.state_dict() for dl in loaders or []
                  if callable(getattr(dl, "state_dict", None))
                  and callable(getattr(dl, "load_state_dict", None))]
        self._ended_fit = {"global_step": int(self.trainer.global_step),
                           "random_state": self._step_random_state,
                           "loaders": states if loaders and len(states) == len(loaders) else [],
                           "batches_per_epoch": self.trainer.num_training_batches}
        self._step_random_state = None

    def configure_optimizers(self):
        """Adam for the regressor, and a second Adam for the discriminator."""
        opt_g = torch.optim.Adam(self.regressor.parameters(), lr=self.config.lr)
        if self.discriminator is None:
            return opt_g
        opt_d = torch.optim.Adam(self.discriminator.parameters(),
                                 lr=self.config.discriminator_lr)
        return [opt_g, opt_d]
