"""What the rest of the library needs from a body model: the :class:`BodyModel` protocol.

:class:`~kornia_tpose.body.smpl.SMPL` and
:class:`~kornia_tpose.body.anny.AnnyBody` satisfy it, and so does any user model with
the same members (structural typing: no base class to inherit). The fitting and the
training take any :class:`BodyModel` and check it with :func:`check_body_model`.
"""

from __future__ import annotations

import hashlib
from typing import Protocol, runtime_checkable

import torch

from kornia_tpose.body.output import BodyOutput
from kornia_tpose.body.pose import PoseType
from kornia_tpose.geometry.rotations import Rot6dLayout

__all__ = ["FINGERPRINT_ARRAYS", "BodyModel", "body_identity", "check_body_model"]


@runtime_checkable
class BodyModel(Protocol):
    """A posable, shapeable body mesh with a kinematic tree.

    Attributes:
        num_joints: ``J``, the joints of the kinematic tree (24 for SMPL), root first.
        num_betas: ``K``, the shape coefficients the model takes.
        faces: ``(F, 3)`` int64 triangles, counter-clockwise seen from outside.
        parents: ``(J,)`` int64, ``parents[j] < j`` for every non-root joint
            (``-1`` for the root).
        joint_regressor_names: the extra joint regressors :meth:`regress_joints` knows.
    """

    num_joints: int
    num_betas: int
    faces: torch.Tensor
    parents: torch.Tensor

    @property
    def joint_regressor_names(self) -> list[str]:
        """The names :meth:`regress_joints` accepts."""
        ...

    def regress_joints(self, vertices: torch.Tensor, regressor_name: str) -> torch.Tensor:
        """``(B, M, 3)`` joints of the named regressor from ``(B, N, 3)`` vertices.

        Args:
            vertices: ``(B, N, 3)`` vertices of the body's mesh.
            regressor_name: the name of one of the body's joint regressors.

        Returns:
            ``(B, M, 3)`` joints, ``M`` the regressor's number of rows.
        """
        ...

    def __call__(
        self,
        *,
        pose: torch.Tensor,
        betas: torch.Tensor | None = None,
        transl: torch.Tensor | None = None,
        pose_type: PoseType = "axis_angle",
        rot6d_layout: Rot6dLayout = "interleaved",
    ) -> BodyOutput:
        """Pose and shape the body (the global orientation is ``pose[:, 0]``)."""
        ...


_MEMBERS = ("num_joints", "num_betas", "faces", "parents", "joint_regressor_names",
            "regress_joints")


def check_body_model(body: object, name: str = "body") -> None:
    """Raise a ``TypeError`` naming what ``body`` lacks to be a :class:`BodyModel`.

    A structural check of the members' presence only (their signatures and the
    outputs are not checked).

    Args:
        body: the object to check.
        name: the argument's name, used in the message.

    Raises:
        TypeError: when ``body`` lacks one of the protocol's members or is not
            callable.

    Example:
        >>> try:
        ...     check_body_model(object())
        ... except TypeError as error:
        ...     print(str(error)[:69])
        body: expected a body model (kornia_tpose.body.BodyModel), got object
    """
    missing = [member for member in _MEMBERS if not hasattr(body, member)]
    if not callable(body):
        missing.append("__call__")
    if missing:
        raise TypeError(f"{name}: expected a body model (kornia_tpose.body.BodyModel), got "
                        f"{type(body).__name__} without {', '.join(missing)}")


#: The body's arrays the fingerprint of :func:`body_identity` hashes, when it has them.
FINGERPRINT_ARRAYS = ("v_template", "shapedirs", "faces", "parents")


def body_identity(body: BodyModel) -> dict:
    """A compact identity of ``body``: what a checkpoint records of the body it trained with.

    ``{"kind", "num_vertices", "num_joints", "num_betas", "fingerprint"}``: the body's
    class name, its sizes (``num_vertices`` is ``None`` for a body without one) and the
    first 16 hex digits of a SHA-256 of the arrays that make the mesh: the template
    vertices ``v_template``, the shape directions ``shapedirs`` (the first
    ``num_betas``, as the body holds them), the ``faces`` and the ``parents`` (those of
    them the body has; a user's :class:`~kornia_tpose.body.protocol.BodyModel` may lack
    the first two). Each array goes in with its name and shape, its floating values
    rounded to float32 (little-endian) and its integers as int64, so that the
    fingerprint is the same on every run and device and for float32 and float64 bodies
    of the same model file; a half-precision body gets another one.

    Args:
        body: the body model.

    Returns:
        The identity, a dict of JSON-serialisable values.

    Example:
        >>> from kornia_tpose.body.synthetic import synthetic_smpl
        >>> same = body_identity(synthetic_smpl()) == body_identity(
        ...     synthetic_smpl(dtype=torch.float64))
        >>> other = body_identity(synthetic_smpl(gender="male"))["fingerprint"]
        >>> same, other == body_identity(synthetic_smpl())["fingerprint"]
        (True, False)
    """
    digest = hashlib.sha256()
    for name in FINGERPRINT_ARRAYS:
        value = getattr(body, name, None)
        if not isinstance(value, torch.Tensor):
            continue
        value = value.detach().to("cpu")
        if value.is_floating_point():
            array = value.to(torch.float32).contiguous().numpy().astype("<f4", copy=False)
        else:
            array = value.to(torch.int64).contiguous().numpy().astype("<i8", copy=False)
        digest.update(f"{name}{tuple(array.shape)}".encode())
        digest.update(array.tobytes())
    vertices = getattr(body, "num_vertices", None)
    return {"kind": type(body).__name__,
            "num_vertices": None if vertices is None else int(vertices),
            "num_joints": int(body.num_joints), "num_betas": int(body.num_betas),
            "fingerprint": digest.hexdigest()[:16]}
