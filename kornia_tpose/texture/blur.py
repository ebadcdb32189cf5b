"""The Gaussian blur of the images a texture term samples (a wider basin for its gradient)."""

from __future__ import annotations

import math

import kornia
import torch

from kornia_tpose.core.check import ShapeError, check_floating, check_nonnegative, check_shape

__all__ = ["blur_images"]


def blur_images(images: torch.Tensor, sigma: float) -> torch.Tensor:
    """``images`` blurred by a Gaussian of standard deviation ``sigma`` pixels.

    The texture term's gradient reaches the vertices through the image gradient at
    their projections; at a few pixels per limb that gradient is nonzero only at
    colour edges. Blurring the images it samples widens the basin (the texels still
    sample the same places). The kernel spans ``+-2 sigma`` (odd size
    ``2 ceil(2 sigma) + 1``), with kornia's reflected borders; ``sigma = 0`` returns
    ``images`` itself.

    Args:
        images: ``(B, C, H, W)`` floating images, ``H, W >= 1`` (no channel, ``C = 0``,
            gives empty images).
        sigma: the standard deviation in pixels, ``>= 0``.

    Returns:
        ``(B, C, H, W)``, the same dtype and device.

    Raises:
        TypeError: when ``images`` is not a floating-point tensor.
        ShapeError: when ``images`` is not ``(B, C, H, W)`` or has no row or column
            (``H = 0`` or ``W = 0``).
        ValueError: when ``sigma`` is not a finite number ``>= 0``.

    Example:
        >>> x = torch.zeros(1, 1, 9, 9)
        >>> x[..., 4, 4] = 1.0
        >>> y = blur_images(x, 1.0)
        >>> round(float(y.sum()), 4), bool(y[..., 4, 4] < 1.0)
        (1.0, True)
    """
    check_floating(images, "images")
    check_shape(images, ["B", "C", "H", "W"], "images")
    if images.shape[-2] == 0 or images.shape[-1] == 0:
        raise ShapeError(f"images: expected images of at least one pixel, (B, C, H >= 1, "
                         f"W >= 1), got {tuple(images.shape)}")
    check_nonnegative(sigma, "sigma", "a finite number >= 0 (pixels)")
    if sigma == 0:
        return images
    if images.shape[1] == 0:  # no channel to blur (the filter refuses an empty input)
        return images.clone()
    size = 2 * math.ceil(2 * sigma) + 1
    return kornia.filters.gaussian_blur2d(images, (size, size), (float(sigma), float(sigma)))
