"""The output of every body model of the library."""

from __future__ import annotations

from dataclasses import dataclass

import torch

from kornia_tpose.core.display import dataclass_repr

__all__ = ["BodyOutput"]


@dataclass
class BodyOutput:
    """What a body model's forward pass returns.

    Attributes:
        vertices: ``(B, N, 3)`` posed vertices, in the frame set by the global
            orientation and translation (metres).
        joints: ``(B, J, 3)`` posed joints of the model's kinematic tree (24 for SMPL),
            followed by its vertex joints when it has some (SMPL's ``vertex_joints``,
            smplx's 45 joints), in the same frame as ``vertices``.
        canonical_vertices: ``(B, N, 3)`` the vertices with the body pose and shape
            applied but **without** the global orientation and translation (the root
            joint stays where the shaped rest pose puts it). What the multi-view
            mesh-consistency loss compares.
        canonical_joints: ``(B, J, 3)`` the joints in the same canonical frame.
        rotmats: ``(B, J, 3, 3)`` the per-joint rotation matrices used, relative to the
            parent (index 0 is the global orientation).
        betas: ``(B, K)`` the shape coefficients used (zero-padded to the model's count).

    Convention:
        Every tensor field is contiguous (pinned by the body models' tests): the
        fields that come straight from the inputs (``rotmats`` from a rotation-matrix
        pose, ``betas``) are made so when they are not, as expanded or transposed
        inputs can be.
    """

    __repr__ = dataclass_repr

    vertices: torch.Tensor
    joints: torch.Tensor
    canonical_vertices: torch.Tensor
    canonical_joints: torch.Tensor
    rotmats: torch.Tensor
    betas: torch.Tensor

    def __post_init__(self) -> None:
        self.rotmats = self.rotmats.contiguous()
        self.betas = self.betas.contiguous()
