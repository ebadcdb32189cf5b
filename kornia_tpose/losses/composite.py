"""The composite TexturePose loss: named, weighted terms summed over what a batch has."""

from __future__ import annotations

import contextlib
import math
import numbers
import re
import warnings
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, fields, replace

import torch
from torch import nn

from kornia_tpose.core.check import ShapeError, already_checked, value_checks_enabled
from kornia_tpose.core.display import dataclass_repr, settings_repr
from kornia_tpose.core.precision import HALF_DTYPES
from kornia_tpose.geometry.camera_model import CameraLike, as_camera
from kornia_tpose.losses.adversarial import LSGANGeneratorLoss
from kornia_tpose.losses.camera_scale import CameraScaleLoss
from kornia_tpose.losses.keypoints import KeypointLoss
from kornia_tpose.losses.mesh_consistency import MeshConsistencyLoss
from kornia_tpose.losses.shape_consistency import ShapeConsistencyLoss
from kornia_tpose.losses.shape_prior import ShapePriorLoss
from kornia_tpose.losses.silhouette import SilhouetteLoss, SilhouetteTarget
from kornia_tpose.losses.supervised import Joints3dLoss, SMPLParameterLoss, VertexLoss
from kornia_tpose.losses.texture_consistency import TextureConsistencyLoss

__all__ = ["TERM_NAMES", "LossInputs", "LossOutput", "LossWeights", "TexturePoseLoss"]


@dataclass
class LossInputs:
    """What one batch offers to the losses; every field is optional.

    A term of :class:`TexturePoseLoss` runs when all its required fields are set
    (see :data:`TERM_NAMES`), and is skipped when the batch offers none of the
    fields that ask for it (its labels, see :class:`TexturePoseLoss`): a batch
    without 3D labels simply leaves the supervised fields at ``None``. A term given
    in part (its labels without its prediction, texture maps without ``group``) is
    an error naming the fields given and missing.

    Attributes:
        group: ``(B,)`` integer group ids (clip or instant) for the consistency terms.
        texture: ``(B, C, R, R)`` texture maps (``TextureMaps.texture``).
        visibility: ``(B, 1, R, R)`` texel visibility (``TextureMaps.visibility``).
        texel_weight: ``(B, 1, R, R)`` optional per-texel weights.
        betas: ``(B, K)`` predicted shape coefficients (shape consistency, SMPL loss).
        mesh_vertices: ``(B, N, 3)`` canonical vertices, or, with extrinsics, posed ones
            about the root joint (``out.vertices - out.joints[:, :1]``; see
            :func:`~kornia_tpose.losses.mesh_consistency.mesh_consistency_loss`).
        extrinsics_rotation: ``(B, 3, 3)`` world-to-camera rotations, or ``None``.
        extrinsics_translation: ``(B, 3)`` world-to-camera translations, or ``None``.
        joints: ``(B, K, 3)`` predicted joints to reproject (or ``(B, K, 2)``
            projections when ``camera`` is ``None``).
        camera: the predicted camera that projects ``joints`` for the keypoint term:
            any :data:`~kornia_tpose.geometry.camera_model.CameraLike` that
            :func:`~kornia_tpose.geometry.camera_model.as_camera` accepts, a
            :class:`~kornia_tpose.geometry.camera.WeakPerspectiveCamera` or a kornia
            ``PinholeCamera`` (its pixels normalised by its own image size, see
            :func:`~kornia_tpose.losses.keypoints.keypoint_loss`).
        camera_scale: ``(B,)`` the predicted weak-perspective scales ``s`` (camera-scale
            term).
        keypoints: ``(B, K, 2)`` or ``(B, K, 3)`` 2D keypoints (normalised coordinates).
        keypoint_confidence: ``(B, K)`` confidences, or ``None``.
        fake_scores: ``(B, D)`` discriminator scores of the predictions.
        pred_rotmats: ``(B, J, 3, 3)`` predicted rotations (SMPL loss).
        gt_rotmats: ``(B, J, 3, 3)`` ground-truth rotations.
        gt_betas: ``(B, K)`` ground-truth betas.
        smpl_mask: ``(B,)`` samples with SMPL labels, ``None`` for all.
        pred_joints3d: ``(B, J, 3)`` predicted 3D joints (3D joint loss).
        gt_joints3d: ``(B, J, 3)`` or ``(B, J, 4)`` ground-truth 3D joints.
        joints3d_confidence: ``(B, J)`` per-joint confidences, or ``None``.
        joints3d_mask: ``(B,)`` samples with 3D joints, ``None`` for all.
        pred_vertices: ``(B, N, 3)`` predicted vertices (vertex loss).
        gt_vertices: ``(B, N, 3)`` ground-truth vertices.
        vertices_mask: ``(B,)`` samples with vertices, ``None`` for all.
        projected_vertices: ``(B, N, 2)`` the posed vertices projected with the
            predicted camera, normalised image coordinates (silhouette term).
        silhouette: the person masks' :class:`~kornia_tpose.losses.silhouette.SilhouetteTarget`.
    """

    __repr__ = dataclass_repr

    group: torch.Tensor | None = None
    texture: torch.Tensor | None = None
    visibility: torch.Tensor | None = None
    texel_weight: torch.Tensor | None = None
    betas: torch.Tensor | None = None
    mesh_vertices: torch.Tensor | None = None
    extrinsics_rotation: torch.Tensor | None = None
    extrinsics_translation: torch.Tensor | None = None
    joints: torch.Tensor | None = None
    camera: CameraLike | None = None
    camera_scale: torch.Tensor | None = None
    keypoints: torch.Tensor | None = None
    keypoint_confidence: torch.Tensor | None = None
    fake_scores: torch.Tensor | None = None
    pred_rotmats: torch.Tensor | None = None
    gt_rotmats: torch.Tensor | None = None
    gt_betas: torch.Tensor | None = None
    smpl_mask: torch.Tensor | None = None
    pred_joints3d: torch.Tensor | None = None
    gt_joints3d: torch.Tensor | None = None
    joints3d_confidence: torch.Tensor | None = None
    joints3d_mask: torch.Tensor | None = None
    pred_vertices: torch.Tensor | None = None
    gt_vertices: torch.Tensor | None = None
    vertices_mask: torch.Tensor | None = None
    projected_vertices: torch.Tensor | None = None
    silhouette: SilhouetteTarget | None = None


