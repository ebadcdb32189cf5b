"""The composite TexturePose loss: named, weighted terms summed over what a batch has."""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, fields

import torch
from torch import nn

from kornia_tpose.geometry.camera_model import CameraLike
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
    (see :data:`TERM_NAMES`), so a batch without 3D labels simply leaves the
    supervised fields at ``None``.

    Attributes:
        group: ``(B,)`` integer group ids (clip or instant) for the consistency terms.
        texture: ``(B, C, R, R)`` texture maps (``TextureMaps.texture``).
        visibility: ``(B, 1, R, R)`` texel visibility (``TextureMaps.visibility``).
        texel_weight: ``(B, 1, R, R)`` optional per-texel weights.
        betas: ``(B, K)`` predicted shape coefficients (shape consistency, SMPL loss).
        mesh_vertices: ``(B, N, 3)`` canonical vertices, or posed ones with extrinsics.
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
        total: the weighted sum of the computed terms (a scalar; ``0`` when none ran).
        terms: every computed term, **unweighted**, by name.
        weights: the weight applied to each computed term.
    """

    total: torch.Tensor
    terms: dict[str, torch.Tensor] = field(default_factory=dict)
    weights: dict[str, float] = field(default_factory=dict)

    def to_dict(self, prefix: str = "loss") -> dict[str, float]:
        """Detached floats for logging: ``{prefix: total, f"{prefix}/{name}": term}``."""
        logs = {prefix: float(self.total.detach())}
        logs.update({f"{prefix}/{k}": float(v.detach()) for k, v in self.terms.items()})
        return logs


@dataclass(frozen=True)
class _Term:
    required: tuple[str, ...]
    default: Callable[[], nn.Module]
    call: Callable[[nn.Module, LossInputs], torch.Tensor]


_TERMS: dict[str, _Term] = {
    "texture": _Term(
        ("texture", "visibility", "group"),
        TextureConsistencyLoss,
        lambda m, x: m(x.texture, x.visibility, x.group, x.texel_weight),
    ),
    "shape": _Term(("betas", "group"), ShapeConsistencyLoss, lambda m, x: m(x.betas, x.group)),
    "mesh": _Term(
        ("mesh_vertices", "group"),
        MeshConsistencyLoss,
        lambda m, x: m(x.mesh_vertices, x.group, x.extrinsics_rotation, x.extrinsics_translation),
    ),
    "keypoints": _Term(
        ("joints", "keypoints"),
        KeypointLoss,
        lambda m, x: m(x.joints, x.keypoints, x.keypoint_confidence, x.camera),
    ),
    "adversarial": _Term(("fake_scores",), LSGANGeneratorLoss, lambda m, x: m(x.fake_scores)),
    "smpl": _Term(
        ("pred_rotmats", "gt_rotmats", "betas", "gt_betas"),
        SMPLParameterLoss,
        lambda m, x: m(x.pred_rotmats, x.gt_rotmats, x.betas, x.gt_betas, x.smpl_mask),
    ),
    "joints3d": _Term(
        ("pred_joints3d", "gt_joints3d"),
        Joints3dLoss,
        lambda m, x: m(x.pred_joints3d, x.gt_joints3d, x.joints3d_mask, x.joints3d_confidence),
    ),
    "vertices": _Term(
        ("pred_vertices", "gt_vertices"),
        VertexLoss,
        lambda m, x: m(x.pred_vertices, x.gt_vertices, x.vertices_mask),
    ),
    "betas_norm": _Term(("betas",), ShapePriorLoss, lambda m, x: m(x.betas)),
    "camera_scale": _Term(("camera_scale",), CameraScaleLoss, lambda m, x: m(x.camera_scale)),
    "silhouette": _Term(
        ("projected_vertices", "silhouette"),
        SilhouetteLoss,
        lambda m, x: m(x.projected_vertices, x.silhouette),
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

    def __post_init__(self) -> None:
        for f in fields(self):
            setattr(self, f.name, _check_weight(getattr(self, f.name), f"LossWeights.{f.name}"))

    @classmethod
    def from_mapping(cls, weights: Mapping[str, object], argument: str = "weights") -> LossWeights:
        """The weights of a mapping term name -> weight; the names left out get 0.

        Unlike the constructor's defaults (keypoints on), a mapping lists the terms it
        wants. Every value gets the constructor's checks, named ``argument[name]``.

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
    non-zero and every input it requires is set in the :class:`LossInputs`; the others
    are skipped (absent from ``LossOutput.terms``).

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
        self.terms = nn.ModuleDict(
            {
                name: modules[name] if name in modules else _TERMS[name].default()
                for name, w in self.weights.items()
                if w != 0
            }
        )

    def forward(self, inputs: LossInputs) -> LossOutput:
        """Compute the terms present in ``inputs``; see :class:`TexturePoseLoss`."""
        if not isinstance(inputs, LossInputs):
            raise TypeError(f"inputs: expected a LossInputs, got {type(inputs).__name__}")
        terms: dict[str, torch.Tensor] = {}
        used: dict[str, float] = {}
        for name, module in self.terms.items():
            term = _TERMS[name]
            if any(getattr(inputs, f) is None for f in term.required):
                continue
            terms[name] = term.call(module, inputs)
            used[name] = self.weights[name]
        if terms:
            total = sum(used[name] * value for name, value in terms.items())
        else:
            total = torch.zeros((), device=_any_device(inputs))
        return LossOutput(total=total, terms=terms, weights=used)


def _any_device(inputs: LossInputs) -> torch.device:
    for f in fields(inputs):
        value = getattr(inputs, f.name)
        if isinstance(value, torch.Tensor):
            return value.device
    return torch.device("cpu")
