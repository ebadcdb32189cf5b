"""The factorised pose and shape discriminator of HMR (Kanazawa et al. 2018, §3.3).

TexturePose (paper §3.4) uses it as the adversarial prior: one score per relative
joint rotation, one for the whole pose and one for the shape. The least-squares GAN
losses that consume its scores live in :mod:`kornia_tpose.losses`.
"""

from __future__ import annotations

import torch
from torch import nn

from kornia_tpose.core.check import (
    ShapeError,
    check_floating,
    check_module_input,
    check_same_device,
    check_shape,
)

__all__ = ["PoseShapeDiscriminator"]


class PoseShapeDiscriminator(nn.Module):
    """Score how plausible relative joint rotations and shape coefficients are.

    The rotation matrices of the non-root joints go through two layers shared by
    all joints (9 -> ``joint_width`` -> ``joint_width``, ReLU); each joint then has its
    own linear output. The concatenated joint embeddings feed a full-pose MLP
    (``pose_hidden`` twice, then 1), and the betas a small shape MLP
    (K -> 10 -> 5 -> 1), as in HMR.

    Args:
        num_joints: number of relative rotations (23 for SMPL: every joint but the root).
        num_betas: number of shape coefficients.
        joint_width: width of the shared per-joint layers (32 in HMR).
        pose_hidden: width of the full-pose layers (1024 in HMR).

    Raises:
        ValueError: when a size is below 1.

    Example:
        >>> import torch
        >>> disc = PoseShapeDiscriminator(pose_hidden=64)
        >>> disc(torch.eye(3).repeat(2, 23, 1, 1), torch.zeros(2, 10)).shape
        torch.Size([2, 25])
    """

    def __init__(
        self,
        num_joints: int = 23,
        num_betas: int = 10,
        joint_width: int = 32,
        pose_hidden: int = 1024,
    ) -> None:
        super().__init__()
        if min(num_joints, num_betas, joint_width, pose_hidden) < 1:
            raise ValueError(
                "PoseShapeDiscriminator: every size must be >= 1, got "
                f"num_joints={num_joints}, num_betas={num_betas}, "
                f"joint_width={joint_width}, pose_hidden={pose_hidden}"
            )
        self.num_joints = num_joints
        self.num_betas = num_betas
        self.joint_embed = nn.Sequential(
            nn.Linear(9, joint_width),
            nn.ReLU(inplace=True),
            nn.Linear(joint_width, joint_width),
            nn.ReLU(inplace=True),
        )
        self.joint_weight = nn.Parameter(torch.empty(num_joints, joint_width))
        self.joint_bias = nn.Parameter(torch.zeros(num_joints))
        nn.init.uniform_(self.joint_weight, -(joint_width**-0.5), joint_width**-0.5)
        self.pose_head = nn.Sequential(
            nn.Linear(num_joints * joint_width, pose_hidden),
            nn.ReLU(inplace=True),
            nn.Linear(pose_hidden, pose_hidden),
            nn.ReLU(inplace=True),
            nn.Linear(pose_hidden, 1),
        )
        self.shape_head = nn.Sequential(
            nn.Linear(num_betas, 10),
            nn.ReLU(inplace=True),
            nn.Linear(10, 5),
            nn.ReLU(inplace=True),
            nn.Linear(5, 1),
        )

    def forward(self, rotmats: torch.Tensor, betas: torch.Tensor) -> torch.Tensor:
        """Score ``rotmats`` ``(B, num_joints, 3, 3)`` and ``betas`` ``(B, num_betas)``.

        Args:
            rotmats: ``(B, num_joints, 3, 3)`` relative rotation matrices (see the
                convention), of the network's dtype and device. Not checked to be
                rotations.
            betas: ``(B, num_betas)`` shape coefficients, of the same dtype and device.

        Returns:
            ``(B, num_joints + 2)`` scores: ``[:, :num_joints]`` one per joint (in
            the order of ``rotmats``), ``[:, num_joints]`` the full pose,
            ``[:, num_joints + 1]`` the shape.

        Convention:
            ``rotmats`` are the rotations **relative to the parent** of every joint
            except the root (``BodyOutput.rotmats[:, 1:]``), acting on column vectors;
            each is flattened row-major before the shared layers.

        Raises:
            TypeError: when ``rotmats`` or ``betas`` is not floating point, or not of
                the network's dtype (outside ``torch.autocast``) and device.
            ShapeError: when ``rotmats`` is not ``(B, num_joints, 3, 3)`` (with its own
                message when the root's rotation is included) or ``betas`` not
                ``(B, num_betas)``.
            ValueError: when ``rotmats`` and ``betas`` are on different devices.
        """
        check_floating(rotmats, "rotmats")
        check_floating(betas, "betas")
        if rotmats.ndim == 4 and rotmats.shape[1] == self.num_joints + 1:
            raise ShapeError(
                f"rotmats: expected shape (B, {self.num_joints}, 3, 3), the rotations of "
                "every joint but the root (BodyOutput.rotmats[:, 1:]), got "
                f"{tuple(rotmats.shape)}: the root's too"
            )
        dims = check_shape(rotmats, ["B", self.num_joints, 3, 3], "rotmats")
        check_shape(betas, ["B", self.num_betas], "betas", dims)
        check_same_device({"rotmats": rotmats, "betas": betas})
        check_module_input(rotmats, self, "rotmats")
        check_module_input(betas, self, "betas")
        embed = self.joint_embed(rotmats.reshape(rotmats.shape[0], self.num_joints, 9))
        per_joint = (embed * self.joint_weight).sum(-1) + self.joint_bias
        full = self.pose_head(embed.flatten(1))
        shape = self.shape_head(betas)
        return torch.cat([per_joint, full, shape], dim=1)
