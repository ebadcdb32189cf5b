"""Reading any regressor's output: where it keeps the pose, the betas and the camera.

A regressor may return a mapping (``dict``), a dataclass or any object with
attributes; :class:`OutputLayout` names the field of each body parameter (a dotted
path reaches into nested outputs, ``"pred_smpl_params.body_pose"``), the pose's
representation and the camera's convention, and :func:`read_regressor_output`
returns them as :class:`BodyParameters`. The layouts of the outputs users have:

* :meth:`OutputLayout.native` (the default): this library's
  :class:`~kornia_tpose.models.RegressorOutput` (``rot6d`` interleaved, ``betas``,
  ``camera`` in the paper's convention).
* :meth:`OutputLayout.spin`: SPIN / HMR (``pred_rotmat (B, 24, 3, 3)``,
  ``pred_betas (B, 10)``, ``pred_camera (B, 3)`` in SPIN's convention). SPIN's
  ``hmr`` returns the three as a tuple: wrap it in :class:`NamedOutputs`.
* :meth:`OutputLayout.four_d_humans`: 4D-Humans / HMR 2.0 (``pred_smpl_params`` with
  ``global_orient (B, 1, 3, 3)``, ``body_pose (B, 23, 3, 3)`` and ``betas (B, 10)``,
  ``pred_cam (B, 3)`` in SPIN's convention).

Convention:
    The camera vector is ``[s, tx, ty]``. ``camera_convention="paper"``:
    ``x = s * Π(R X) + t`` (:class:`~kornia_tpose.geometry.camera.WeakPerspectiveCamera`);
    ``"spin"``: ``x = s * (Π(R X) + t')``, so ``t = s * t'``. SPIN's and 4D-Humans'
    cameras are both ``"spin"``: they turn ``[s, tx', ty']`` into the perspective
    translation ``(tx', ty', 2 f / (S s))`` for a focal length ``f`` and crop size
    ``S``, which projects a point of the plane ``Z = 0`` to ``s (X + t')`` in
    normalised coordinates ``[-1, 1]`` (SPIN normalises its pixels by ``S / 2``;
    4D-Humans projects with ``f / S`` into ``[-0.5, 0.5]``, half of ours). Both
    predict the global orientation in the OpenCV camera frame (y down), as this
    library does (the conventions page).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import torch
from torch import nn

from kornia_tpose.body.pose import POSE_TYPES, PoseType
from kornia_tpose.core.check import ShapeError, check_choice
from kornia_tpose.geometry.camera import VectorConvention, WeakPerspectiveCamera
from kornia_tpose.geometry.rotations import Rot6dLayout

__all__ = [
    "OUTPUT_LAYOUTS",
    "BodyParameters",
    "NamedOutputs",
    "OutputLayout",
    "RegressorOutputError",
    "read_iterations",
    "read_regressor_output",
]

_TRAILING = {"axis_angle": (3,), "rotmat": (3, 3), "rot6d": (6,)}


class RegressorOutputError(ValueError):
    """A regressor's output lacks a field its layout names, or holds a wrong one.

    Raised on a missing field (naming it and what the output holds), a field that is
    not a floating-point tensor, or one of the wrong shape.
    """


@dataclass(frozen=True)
class OutputLayout:
    """Where a regressor's output holds the body parameters, and how they read.

    Attributes:
        pose: the field of the pose: all ``J`` rotations, the root first, or the
            ``J - 1`` body rotations when ``global_orient`` is set. ``(B, J, D...)``
            or flat ``(B, J * D)``.
        pose_type: its representation: ``"rot6d"``, ``"rotmat"`` or ``"axis_angle"``.
        rot6d_layout: the 6D layout for ``pose_type="rot6d"``: ``"interleaved"``
            (SPIN's, this library's) or ``"columns"`` (4D-Humans').
        global_orient: the field of the root rotation when the output keeps it apart
            (``(B, 1, D...)`` or ``(B, D...)``), ``None`` when ``pose`` holds it.
        betas: the field of the shape coefficients ``(B, K)``.
        camera: the field of the weak-perspective camera vector ``(B, 3)``.
        camera_convention: ``"paper"`` (ours) or ``"spin"`` (SPIN's and 4D-Humans').

    A field is a key of a mapping or an attribute; dots reach into nested outputs.

    Example:
        >>> layout = OutputLayout(pose="theta", pose_type="axis_angle", betas="shape",
        ...                       camera="cam", camera_convention="spin")
        >>> layout.pose_type, layout.camera_convention
        ('axis_angle', 'spin')
    """

    pose: str = "rot6d"
    pose_type: PoseType = "rot6d"
    rot6d_layout: Rot6dLayout = "interleaved"
    global_orient: str | None = None
    betas: str = "betas"
    camera: str = "camera"
    camera_convention: VectorConvention = "paper"

    def __post_init__(self) -> None:
        check_choice(self.pose_type, POSE_TYPES, "OutputLayout.pose_type")
        check_choice(self.rot6d_layout, ("interleaved", "columns"), "OutputLayout.rot6d_layout")
        check_choice(self.camera_convention, ("paper", "spin"),
                     "OutputLayout.camera_convention")
        for name in ("pose", "betas", "camera", "global_orient"):
            value = getattr(self, name)
            if value is None and name == "global_orient":
                continue
            if not isinstance(value, str) or not value or any(not p for p in value.split(".")):
                raise ValueError(f"OutputLayout.{name}: expected a field name (dots for "
                                 f"nested fields), got {value!r}")

    @classmethod
    def native(cls) -> OutputLayout:
        """This library's :class:`~kornia_tpose.models.RegressorOutput` (the default)."""
        return cls()

    @classmethod
    def spin(cls) -> OutputLayout:
        """SPIN / HMR: ``pred_rotmat``, ``pred_betas``, ``pred_camera`` (SPIN's camera)."""
        return cls(pose="pred_rotmat", pose_type="rotmat", betas="pred_betas",
                   camera="pred_camera", camera_convention="spin")

    @classmethod
    def four_d_humans(cls) -> OutputLayout:
        """4D-Humans / HMR 2.0: ``pred_smpl_params`` (rotation matrices) and ``pred_cam``."""
        return cls(pose="pred_smpl_params.body_pose", pose_type="rotmat",
                   global_orient="pred_smpl_params.global_orient",
                   betas="pred_smpl_params.betas", camera="pred_cam",
                   camera_convention="spin")

    @classmethod
    def named(cls, name: str) -> OutputLayout:
        """The layout of :data:`OUTPUT_LAYOUTS` called ``name``.

        Args:
            name: ``"native"``, ``"spin"`` or ``"4d-humans"``.

        Returns:
            A new layout.

        Raises:
            ValueError: when ``name`` is not one of :data:`OUTPUT_LAYOUTS`.
        """
        check_choice(name, tuple(OUTPUT_LAYOUTS), "layout")
        return OUTPUT_LAYOUTS[name]()


#: The layouts shipped, by name (``TexturePoseConfig(output="spin")``).
OUTPUT_LAYOUTS = {
    "native": OutputLayout.native,
    "spin": OutputLayout.spin,
    "4d-humans": OutputLayout.four_d_humans,
}


@dataclass
class BodyParameters:
    """The body parameters read from a regressor's output.

    Attributes:
        pose: ``(B, J, D...)`` all ``J`` rotations, the root first, in ``pose_type``
            (pass to a body model with ``pose_type`` and ``rot6d_layout``).
        pose_type: ``"rot6d"``, ``"rotmat"`` or ``"axis_angle"``.
        rot6d_layout: the 6D layout of ``pose`` for ``pose_type="rot6d"``.
        betas: ``(B, K)`` shape coefficients.
        camera_vector: ``(B, 3)`` the camera ``[s, tx, ty]`` in **the paper's**
            convention, whatever the output's.
    """

    pose: torch.Tensor
    pose_type: PoseType
    rot6d_layout: Rot6dLayout
    betas: torch.Tensor
    camera_vector: torch.Tensor

    @property
    def camera(self) -> WeakPerspectiveCamera:
        """The :class:`~kornia_tpose.geometry.camera.WeakPerspectiveCamera` of ``camera_vector``."""
        return WeakPerspectiveCamera.from_vector(self.camera_vector)

    def body_kwargs(self) -> dict[str, Any]:
        """``pose``, ``betas``, ``pose_type`` and ``rot6d_layout`` for a body model's forward."""
        return {"pose": self.pose, "betas": self.betas, "pose_type": self.pose_type,
                "rot6d_layout": self.rot6d_layout}


def _describe(value: object) -> str:
    if isinstance(value, Mapping):
        return f"a mapping with keys {sorted(map(str, value))}"
    if dataclasses.is_dataclass(value):
        return f"a {type(value).__name__} with fields {[f.name for f in dataclasses.fields(value)]}"
    if isinstance(value, torch.Tensor):
        return f"a tensor of shape {tuple(value.shape)}"
    return f"a {type(value).__name__}"


def _field(output: object, path: str, role: str) -> torch.Tensor:
    """The tensor at ``path`` (dotted) in ``output``; errors name the path and the role."""
    value = output
    walked: list[str] = []
    for part in path.split("."):
        if isinstance(value, Mapping):
            found = part in value
            nxt = value[part] if found else None
        elif isinstance(value, (torch.Tensor, str, bytes, Sequence)) and not hasattr(
                type(value), "_fields"):
            found, nxt = False, None
        else:
            found = hasattr(value, part)
            nxt = getattr(value, part, None)
        if not found:
            where = ".".join(walked) or "the regressor output"
            hint = (" (name a tuple's items with NamedOutputs)"
                    if isinstance(value, (tuple, list)) else "")
            raise RegressorOutputError(
                f"regressor output: no field {part!r} for the {role} "
                f"(OutputLayout.{role}={path!r}); {where} is {_describe(value)}{hint}")
        walked.append(part)
        value = nxt
    if not isinstance(value, torch.Tensor) or not value.is_floating_point():
        raise RegressorOutputError(
            f"regressor output: {path!r} (the {role}) must be a floating-point tensor, "
            f"got {_describe(value)}"
            + (f" of dtype {value.dtype}" if isinstance(value, torch.Tensor) else ""))
    return value


def _rotations(value: torch.Tensor, path: str, count: int, pose_type: str,
               role: str) -> torch.Tensor:
    """``value`` as ``(B, count, D...)``.

    Accepted: per joint, flat ``(B, count * D)`` or, for one rotation, ``(B, D...)``.
    """
    trailing = _TRAILING[pose_type]
    width = 1
    for size in trailing:
        width *= size
    shape = tuple(value.shape)
    if len(shape) == 2 + len(trailing) and shape[1:] == (count, *trailing):
        return value
    if len(shape) == 2 and shape[1] == count * width:
        return value.reshape(shape[0], count, *trailing)
    if count == 1 and shape[1:] == trailing:
        return value.unsqueeze(1)
    per_joint = "x".join(map(str, trailing))
    raise RegressorOutputError(
        f"regressor output: {path!r} (the {role}, pose_type={pose_type!r}) must hold "
        f"{count} rotations of {per_joint}: (B, {count}, {', '.join(map(str, trailing))}) "
        f"or (B, {count * width}), got shape {shape}")


def read_regressor_output(
    output: object, layout: OutputLayout | None = None, *, num_joints: int = 24
) -> BodyParameters:
    """The body parameters in a regressor's ``output``, read as ``layout`` says.

    Args:
        output: what the regressor returned (a mapping, a dataclass, an object).
        layout: where the parameters are (:meth:`OutputLayout.native` when ``None``).
        num_joints: the body model's number of rotations ``J`` (24 for SMPL).

    Returns:
        :class:`BodyParameters`, the camera converted to the paper's convention.

    Raises:
        RegressorOutputError: a field is missing (naming it and what the output
            holds), not a floating-point tensor, or of the wrong shape; the batch sizes
            differ.

    Example:
        >>> import torch
        >>> spin = {"pred_rotmat": torch.eye(3).expand(2, 24, 3, 3),
        ...         "pred_betas": torch.zeros(2, 10),
        ...         "pred_camera": torch.tensor([[0.5, 0.2, -0.4]] * 2)}
        >>> params = read_regressor_output(spin, OutputLayout.spin())
        >>> params.pose.shape, params.camera_vector[0]
        (torch.Size([2, 24, 3, 3]), tensor([ 0.5000,  0.1000, -0.2000]))
    """
    layout = OutputLayout() if layout is None else layout
    if not isinstance(layout, OutputLayout):
        raise TypeError(f"layout: expected an OutputLayout, got {type(layout).__name__}")
    if isinstance(output, torch.Tensor):
        raise RegressorOutputError(
            f"regressor output: expected a mapping or an object with the fields "
            f"{layout.pose!r}, {layout.betas!r} and {layout.camera!r}, got a single tensor "
            f"of shape {tuple(output.shape)} (name its parts, e.g. with NamedOutputs)")
    kind = layout.pose_type
    body_count = num_joints if layout.global_orient is None else num_joints - 1
    pose = _rotations(_field(output, layout.pose, "pose"), layout.pose, body_count, kind,
                      "pose")
    if layout.global_orient is not None:
        root = _rotations(_field(output, layout.global_orient, "global_orient"),
                          layout.global_orient, 1, kind, "global_orient")
        _same_batch(root, pose, layout.global_orient, layout.pose)
        pose = torch.cat([root, pose], dim=1)
    betas = _field(output, layout.betas, "betas")
    if betas.dim() != 2:
        raise RegressorOutputError(f"regressor output: {layout.betas!r} (the betas) must be "
                                   f"(B, K), got shape {tuple(betas.shape)}")
    camera = _field(output, layout.camera, "camera")
    if camera.dim() != 2 or camera.shape[1] != 3:
        raise RegressorOutputError(
            f"regressor output: {layout.camera!r} (the camera) must be (B, 3) = [s, tx, ty], "
            f"got shape {tuple(camera.shape)}")
    _same_batch(pose, betas, layout.pose, layout.betas)
    _same_batch(pose, camera, layout.pose, layout.camera)
    if layout.camera_convention == "spin":
        camera = torch.cat([camera[:, :1], camera[:, :1] * camera[:, 1:]], dim=1)
    return BodyParameters(pose=pose, pose_type=kind, rot6d_layout=layout.rot6d_layout,
                          betas=betas, camera_vector=camera)


def read_iterations(output: object, params: BodyParameters, num_joints: int,
                    who: str = "iterations") -> list[torch.Tensor]:
    """The refinement iterations a regressor's ``output`` keeps, checked against ``params``.

    Args:
        output: what the regressor returned; its ``iterations`` (a field or a key) must
            be one flat parameter vector ``(B, 6J + K + 3)`` per refinement iteration,
            the last one last, in :class:`~kornia_tpose.models.IEFHead`'s layout
            ``[rot6d (6J), betas (K), camera (3)]`` (the ``iterations`` of
            :class:`~kornia_tpose.models.RegressorOutput`), the 6D rotations in the
            output's ``OutputLayout.rot6d_layout`` (``params.rot6d_layout``:
            ``"interleaved"``, IEFHead's, unless the layout says ``"columns"``).
        params: the output's final parameters (:func:`read_regressor_output`).
        num_joints: ``J``, the body model's number of rotations.
        who: what needs the iterations, for the error messages.

    Returns:
        The ``T`` vectors in IEFHead's layout, their 6D rotations interleaved whatever
        the output's layout (``"columns"`` ones reordered, the same rotations, the
        gradient flowing back to the output's), so that
        :func:`~kornia_tpose.models.regressor.decode_parameters` and
        :func:`~kornia_tpose.training.prior.adversarial.iteration_samples` decode each
        to the rotations the body model decodes the final estimate's to.

    Raises:
        RegressorOutputError: the output keeps no iterations, an iteration is not
            ``(B, 6J + K + 3)``, or the last iteration's betas are not the final
            estimate's (the vectors are then in another layout).
    """
    iterations = (output.get("iterations") if isinstance(output, Mapping)
                  else getattr(output, "iterations", None))
    if not isinstance(iterations, Sequence) or isinstance(iterations, str) \
            or len(iterations) == 0:
        got = "none" if iterations is None else f"{type(iterations).__name__} {iterations!r}"
        raise RegressorOutputError(
            f"{who}: the regressor's output keeps no iterations (got {got}; expected "
            "RegressorOutput.iterations, one flat parameter vector [rot6d (6J), betas (K), "
            "camera (3)] per refinement iteration, as IEFHead returns them)")
    batch, num_betas = params.betas.shape
    width = 6 * num_joints + num_betas + 3
    for t, vector in enumerate(iterations):
        if not isinstance(vector, torch.Tensor) or tuple(vector.shape) != (batch, width):
            got = tuple(vector.shape) if isinstance(vector, torch.Tensor) else _describe(vector)
            raise RegressorOutputError(
                f"{who}: the regressor output's iterations[{t}] must be a flat parameter "
                f"vector (B, 6J + K + 3) = ({batch}, {width}) (IEFHead's layout), got {got}")
    last = iterations[-1][:, 6 * num_joints:6 * num_joints + num_betas].detach()
    if not torch.equal(last, params.betas.detach()):
        raise RegressorOutputError(
            f"{who}: the regressor output's last iteration is not its final estimate (its "
            "betas differ), so its iterations are not in IEFHead's layout [rot6d (6J), "
            "betas (K), camera (3)]")
    return [_interleaved(vector, num_joints, params.rot6d_layout) for vector in iterations]


def _interleaved(vector: torch.Tensor, num_joints: int, layout: str) -> torch.Tensor:
    """A flat ``[rot6d (6J), betas, camera]`` vector with its 6D in ``"interleaved"``.

    ``"columns"`` holds ``R``'s first two columns one after the other,
    ``(R00, R10, R20, R01, R11, R21)``; ``"interleaved"`` the same six entries row by
    row, ``(R00, R01, R10, R11, R20, R21)`` (:mod:`kornia_tpose.geometry.rotations`).
    """
    if layout == "interleaved":
        return vector
    j6 = 6 * num_joints
    rot6d = vector[:, :j6].reshape(-1, num_joints, 2, 3).transpose(-1, -2)
    return torch.cat([rot6d.reshape(-1, j6), vector[:, j6:]], dim=1)


def _same_batch(a: torch.Tensor, b: torch.Tensor, name_a: str, name_b: str) -> None:
    if a.shape[0] != b.shape[0]:
        raise ShapeError(f"regressor output: {name_b!r} has batch size {b.shape[0]}, "
                         f"{name_a!r} {a.shape[0]}")


class NamedOutputs(nn.Module):
    """Name the parts of a network that returns a tuple (SPIN's ``hmr``).

    Args:
        network: the network; its forward returns a tuple or list.
        names: one name per returned item, e.g. SPIN's
            ``("pred_rotmat", "pred_betas", "pred_camera")``.

    Raises:
        ValueError: when ``names`` is empty, holds a repeated name or one that is not a
            non-empty string.

    Example:
        >>> class Tuple(torch.nn.Module):
        ...     def forward(self, x):
        ...         return x, 2 * x
        >>> sorted(NamedOutputs(Tuple(), ("a", "b"))(torch.ones(1)))
        ['a', 'b']
    """

    def __init__(self, network: nn.Module, names: Sequence[str]) -> None:
        super().__init__()
        names = tuple(names)
        if not names or len(set(names)) != len(names) or not all(
                isinstance(n, str) and n for n in names):
            raise ValueError(f"names: expected distinct non-empty names, got {names!r}")
        self.network = network
        self.names = names

    def forward(self, *inputs: torch.Tensor) -> dict[str, torch.Tensor]:
        """Run the network and return ``{name: item}``.

        Args:
            inputs: the network's positional inputs, passed as they are.

        Returns:
            The returned items by name, in the order of ``names``.

        Raises:
            RegressorOutputError: when the network returns no tuple or list, or one of
                another length than ``names``.
        """
        items = self.network(*inputs)
        if not isinstance(items, (tuple, list)) or len(items) != len(self.names):
            got = f"{len(items)} items" if isinstance(items, (tuple, list)) else _describe(items)
            raise RegressorOutputError(
                f"network: expected a tuple of {len(self.names)} items "
                f"{list(self.names)}, got {got}")
        return dict(zip(self.names, items))
