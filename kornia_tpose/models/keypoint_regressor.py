"""A regressor from 2D keypoints (and optionally image features) to body parameters.

HMR regresses the body from pixels alone. Many practical pipelines instead start from
a 2D keypoint detector and *lift* its detections to a 3D body; texture consistency
supervises such a network just as well, since the losses only see its output. This
one embeds the keypoints and confidences with an MLP, optionally concatenates the
features of an image backbone, and decodes the parameters with the same
:class:`~kornia_tpose.models.IEFHead` as :class:`~kornia_tpose.models.PoseRegressor`.
It trains on a CPU in minutes, which is what the benchmarks use it for.
"""

from __future__ import annotations

import torch
from torch import nn

from kornia_tpose.core.check import check_floating, check_module_input, check_shape
from kornia_tpose.models.regressor import IEFHead, MeanParameters, RegressorOutput

__all__ = ["KeypointRegressor"]


class KeypointRegressor(nn.Module):
    """2D keypoints ``(B, K, 2)`` with confidences ``(B, K)`` to body parameters.

    Missing keypoints (confidence 0) are zeroed before the embedding, so the network
    sees the confidence and never the placeholder coordinates.

    Args:
        num_keypoints: ``K``.
        embed_dim: width of the keypoint embedding (two hidden layers of this width).
        image_backbone: optional module mapping images ``(B, C, H, W)`` to
            ``(B, D)`` features (``feature_dim`` attribute), concatenated with the
            embedding; ``forward`` then needs ``images``.
        **head: the head's options, ``num_joints``, ``num_betas``, ``iterations``,
            ``hidden``, ``dropout``, ``mean`` and ``init_gain`` as in
            :class:`~kornia_tpose.models.regressor.IEFHead`.

    Example:
        >>> import torch
        >>> net = KeypointRegressor(24, embed_dim=64, hidden=128)
        >>> out = net(torch.zeros(2, 24, 2), torch.ones(2, 24))
        >>> out.rot6d.shape, out.betas.shape, out.camera.shape
        (torch.Size([2, 24, 6]), torch.Size([2, 10]), torch.Size([2, 3]))
    """

    def __init__(
        self,
        num_keypoints: int,
        embed_dim: int = 512,
        image_backbone: nn.Module | None = None,
        *,
        num_joints: int = 24,
        num_betas: int = 10,
        iterations: int = 3,
        hidden: int = 512,
        dropout: float = 0.1,
        mean: MeanParameters | None = None,
        init_gain: float = 0.01,
    ) -> None:
        super().__init__()
        if num_keypoints < 1 or embed_dim < 1:
            raise ValueError("KeypointRegressor: num_keypoints and embed_dim must be >= 1, "
                             f"got {num_keypoints} and {embed_dim}")
        image_dim = 0
        if image_backbone is not None:
            image_dim = getattr(image_backbone, "feature_dim", None)
            if image_dim is None:
                raise ValueError("image_backbone: expected a `feature_dim` attribute")
        self.num_keypoints = num_keypoints
        self.embed = nn.Sequential(
            nn.Linear(3 * num_keypoints, embed_dim), nn.ReLU(inplace=True),
            nn.Linear(embed_dim, embed_dim), nn.ReLU(inplace=True),
        )
        self.image_backbone = image_backbone
        self.head = IEFHead(embed_dim + int(image_dim), num_joints=num_joints,
                            num_betas=num_betas, iterations=iterations, hidden=hidden,
                            dropout=dropout, mean=mean, init_gain=init_gain)

    def forward(
        self, keypoints: torch.Tensor, confidence: torch.Tensor,
        images: torch.Tensor | None = None,
    ) -> RegressorOutput:
        """Regress parameters from normalised ``keypoints`` and their ``confidence``."""
        check_floating(keypoints, "keypoints")
        dims = check_shape(keypoints, ["B", self.num_keypoints, 2], "keypoints")
        check_floating(confidence, "confidence", keypoints.dtype)
        check_shape(confidence, ["B", self.num_keypoints], "confidence", dims)
        check_module_input(keypoints, self.embed, "keypoints")
        c = confidence[..., None]
        # Selected, not multiplied: a missing keypoint (confidence 0) may hold anything,
        # NaN included, and reaches nothing.
        weighted = torch.where(c > 0, keypoints * c, 0.0)
        features = self.embed(torch.cat([weighted, c], -1).flatten(1))
        if self.image_backbone is not None:
            if images is None:
                raise ValueError("images: required by the image backbone, got None")
            features = torch.cat([features, self.image_backbone(images)], 1)
        elif images is not None:
            raise ValueError("images: this KeypointRegressor has no image backbone; "
                             "pass images=None")
        return self.head(features)
