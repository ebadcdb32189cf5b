"""The settings of :class:`~kornia_tpose.training.lightning.module.TexturePoseModule`.

:class:`TexturePoseConfig` holds the loss weights, the texture term's options, the
optimisers' learning rates and where the regressor's output holds the pose; the module
saves it in its checkpoints' hyper-parameters, and loading merges a dict given for it
into the saved one, field by field.
"""

from __future__ import annotations

import operator
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field, fields
from typing import Literal

import numpy as np

from kornia_tpose.body.joints import SMPL_ROOT
from kornia_tpose.core.check import check_choice
from kornia_tpose.losses.composite import LossWeights
from kornia_tpose.losses.pairs import PAIR_MODES
from kornia_tpose.metrics.mpjpe import root_indices
from kornia_tpose.models.outputs import OUTPUT_LAYOUTS, OutputLayout
from kornia_tpose.training.data.dataset import PoseBatch
from kornia_tpose.training.loss_options import check_loss_options, default_weights

__all__ = ["TexturePoseConfig"]


def _default_weights() -> LossWeights:
    return default_weights("training")


@dataclass
class TexturePoseConfig:
    """The settings of :class:`~kornia_tpose.training.lightning.module.TexturePoseModule`.

    Loss weights, the texture term's options and the optimisers'. A weight of 0
    switches its term off; a term whose labels the batch lacks is skipped (and not
    logged) whatever its weight.

    Attributes:
        weights: the :class:`~kornia_tpose.losses.composite.LossWeights` of the terms
            (the library's one weights type, shared with the fitting); by default
            keypoints 1, texture 1, shape 0.1, adversarial 0.01, SMPL parameters 1
            and 3D joints 1. ``"mesh"`` (multi-view groups), ``"vertices"``,
            ``"betas_norm"``, ``"camera_scale"`` (SPIN's term keeping ``s > 0``) and
            ``"silhouette"`` (batches with person masks) are off. See "Loss weights and
            their scale" in the training docs for where these come from. A mapping
            means what it means to
            :class:`~kornia_tpose.losses.composite.TexturePoseLoss`: the terms it names,
            every other term 0 (``{"texture": 1.0}`` is the texture term alone;
            :func:`~kornia_tpose.training.loss_options.check_loss_options`).
        lr: Adam learning rate of the regressor.
        discriminator_lr: Adam learning rate of the discriminator.
        adversarial_iterations: which of the regressor's estimates the adversarial prior
            scores. ``"final"`` (the default; the docs' recorded figures were measured
            with it): the last iteration's alone, ``B`` fakes against ``B`` real
            samples. ``"all"``: every refinement iteration's, as HMR: the generator's
            term is the mean over the ``T * B`` estimates of the ``T`` iterations and
            the discriminator step takes them all against ``T * B`` real samples.
            ``"all"`` needs a regressor whose output keeps its iterations (the
            ``iterations`` of :class:`~kornia_tpose.models.RegressorOutput`, the flat
            parameter vectors of an :class:`~kornia_tpose.models.IEFHead`, as
            :class:`~kornia_tpose.models.PoseRegressor` and
            :class:`~kornia_tpose.models.KeypointRegressor` return), their 6D
            rotations in ``output``'s ``rot6d_layout``: an output without them is a
            :class:`~kornia_tpose.models.RegressorOutputError` at the first step. No
            effect without a discriminator.
        texture_penalty: ``"l1"`` (the default; the paper writes an unspecified norm),
            ``"l2"`` or ``"charbonnier"``.
        texture_blur: Gaussian blur (sigma, pixels) of the images the texture term
            samples (:func:`~kornia_tpose.texture.blur.blur_images`), as
            :class:`~kornia_tpose.training.fitting.fit.FitConfig`'s; 0 (the
            default; the paper blurs nothing) samples the images as they are.
        texture_start: the regressor update from which the texture term counts
            (before it the other terms train alone), as
            :class:`~kornia_tpose.training.fitting.fit.FitConfig`'s; 0
            counts it from the start.
        photometric: per-pair gain and bias in the texture term (illumination).
        pairs: ``"all"`` pairs of a group or ``"consecutive"`` ones.
        keypoint_joints: body joint of each keypoint; ``None`` when the keypoints are
            the body's joints in order.
        joints_root: root joint(s) the 3D joint loss and MPJPE centre on, indices
            into the body's joints: by default ``0``, the pelvis of the SMPL-24 order
            (:data:`~kornia_tpose.body.joints.SMPL_ROOT`).
        regressor_inputs: the :class:`~kornia_tpose.training.data.dataset.PoseBatch` fields
            passed, in order, to the regressor: ``("images",)`` for an image
            regressor (HMR, :class:`~kornia_tpose.models.PoseRegressor`),
            ``("keypoints", "keypoint_confidence")`` for a keypoint lifter
            (:class:`~kornia_tpose.models.KeypointRegressor`).
        output: where the regressor's output holds the pose, betas and camera, the
            pose's representation and the camera's convention: an
            :class:`~kornia_tpose.models.OutputLayout` or the name of a shipped one,
            ``"native"`` (the default, :class:`~kornia_tpose.models.RegressorOutput`),
            ``"spin"`` (SPIN / HMR) or ``"4d-humans"`` (HMR 2.0).
        silhouette_points: the silhouette term (weight ``silhouette``; batches with
            person masks) compares about this many of the posed vertices with the
            masks (:func:`~kornia_tpose.losses.silhouette.strided_vertex_ids`); all
            when 0.

    Raises:
        ValueError: naming ``TexturePoseConfig.<field>``, on a shared field outside what
            :func:`~kornia_tpose.training.loss_options.check_loss_options` accepts (a
            negative ``lr`` or ``discriminator_lr``, an unknown ``texture_penalty``, a
            negative ``texture_blur``, ``texture_start`` or ``silhouette_points``, an
            unknown term or a negative weight in ``weights``), an
            ``adversarial_iterations`` other than ``"final"`` and ``"all"``,
            ``regressor_inputs`` empty or naming no
            :class:`~kornia_tpose.training.data.dataset.PoseBatch` field, a ``pairs``
            other than ``"all"`` and ``"consecutive"``, a ``joints_root`` that is not a
            joint index, a non-empty sequence of them or ``None``, an empty
            ``keypoint_joints``, an ``output`` name that is not a shipped layout and
            an ``output`` dict with unknown fields. The range of ``keypoint_joints`` and
            ``joints_root`` depends on the joints the body returns: the module's losses
            check it.
        TypeError: naming ``TexturePoseConfig.<field>``, on a ``keypoint_joints`` that
            is neither ``None`` nor a sequence of integers, on ``weights`` that are
            neither a :class:`~kornia_tpose.losses.composite.LossWeights` nor a mapping
            (or a weight that is no number), a ``photometric`` that is not a bool, and
            an ``output`` that is neither an
            :class:`~kornia_tpose.models.OutputLayout`, a dict of its fields nor a name.
    """

    weights: LossWeights = field(default_factory=_default_weights)
    lr: float = 1e-4
    discriminator_lr: float = 1e-4
    adversarial_iterations: Literal["final", "all"] = "final"
    texture_penalty: str = "l1"
    texture_blur: float = 0.0
    texture_start: int = 0
    photometric: bool = False
    pairs: str = "all"
    keypoint_joints: Sequence[int] | None = None
    joints_root: int | Sequence[int] = SMPL_ROOT
    regressor_inputs: Sequence[str] = ("images",)
    output: OutputLayout | str = field(default_factory=OutputLayout)
    silhouette_points: int = 2000

    def __post_init__(self) -> None:
        self.weights = check_loss_options(self, "TexturePoseConfig")
        check_choice(self.adversarial_iterations, ("final", "all"),
                     "TexturePoseConfig.adversarial_iterations")
        known = [f.name for f in fields(PoseBatch) if not f.name.startswith("has_")]
        names = list(self.regressor_inputs)
        if not names or any(name not in known for name in names):
            raise ValueError(f"TexturePoseConfig.regressor_inputs: expected PoseBatch fields "
                             f"among {known}, got {names}")
        self.regressor_inputs = tuple(names)
        check_choice(self.pairs, PAIR_MODES, "TexturePoseConfig.pairs")
        try:
            root_indices(self.joints_root)
        except ValueError:
            raise ValueError(
                f"TexturePoseConfig.joints_root: expected a joint index (an int, not a "
                f"bool), a non-empty sequence of joint indices or None, got {self.joints_root!r}"
            ) from None
        _check_keypoint_joints(self.keypoint_joints)
        if isinstance(self.output, str):
            if self.output not in OUTPUT_LAYOUTS:
                raise ValueError(f"TexturePoseConfig.output: expected an OutputLayout or the "
                                 f"name of a shipped layout, one of {list(OUTPUT_LAYOUTS)}, "
                                 f"got {self.output!r}")
            self.output = OutputLayout.named(self.output)
        elif isinstance(self.output, dict):  # as a checkpoint's hyperparameters hold it
            known = {f.name for f in fields(OutputLayout)}
            unknown = sorted(set(self.output) - known)
            if unknown:
                raise ValueError(f"TexturePoseConfig.output: unknown OutputLayout fields "
                                 f"{unknown}; known: {sorted(known)}")
            self.output = OutputLayout(**self.output)
        if not isinstance(self.output, OutputLayout):
            raise TypeError(f"TexturePoseConfig.output: expected an OutputLayout or one of "
                            f"{sorted(OUTPUT_LAYOUTS)}, got {type(self.output).__name__}")