@dataclass
class LossOutput:
    """The result of :class:`TexturePoseLoss`.

    Attributes:
        total: the weighted sum of the computed terms, a scalar. When none ran it is
            a zero of the inputs' dtype and device that requires grad (in grad
            mode) but depends on no parameter: ``total.backward()`` is a no-op that
            leaves every gradient as it was; test ``terms`` to skip such a batch.
        terms: every computed term, **unweighted**, by name.
        weights: the weight applied to each computed term.
    """

    __repr__ = dataclass_repr

    total: torch.Tensor
    terms: dict[str, torch.Tensor] = field(default_factory=dict)
    weights: dict[str, float] = field(default_factory=dict)

    def to_dict(self, prefix: str = "loss") -> dict[str, float]:
        """Detached floats for logging: ``{prefix: total, f"{prefix}/{name}": term}``.

        Args:
            prefix: the key of the total and the prefix of the terms' keys.
        """
        logs = {prefix: float(self.total.detach())}
        logs.update({f"{prefix}/{k}": float(v.detach()) for k, v in self.terms.items()})
        return logs


@dataclass(frozen=True)
class _Term:
    """How :class:`TexturePoseLoss` feeds one term from a :class:`LossInputs`.

    Attributes:
        required: the fields the term cannot run without.
        default: the module of the term when none is given.
        arguments: what the term's module is called with, in order, as
            ``(parameter, field)`` pairs: the parameter of the default module's
            ``forward`` (pinned by a test) and the :class:`LossInputs` field passed to it
            (a module given instead is called with the same fields, positionally).
        asks: the fields whose presence asks for the term (at least one of them is
            required): the term is skipped when all are ``None``, an error when some
            are set but a required field is not.
        optional: the other fields the term reads.
        same_dtype: the floating fields (``camera``: its parameters) that the term
            function wants of one dtype.
    """

    required: tuple[str, ...]
    default: Callable[[], nn.Module]
    arguments: tuple[tuple[str, str], ...]
    asks: tuple[str, ...]
    optional: tuple[str, ...] = ()
    same_dtype: tuple[str, ...] = ()

    def call(self, module: nn.Module, inputs: LossInputs) -> torch.Tensor:
        """The term's module on the fields of ``inputs`` (see ``arguments``)."""
        return module(*(getattr(inputs, name) for _, name in self.arguments))

    @property
    def renamed(self) -> tuple[tuple[str, str], ...]:
        """The ``(parameter, field)`` pairs whose names differ (for error messages)."""
        return tuple(pair for pair in self.arguments if pair[0] != pair[1])


def _same(*names: str) -> tuple[tuple[str, str], ...]:
    """``(name, name)`` pairs: fields passed to parameters of their own names."""
    return tuple((name, name) for name in names)


