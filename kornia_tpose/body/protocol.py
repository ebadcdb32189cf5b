"""What the rest of the library needs from a body model: the :class:`BodyModel` protocol.

:class:`~kornia_tpose.body.smpl.SMPL` and
:class:`~kornia_tpose.body.anny.AnnyBody` satisfy it, and so does any user model with
the same members (structural typing: no base class to inherit). The fitting and the
training take any :class:`BodyModel` and check it with :func:`check_body_model`.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import torch

from kornia_tpose.body.output import BodyOutput
from kornia_tpose.body.pose import PoseType
from kornia_tpose.geometry.rotations import Rot6dLayout

__all__ = ["BodyModel", "check_body_model"]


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
        """``(B, M, 3)`` joints of the named regressor from ``(B, N, 3)`` vertices."""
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