def _check_keypoint_joints(joints: object) -> None:
    """``TexturePoseConfig.keypoint_joints``: ``None`` or a non-empty collection of joint indices.

    Its range depends on the joints the body returns: the module's loss checks it.
    """
    if joints is None:
        return
    expected = ("TexturePoseConfig.keypoint_joints: expected None or a non-empty sequence of "
                "joint indices (ints, not bools), one per keypoint")
    if isinstance(joints, (str, bytes)) or not isinstance(joints, Iterable):
        raise TypeError(f"{expected}, got {type(joints).__name__} {joints!r}")
    items = list(joints)
    if not items:
        raise ValueError(f"{expected}, got an empty {type(joints).__name__}")
    for k, joint in enumerate(items):
        try:
            if isinstance(joint, (bool, np.bool_)):
                raise TypeError
            operator.index(joint)
        except TypeError:
            raise TypeError(f"{expected}, got {joint!r} at position {k}") from None


def _merge_config(saved: Mapping, override: Mapping) -> dict:
    """``saved`` (a TexturePoseConfig as a dict) with the fields of ``override`` replaced.

    ``weights`` and ``output`` given as dicts are merged term by term into the saved ones.
    """
    known = {f.name for f in fields(TexturePoseConfig)}
    unknown = sorted(set(override) - known)
    if unknown:
        raise ValueError(f"config: unknown TexturePoseConfig fields {unknown}; "
                         f"known: {sorted(known)}")
    merged = dict(saved)
    for name, value in override.items():
        if name in ("weights", "output") and isinstance(value, Mapping) \
                and isinstance(merged.get(name), Mapping):
            merged[name] = {**merged[name], **value}
        else:
            merged[name] = value
    return merged