_TERMS: dict[str, _Term] = {
    "texture": _Term(
        ("texture", "visibility", "group"),
        TextureConsistencyLoss,
        _same("texture", "visibility", "group", "texel_weight"),
        asks=("texture", "visibility", "texel_weight"),
        optional=("texel_weight",),
    ),
    "shape": _Term(
        ("betas", "group"), ShapeConsistencyLoss, _same("betas", "group"), asks=("group",),
    ),
    "mesh": _Term(
        ("mesh_vertices", "group"),
        MeshConsistencyLoss,
        (("vertices", "mesh_vertices"), ("group", "group"),
         ("rotation", "extrinsics_rotation"), ("translation", "extrinsics_translation")),
        asks=("group", "extrinsics_rotation", "extrinsics_translation"),
        optional=("extrinsics_rotation", "extrinsics_translation"),
        same_dtype=("mesh_vertices", "extrinsics_rotation", "extrinsics_translation"),
    ),
    "keypoints": _Term(
        ("joints", "keypoints"),
        KeypointLoss,
        (("points", "joints"), ("keypoints", "keypoints"),
         ("confidence", "keypoint_confidence"), ("camera", "camera")),
        asks=("keypoints", "keypoint_confidence"),
        optional=("keypoint_confidence", "camera"),
        same_dtype=("joints", "keypoints", "keypoint_confidence", "camera"),
    ),
    "adversarial": _Term(
        ("fake_scores",), LSGANGeneratorLoss, _same("fake_scores"), asks=("fake_scores",),
    ),
    "smpl": _Term(
        ("pred_rotmats", "gt_rotmats", "betas", "gt_betas"),
        SMPLParameterLoss,
        (*_same("pred_rotmats", "gt_rotmats"), ("pred_betas", "betas"),
         ("gt_betas", "gt_betas"), ("mask", "smpl_mask")),
        asks=("gt_rotmats", "gt_betas"),
        optional=("smpl_mask",),
        same_dtype=("pred_rotmats", "gt_rotmats", "betas", "gt_betas"),
    ),
    "joints3d": _Term(
        ("pred_joints3d", "gt_joints3d"),
        Joints3dLoss,
        (("pred_joints", "pred_joints3d"), ("gt_joints", "gt_joints3d"),
         ("mask", "joints3d_mask"), ("confidence", "joints3d_confidence")),
        asks=("gt_joints3d", "joints3d_confidence"),
        optional=("joints3d_mask", "joints3d_confidence"),
        same_dtype=("pred_joints3d", "gt_joints3d", "joints3d_confidence"),
    ),
    "vertices": _Term(
        ("pred_vertices", "gt_vertices"),
        VertexLoss,
        (*_same("pred_vertices", "gt_vertices"), ("mask", "vertices_mask")),
        asks=("gt_vertices",),
        optional=("vertices_mask",),
        same_dtype=("pred_vertices", "gt_vertices"),
    ),
    "betas_norm": _Term(("betas",), ShapePriorLoss, _same("betas"), asks=("betas",)),
    "camera_scale": _Term(
        ("camera_scale",), CameraScaleLoss, (("scale", "camera_scale"),),
        asks=("camera_scale",),
    ),
    "silhouette": _Term(
        ("projected_vertices", "silhouette"),
        SilhouetteLoss,
        (("points", "projected_vertices"), ("target", "silhouette")),
        asks=("silhouette",),
    ),
}

#: The term names and the :class:`LossInputs` fields each one requires.
TERM_NAMES: dict[str, tuple[str, ...]] = {name: term.required for name, term in _TERMS.items()}


