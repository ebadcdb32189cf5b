"""Feature extractors for :class:`~kornia_tpose.models.PoseRegressor`.

Any module returning ``(B, D)`` features and exposing ``feature_dim`` fits. Two are
provided: a small convolutional network that trains on a CPU in minutes, and
torchvision's ResNet-50 (HMR's backbone) when torchvision is installed.
"""

from __future__ import annotations

import importlib.util

import torch
from torch import nn

from kornia_tpose.core.check import check_floating, check_module_input, check_shape

__all__ = ["SmallConvBackbone", "resnet50_backbone"]


class SmallConvBackbone(nn.Module):
    """Strided 3x3 convolutions with GroupNorm, global average pooling and a linear map.

    Each of ``depth`` stages halves the resolution and doubles the width (from
    ``width``); GroupNorm rather than BatchNorm keeps it well-behaved with the small
    grouped batches of TexturePose training.

    Args:
        in_channels: image channels.
        width: channels of the first stage.
        depth: number of stride-2 stages.
        feature_dim: length of the output feature vector.

    Raises:
        ValueError: when a size is below 1.

    Example:
        >>> import torch
        >>> SmallConvBackbone(feature_dim=32)(torch.rand(2, 3, 64, 64)).shape
        torch.Size([2, 32])
    """

    def __init__(
        self, in_channels: int = 3, width: int = 16, depth: int = 4, feature_dim: int = 256
    ) -> None:
        super().__init__()
        if min(in_channels, width, depth, feature_dim) < 1:
            raise ValueError(
                "SmallConvBackbone: in_channels, width, depth and feature_dim must be >= 1, "
                f"got {in_channels}, {width}, {depth}, {feature_dim}"
            )
        layers: list[nn.Module] = []
        channels = in_channels
        for stage in range(depth):
            out = width * 2**stage
            layers += [
                nn.Conv2d(channels, out, 3, stride=2, padding=1, bias=False),
                nn.GroupNorm(min(8, out), out),
                nn.ReLU(inplace=True),
                nn.Conv2d(out, out, 3, padding=1, bias=False),
                nn.GroupNorm(min(8, out), out),
                nn.ReLU(inplace=True),
            ]
            channels = out
        self.in_channels = in_channels
        self.features = nn.Sequential(*layers)
        self.project = nn.Linear(channels, feature_dim)
        self.feature_dim = feature_dim

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        """Map ``images`` ``(B, C, H, W)`` to features ``(B, feature_dim)``.

        Args:
            images: ``(B, in_channels, H, W)`` floating-point images, of the network's
                dtype and device.

        Returns:
            ``(B, feature_dim)`` features.

        Raises:
            TypeError: when ``images`` is not floating point, or not of the network's
                dtype (outside ``torch.autocast``) and device.
            ShapeError: when ``images`` is not ``(B, in_channels, H, W)``.
        """
        check_floating(images, "images")
        check_shape(images, ["B", self.in_channels, "H", "W"], "images")
        check_module_input(images, self, "images")
        return self.project(self.features(images).mean(dim=(2, 3)))


class _TorchvisionFeatures(nn.Module):
    """A torchvision classifier with its final layer removed."""

    def __init__(self, net: nn.Module, feature_dim: int) -> None:
        super().__init__()
        self.net = net
        self.feature_dim = feature_dim

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        check_floating(images, "images")
        check_shape(images, ["B", 3, "H", "W"], "images")
        check_module_input(images, self, "images")
        return self.net(images)


def resnet50_backbone(weights: str | None = None) -> nn.Module:
    """Torchvision's ResNet-50 without its classifier: images to ``(B, 2048)`` features.

    Args:
        weights: passed to ``torchvision.models.resnet50`` (e.g. ``"IMAGENET1K_V2"``,
            which torchvision downloads); ``None`` for random initialisation.

    Raises:
        ImportError: when torchvision is not installed (it is optional).
    """
    if importlib.util.find_spec("torchvision") is None:
        raise ImportError(
            "resnet50_backbone needs torchvision, which is not installed; install it with "
            "`pip install torchvision` (matching your torch build) or use SmallConvBackbone"
        )
    import torchvision

    net = torchvision.models.resnet50(weights=weights)
    net.fc = nn.Identity()
    return _TorchvisionFeatures(net, 2048)
