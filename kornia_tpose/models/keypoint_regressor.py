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

from kornia_tpose.core.check import (
    ShapeError,
    check_floating,
    check_module_input,
    check_range,
    check_shape,
)
from kornia_tpose.models.regressor import IEFHead, MeanParameters, RegressorOutput

__all__ = ["KeypointRegressor"]


class KeypointRegressor(nn.Module):
    """2D keypoints ``(B, K, 2)`` with confidences ``(B, K)`` to body parameters.

    Missing keypoints (confidence 0) are zeroed before the embedding, so the network
    sees the confidence and never the placeholder coordinates.

    The options from ``num_joints`` on are keyword-only; they are those of the
    :class:`~kornia_tpose.models.regressor.IEFHead` that decodes the parameters.

    Args:
        num_keypoints: ``K``.
        embed_dim: width of the keypoint embedding (two hidden layers of this width).
        image_backbone: optional module mapping images ``(B, C, H, W)`` to
            ``(B, D)`` features (``feature_dim`` attribute), concatenated with the
            embedding; ``forward`` then needs ``images``.
        num_joints: ``J``, the number of rotations regressed, the global orientation
            included (24 for SMPL).
        num_betas: The number of shape coefficients regressed (``>= 0``).
        iterations: the number of error-feedback refinement steps of the head, with
            shared weights (``>= 1``; 3 in HMR and TexturePose); every step's vector
            is kept in the output's ``iterations``.
        hidden: the width of the head's two hidden layers (default 512 here; HMR: 1024).
        dropout: the drop probability of the dropout after each hidden layer of the
            head (active in training mode only; default 0.1 here; HMR: 0.5).
        mean: the parameters the refinement starts from: ``rotmats`` ``(J, 3, 3)``,
            ``betas`` ``(num_betas,)`` and ``camera`` ``(3,)`` ``(s, tx, ty)`` in the
            ``"paper"`` convention (stored as float32); when ``None``,
            ``MeanParameters.default(num_joints, num_betas)``: the rest pose upright
            facing the camera, zero betas, camera ``(0.9, 0, 0)``.
        init_gain: the Xavier-uniform gain of the weights of the head's three output
            layers (pose, betas, camera), whose biases start at zero (HMR: 0.01);
            with ``0`` the weights are zero too and the untrained head outputs exactly
            ``mean``.

    Raises:
        ValueError: when ``num_keypoints`` or ``embed_dim`` is below 1, the
            ``image_backbone`` has no ``feature_dim`` attribute, or ``num_joints`` or
            ``iterations`` is below 1 or ``num_betas`` below 0.
        ShapeError: when ``mean``'s tensors are not ``(J, 3, 3)``, ``(num_betas,)``
            and ``(3,)``.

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
        self.image_dim = int(image_dim)
        self.head = IEFHead(embed_dim + int(image_dim), num_joints=num_joints,
                            num_betas=num_betas, iterations=iterations, hidden=hidden,
                            dropout=dropout, mean=mean, init_gain=init_gain)

    def forward(
        self, keypoints: torch.Tensor, confidence: torch.Tensor,
        images: torch.Tensor | None = None,
    ) -> RegressorOutput:
        """Regress parameters from normalised ``keypoints`` and their ``confidence``.

        Args:
            keypoints: ``(B, K, 2)`` floating-point keypoints in normalised image
                coordinates (``-1``/``+1`` the image edges), of the network's dtype and
                device. Those of confidence ``0`` may hold anything (NaN included):
                they are replaced by zero.
            confidence: ``(B, K)`` finite confidences ``>= 0`` (``0``: missing) of
                ``keypoints``' dtype and device; the network sees
                ``keypoints * confidence`` and ``confidence``.
            images: ``(B, C, H, W)`` floating-point images for the
                ``image_backbone``, ``B`` that of ``keypoints``, of the backbone's
                dtype and device; required with one, refused without.

        Returns:
            The head's :class:`~kornia_tpose.models.regressor.RegressorOutput`.

        Raises:
            TypeError: when ``keypoints``, ``confidence`` or ``images`` is not floating
                point, ``confidence`` not of ``keypoints``' dtype, or ``keypoints``,
                ``confidence`` or ``images`` not of the network's dtype (outside
                ``torch.autocast``) and device.
            ShapeError: when ``keypoints`` is not ``(B, K, 2)``, ``confidence`` not
                ``(B, K)``, ``images`` not ``(B, C, H, W)``, or the image backbone
                does not return ``(B, feature_dim)`` features.
            ValueError: when ``images`` is missing with an image backbone, or given
                without one.
            ValueCheckError: when ``confidence`` holds negative, NaN or infinite
                values (a value check, see :mod:`kornia_tpose.core.check`), or the
                head's rotations are degenerate (see
                :func:`~kornia_tpose.models.regressor.decode_parameters`).
        """
        check_floating(keypoints, "keypoints")
        dims = check_shape(keypoints, ["B", self.num_keypoints, 2], "keypoints")
        check_floating(confidence, "confidence", keypoints.dtype)
        check_shape(confidence, ["B", self.num_keypoints], "confidence", dims)
        check_module_input(keypoints, self.embed, "keypoints")
        check_module_input(confidence, self.embed, "confidence")
        if self.image_backbone is not None:
            if images is None:
                raise ValueError("images: required by the image backbone, got None")
            check_floating(images, "images")
            check_shape(images, ["B", "C", "H", "W"], "images", dims)
            check_module_input(images, self.image_backbone, "images")
        elif images is not None:
            raise ValueError("images: this KeypointRegressor has no image backbone; "
                             "pass images=None")
        # Value check: a negative confidence would count as missing below, yet reach
        # the network as an input (as keypoint_loss, refused).
        check_range(confidence, "confidence", 0.0, None)
        c = confidence[..., None]
        # Selected, not multiplied: a missing keypoint (confidence 0) may hold anything,
        # NaN included, and reaches nothing.
        weighted = torch.where(c > 0, keypoints * c, 0.0)
        features = self.embed(torch.cat([weighted, c], -1).flatten(1))
        if self.image_backbone is not None:
            image_features = self.image_backbone(images)
            if (not isinstance(image_features, torch.Tensor)
                    or tuple(image_features.shape) != (dims["B"], self.image_dim)):
                got = (tuple(image_features.shape) if isinstance(image_features, torch.Tensor)
                       else type(image_features).__name__)
                raise ShapeError(
                    f"image_backbone: expected features of shape (B={dims['B']}, "
                    f"{self.image_dim}) (its feature_dim) for images of shape "
                    f"{tuple(images.shape)}, got {got}"
                )
            features = torch.cat([features, image_features], 1)
        return self.head(features)