@dataclass
class LossWeights:
    """The weight of every term of :class:`TexturePoseLoss`, by its name (0: off).

    One type for every consumer: :class:`~kornia_tpose.training.fitting.fit.FitConfig`
    (per-frame fitting, the demo and ``kornia-tpose fit``) and
    :class:`~kornia_tpose.training.lightning.module.TexturePoseConfig` (training) both hold one,
    and :class:`TexturePoseLoss` takes one (or a plain mapping with the same names).
    The defaults switch on only the keypoint term.

    Attributes:
        keypoints: 2D keypoint reprojection (:func:`~kornia_tpose.losses.keypoint_loss`).
        texture: texture consistency within groups.
        shape: shape consistency within groups.
        mesh: mesh consistency within groups (canonical meshes, or posed ones with
            extrinsics; multi-view).
        adversarial: the generator term of the adversarial prior.
        smpl: SMPL parameter loss against pose and betas labels.
        joints3d: root-aligned 3D joint loss against 3D labels.
        vertices: per-vertex loss against vertex labels.
        betas_norm: the shape prior ``||beta||^2``
            (:func:`~kornia_tpose.losses.shape_prior_loss`).
        camera_scale: SPIN's camera-scale term ``exp(-10 s)^2``, which keeps the
            predicted scale positive (:func:`~kornia_tpose.losses.camera_scale_loss`).
        silhouette: the projected vertices inside the person mask and covering it
            (:func:`~kornia_tpose.losses.silhouette_loss`), which keeps the texture
            term from being lowered by hiding a wrong limb.

    Raises:
        TypeError: on a weight that is not a real number (a bool included).
        ValueError: on a weight that is negative or not finite, when constructed or
            set later.
        AttributeError: on setting a name that is no term.

    Example:
        >>> LossWeights(texture=1.0).as_dict()["texture"]
        1.0
    """

    keypoints: float = 1.0
    texture: float = 0.0
    shape: float = 0.0
    mesh: float = 0.0
    adversarial: float = 0.0
    smpl: float = 0.0
    joints3d: float = 0.0
    vertices: float = 0.0
    betas_norm: float = 0.0
    camera_scale: float = 0.0
    silhouette: float = 0.0

    def __setattr__(self, name: str, value: object) -> None:
        # every weight is checked when it is set, at construction and after; a name
        # that is no term (a typo) is refused instead of becoming an unread attribute
        if name not in self.__dataclass_fields__:
            raise AttributeError(f"LossWeights.{name}: no such term; the terms are "
                                 f"{', '.join(self.__dataclass_fields__)}")
        super().__setattr__(name, _check_weight(value, f"LossWeights.{name}"))

    @classmethod
    def from_mapping(cls, weights: Mapping[str, object], argument: str = "weights") -> LossWeights:
        """The weights of a mapping term name -> weight; the names left out get 0.

        Unlike the constructor's defaults (keypoints on), a mapping lists the terms it
        wants. Every value gets the constructor's checks, named ``argument[name]``.

        Args:
            weights: the mapping of term names (:data:`TERM_NAMES`) to weights.
            argument: the argument's name in the messages.

        Raises:
            TypeError: on a mapping that is not one, or a weight that is not a real number.
            ValueError: on an unknown term name, or a weight that is negative or not
                finite.

        Example:
            >>> LossWeights.from_mapping({"texture": 1.0}).keypoints
            0.0
            >>> LossWeights.from_mapping({"texture": -1.0})
            Traceback (most recent call last):
            ...
            ValueError: weights['texture']: expected a finite weight >= 0, got -1.0
        """
        if not isinstance(weights, Mapping):
            raise TypeError(f"{argument}: expected a mapping of term names to weights, got "
                            f"{type(weights).__name__}")
        _check_names(weights, argument)
        checked = {name: _check_weight(value, f"{argument}[{name!r}]")
                   for name, value in weights.items()}
        return cls(**{**{f.name: 0.0 for f in fields(cls)}, **checked})

    def as_dict(self) -> dict[str, float]:
        """Term name -> weight, every term."""
        return {f.name: float(getattr(self, f.name)) for f in fields(self)}


def _check_weight(value: object, name: str) -> float:
    """A loss weight: a real number (Python or numpy, not a bool), finite and >= 0."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise TypeError(f"{name}: expected a number, got {type(value).__name__}")
    if not math.isfinite(value) or value < 0:
        raise ValueError(f"{name}: expected a finite weight >= 0, got {value}")
    return float(value)


def _check_names(names: Mapping[str, object], argument: str) -> None:
    unknown = sorted(set(names) - set(_TERMS), key=str)
    if unknown:
        raise ValueError(f"{argument}: unknown loss terms {unknown}; known: {list(_TERMS)}")


#: How far texture values may lie outside ``[0, 1]`` before :class:`TexturePoseLoss`
#: warns (bilinear samples of colours stay within it; the training data's check allows
#: as much: :data:`kornia_tpose.training.data.dataset.IMAGE_RANGE_SLACK`).
TEXTURE_RANGE_SLACK = 0.25


def _check_texture_range(texture: torch.Tensor) -> bool:
    """Warn when ``texture`` is not colours in ``[0, 1]``; whether the check ran.

    A value check (skipped, and tried again on the next call, when value checks are
    off): the loss weights are set for colours in ``[0, 1]``, and maps of 0-255 images
    give a texture term ~250 times larger (it then outweighs every other term).
    """
    if not value_checks_enabled() or texture.numel() == 0 or texture.is_meta:
        return False
    low, high = (float(v) for v in torch.aminmax(texture.detach()))
    if -TEXTURE_RANGE_SLACK <= low and high <= 1 + TEXTURE_RANGE_SLACK:
        return True
    hint = ("images of 0-255 values are divided by 255" if high > 2 and low >= 0 else
            "images normalised by a mean and a standard deviation are mapped before it")
    warnings.warn(
        f"LossInputs.texture: expected colours in [0, 1] (the texture weight is set for "
        f"them), got values in [{low:g}, {high:g}]: the texture term is scaled with them; "
        f"{hint} (maps of other quantities, features: scale the texture weight). Shown "
        "once per TexturePoseLoss", UserWarning,
        stacklevel=5)  # the caller of loss(inputs): forward, torch's two call wrappers
    return True


class TexturePoseLoss(nn.Module):
    """The weighted sum of the TexturePose terms present in a batch.

    Terms (name: inputs it needs, see :data:`TERM_NAMES`): ``"texture"``
    (:func:`~kornia_tpose.losses.texture_consistency_loss`), ``"shape"``
    (:func:`~kornia_tpose.losses.shape_consistency_loss`), ``"mesh"``
    (:func:`~kornia_tpose.losses.mesh_consistency_loss`), ``"keypoints"``
    (:func:`~kornia_tpose.losses.keypoint_loss`), ``"adversarial"``
    (:func:`~kornia_tpose.losses.lsgan_generator_loss`), ``"smpl"``
    (:func:`~kornia_tpose.losses.smpl_parameter_loss`), ``"joints3d"``
    (:func:`~kornia_tpose.losses.joints3d_loss`), ``"vertices"``
    (:func:`~kornia_tpose.losses.vertex_loss`), ``"betas_norm"``
    (:func:`~kornia_tpose.losses.shape_prior_loss`), ``"camera_scale"``
    (:func:`~kornia_tpose.losses.camera_scale_loss`) and ``"silhouette"``
    (:func:`~kornia_tpose.losses.silhouette_loss`). A term runs when its weight is
    non-zero and every input it requires is set in the :class:`LossInputs`.

    Convention:
        A term of weight 0 is not built and reads none of its inputs. A term of
        non-zero weight is skipped (absent from ``LossOutput.terms``) when the batch
        offers none of the fields that ask for it: its labels (``keypoints`` or
        ``keypoint_confidence``; ``gt_rotmats`` or ``gt_betas``; ``gt_joints3d`` or
        ``joints3d_confidence``; ``gt_vertices``; ``silhouette``), the group ids of
        the ``"shape"`` and ``"mesh"`` terms (or the extrinsics of ``"mesh"``), the
        texture maps of ``"texture"`` (``texture``, ``visibility`` or
        ``texel_weight``) and the only input of ``"adversarial"``, ``"betas_norm"``
        and ``"camera_scale"``. Predictions alone (``joints``, ``pred_joints3d``,
        ``camera``, the masks) ask for nothing: a batch without 3D labels may leave
        just ``gt_joints3d`` at ``None``. Once a field asks for a term, every field it
        requires must be set: keypoints without ``joints``, or texture maps without
        ``group``, are a ``ValueError`` naming the term, the fields given and those
        missing. When no term runs, ``LossOutput.terms`` is empty and ``total`` a
        zero that backpropagates to nothing (see :class:`LossOutput`).

        Errors name the :class:`LossInputs` fields: the fields that the running terms
        read must share one device, and those that a term's function wants of one
        dtype must have it (the message blames the field that differs from the
        others); ``joints`` must hold one joint per keypoint (with a pointer to
        ``keypoint_joints``); and the errors of the terms' functions name the field
        for each argument (``joints`` for ``points``, ``camera_scale`` for ``scale``,
        ``gt_joints3d`` for ``gt_joints``, ...). The functions called directly keep
        their own argument names.

    Args:
        weights: a :class:`LossWeights`, or a mapping term name -> weight (names left
            out have weight 0; see :meth:`LossWeights.from_mapping`).
        modules: optional configured modules replacing a term's default one (same
            ``forward`` signature), e.g.
            ``{"texture": TextureConsistencyLoss(penalty="charbonnier", photometric=True)}``.

    Raises:
        TypeError: on weights or modules of the wrong type, a weight that is not a real
            number or a module that is not an ``nn.Module``.
        ValueError: on unknown term names, or a weight that is negative, NaN or infinite.
            (The errors of bad inputs are those of :meth:`forward`.)

    Example:
        >>> import torch
        >>> loss = TexturePoseLoss({"texture": 1.0, "shape": 0.1, "joints3d": 5.0})
        >>> inputs = LossInputs(
        ...     group=torch.tensor([0, 0]),
        ...     texture=torch.rand(2, 3, 8, 8),
        ...     visibility=torch.ones(2, 1, 8, 8),
        ...     betas=torch.zeros(2, 10),
        ... )  # no 3D labels in this batch: "joints3d" is skipped
        >>> out = loss(inputs)
        >>> sorted(out.terms)
        ['shape', 'texture']
        >>> loss(LossInputs(texture=inputs.texture, visibility=inputs.visibility))
        ... # doctest: +ELLIPSIS
        Traceback (most recent call last):
        ...
        ValueError: LossInputs: the 'texture' term ... got texture, visibility but not group ...
    """

    def __init__(
        self,
        weights: LossWeights | Mapping[str, float],
        modules: Mapping[str, nn.Module] | None = None,
    ) -> None:
        super().__init__()
        if isinstance(weights, Mapping):
            weights = LossWeights.from_mapping(weights, "weights")
        elif not isinstance(weights, LossWeights):
            raise TypeError("weights: expected a LossWeights or a mapping of term names to "
                            f"weights, got {type(weights).__name__}")
        if modules is not None and not isinstance(modules, Mapping):
            raise TypeError("modules: expected None or a mapping of term names to modules, got "
                            f"{type(modules).__name__}")
        modules = dict(modules or {})
        _check_names(modules, "modules")
        for name, module in modules.items():
            if not isinstance(module, nn.Module):
                raise TypeError(f"modules[{name!r}]: expected a torch.nn.Module, got "
                                f"{type(module).__name__}")
        self.weights = weights.as_dict()
        self._texture_range_checked = False  # see _check_texture_range
        self.terms = nn.ModuleDict(
            {
                name: modules[name] if name in modules else _TERMS[name].default()
                for name, w in self.weights.items()
                if w != 0
            }
        )

    def extra_repr(self) -> str:
        """The non-zero weights shown by ``print(loss)`` (the terms' modules follow)."""
        return settings_repr(weights={name: w for name, w in self.weights.items() if w != 0})

    def forward(self, inputs: LossInputs) -> LossOutput:
        """Compute the terms present in ``inputs``; see :class:`TexturePoseLoss`.

        Args:
            inputs: what the batch offers to the terms.

        Returns:
            The total, and the terms that ran with their weights.

        Raises:
            TypeError: on ``inputs`` that are no :class:`LossInputs`, or fields of a
                term of different dtypes where its function wants one.
            ValueError: on a term with some of its inputs given and a required one
                missing, fields of the running terms on different devices, and every
                error of a term's function, named by the :class:`LossInputs` fields.
            ShapeError: on ``joints`` that are not one per keypoint, and the shape
                errors of the terms' functions.
            ValueCheckError: the value checks of the terms' functions (non-finite
                inputs, out-of-range visibilities or confidences, ...), named by the
                :class:`LossInputs` fields.

        Warns:
            UserWarning: once per loss, when the texture maps of the first batch with
                the texture term are not colours in ``[0, 1]`` (within ``0.25``,
                ``TEXTURE_RANGE_SLACK``; maps of 0-255 images, say), for which the
                texture weight is set (a value check).
        """
        if not isinstance(inputs, LossInputs):
            raise TypeError(f"inputs: expected a LossInputs, got {type(inputs).__name__}")
        running: list[str] = []
        incomplete: list[str] = []
        for name in self.terms:
            term = _TERMS[name]
            if all(getattr(inputs, f) is None for f in term.asks):
                continue  # the batch offers nothing for the term
            if any(getattr(inputs, f) is None for f in term.required):
                incomplete.append(name)
            else:
                running.append(name)
        if incomplete:
            raise ValueError(_incomplete_message(inputs, incomplete, self.weights))
        _check_devices(inputs, running)
        if "texture" in running and not self._texture_range_checked:
            self._texture_range_checked = _check_texture_range(inputs.texture)
        autocast = _autocast_device_type(inputs, running)
        terms: dict[str, torch.Tensor] = {}
        for name in running:
            term = _TERMS[name]
            given = inputs if autocast is None else _widened(inputs, term)
            _check_dtypes(given, term.same_dtype)
            if name == "keypoints":
                _check_keypoint_joints(given.joints, given.keypoints)
            off = (contextlib.nullcontext() if autocast is None
                   else torch.autocast(autocast, enabled=False))
            try:
                with off:
                    terms[name] = term.call(self.terms[name], given)
            except (TypeError, ValueError) as error:
                _rename_arguments(error, term.renamed)
                raise
        used = {name: self.weights[name] for name in terms}
        if terms:
            total = sum(used[name] * value for name, value in terms.items())
        else:
            dtype, device = _any_dtype_device(inputs)
            # a zero that backpropagates (to no parameter): `total.backward()` is a no-op
            total = torch.zeros((), dtype=dtype, device=device,
                                requires_grad=torch.is_grad_enabled())
        return LossOutput(total=total, terms=terms, weights=used)


def _incomplete_message(inputs: LossInputs, names: list[str], weights: dict[str, float]) -> str:
    """The error of terms given in part: each term, its fields given and missing."""
    parts = []
    for name in names:
        term = _TERMS[name]
        given = [f for f in term.required + term.optional if getattr(inputs, f) is not None]
        missing = [f for f in term.required if getattr(inputs, f) is None]
        asking = [f for f in term.asks if getattr(inputs, f) is not None]
        parts.append(
            f"the {name!r} term (weight {weights[name]}) needs {', '.join(term.required)}; "
            f"got {', '.join(given)} but not {', '.join(missing)} (set "
            f"{'it' if len(missing) == 1 else 'them'}, or leave {', '.join(asking)} at None "
            "to skip the term for this batch)"
        )
    return "LossInputs: " + "; ".join(parts) + "; a term of weight 0 reads no input"


def _fields_of(inputs: LossInputs, names: list[str]) -> list[str]:
    """The set fields that the terms ``names`` read, each once, in the fields' order."""
    wanted = {f for name in names for f in _TERMS[name].required + _TERMS[name].optional}
    return [f.name for f in fields(inputs)
            if f.name in wanted and getattr(inputs, f.name) is not None]


def _attribute(value: object, attribute: str) -> object | None:
    """The ``device`` or ``dtype`` of a field: a tensor's, a camera's or a target's."""
    if isinstance(value, torch.Tensor):
        return getattr(value, attribute)
    if isinstance(value, SilhouetteTarget):
        return getattr(value.mask, attribute) if attribute == "device" else None
    if value is None:
        return None
    try:
        return getattr(as_camera(value), attribute)
    except TypeError:  # not a camera: the term's function names it
        return None


def _odd_one_out(
    values: list[tuple[str, object]], ranking: Mapping[object, int] | None = None
) -> tuple[str, object, object, list[str]] | None:
    """The first field whose value is not the most common one.

    Ties go to the value ranked higher in ``ranking`` (counts of a wider set of
    fields), then to the first seen.

    Returns:
        ``(field, its value, the common value, the fields holding it)``, or ``None``
        when all agree.
    """
    counts: dict[object, list[str]] = {}
    for name, value in values:
        counts.setdefault(value, []).append(name)
    if len(counts) < 2:
        return None
    ranking = ranking or {}
    common = max(counts, key=lambda v: (len(counts[v]), ranking.get(v, 0)))  # first of the best
    name, value = next((n, v) for n, v in values if v != common)
    return name, value, common, counts[common]


def _check_devices(inputs: LossInputs, names: list[str]) -> None:
    """Raise ``ValueError`` unless the fields of each running term share one device.

    The field blamed is the one off the device of most of the term's fields (on a
    tie, of most of the running terms' fields). The fields of different terms are not
    compared with each other.
    """
    ranking: dict[object, int] = {}
    for f in _fields_of(inputs, names):
        device = _attribute(getattr(inputs, f), "device")
        if device is not None:
            ranking[device] = ranking.get(device, 0) + 1
    for term in names:
        values = [(f, _attribute(getattr(inputs, f), "device")) for f in _fields_of(inputs, [term])]
        odd = _odd_one_out([(f, d) for f, d in values if d is not None], ranking)
        if odd is not None:
            name, device, common, holders = odd
            what, got = ("parameters", "them") if name == "camera" else ("a tensor", "one")
            raise ValueError(f"{name}: expected {what} on {common} (the device of "
                             f"{', '.join(holders)}), got {got} on {device}")


def _check_dtypes(inputs: LossInputs, names: tuple[str, ...]) -> None:
    """Raise ``TypeError`` unless the set fields ``names`` are floating, of one dtype."""
    values = []
    for name in names:
        value = getattr(inputs, name)
        if isinstance(value, torch.Tensor) and not value.is_floating_point():
            raise TypeError(f"{name}: expected a floating-point tensor, got {value.dtype}")
        dtype = _attribute(value, "dtype")
        if dtype is not None:
            values.append((name, dtype))
    odd = _odd_one_out(values)
    if odd is not None:
        name, dtype, common, holders = odd
        raise TypeError(f"{name}: expected dtype {common} (that of {', '.join(holders)}), "
                        f"got {dtype}")


def _check_keypoint_joints(joints: object, keypoints: object) -> None:
    """Raise ``ShapeError`` unless there is one joint per keypoint, pointing to the option."""
    if not (isinstance(joints, torch.Tensor) and isinstance(keypoints, torch.Tensor)):
        return
    if (joints.dim() != 3 or keypoints.dim() != 3 or keypoints.shape[-1] not in (2, 3)
            or joints.shape[1] == keypoints.shape[1]):
        return  # the term's function checks the rest
    raise ShapeError(
        f"joints: expected one joint per keypoint, in the keypoints' order "
        f"({keypoints.shape[1]}, as keypoints {tuple(keypoints.shape)} holds), got "
        f"{joints.shape[1]} (shape {tuple(joints.shape)}); select the joints of the "
        "keypoints, joints[:, keypoint_joints] (in training TexturePoseConfig.keypoint_joints, "
        "in fitting the keypoint_joints of fit_frames)"
    )


def _rename_arguments(error: Exception, renamed: tuple[tuple[str, str], ...]) -> None:
    """Name, in ``error``'s message, the :class:`LossInputs` fields, not the arguments.

    The checks of the term functions begin their messages with the argument's name
    (``"points: ..."``, ``"points (3D joints, with a camera): ..."``,
    ``"target.mask: ..."``); that name, an argument given as ``name=None`` in a hint and
    the argument names with ``_`` or ``.`` anywhere in the message become the fields'.
    """
    if not renamed or not error.args or not isinstance(error.args[0], str):
        return
    message = error.args[0]
    for argument, name in renamed:
        lead = re.match(rf"{re.escape(argument)}(?=[:\s\[.])", message)
        if lead is not None:
            message = name + message[lead.end():]
        message = re.sub(rf"\b{re.escape(argument)}=None", f"{name}=None", message)
        if "_" in argument:
            message = re.sub(rf"(?<![\w.]){re.escape(argument)}(?![\w])", name, message)
    error.args = (message, *error.args[1:])


def _autocast_device_type(inputs: LossInputs, names: list[str]) -> str | None:
    """The device type of the running terms' fields when autocast is on for it, else ``None``.

    The fields of the running terms share one device (checked before).
    """
    for f in _fields_of(inputs, names):
        device = _attribute(getattr(inputs, f), "device")
        if isinstance(device, torch.device):
            try:
                return device.type if torch.is_autocast_enabled(device.type) else None
            except RuntimeError:  # a device type without autocast ("meta")
                return None
    return None


def _widened(inputs: LossInputs, term: _Term) -> LossInputs:
    """``inputs`` with the term's half-precision fields in its working dtype (autocast).

    The working dtype is the widest of the term's floating fields' dtypes, at least
    float32: a network's float16 or bfloat16 outputs meet float32 labels and bodies
    there, as torch's autocast computes its losses in float32. A camera is checked in
    its own precision and then cast (the term checks it again in the working dtype: a
    camera rotation given in half precision must be one within float32's tolerance;
    the regressors' cameras have none).
    """
    names = [f for f in term.required + term.optional if getattr(inputs, f) is not None]
    dtypes = [_attribute(getattr(inputs, f), "dtype") for f in names]
    wide = [d for d in dtypes if isinstance(d, torch.dtype) and d.is_floating_point
            and d not in HALF_DTYPES]
    working = torch.float32
    for dtype in wide:
        working = torch.promote_types(working, dtype)
    changed = {}
    for name, dtype in zip(names, dtypes):
        if dtype not in HALF_DTYPES:
            continue
        value = getattr(inputs, name)
        if isinstance(value, torch.Tensor):
            changed[name] = value.to(working)
            continue
        camera = as_camera(value)
        camera.check_values(name)
        with already_checked():
            changed[name] = camera.to(dtype=working)
    return replace(inputs, **changed) if changed else inputs


def _any_dtype_device(inputs: LossInputs) -> tuple[torch.dtype, torch.device]:
    """The dtype and device of the first floating-point tensor field (the defaults: none)."""
    device = None
    for f in fields(inputs):
        value = getattr(inputs, f.name)
        if isinstance(value, torch.Tensor):
            device = value.device if device is None else device
            if value.is_floating_point():
                return value.dtype, value.device
    return torch.get_default_dtype(), torch.device("cpu") if device is None else device
