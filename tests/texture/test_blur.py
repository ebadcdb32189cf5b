"""blur_images against OpenCV's Gaussian blur (an independent implementation)."""

import cv2
import numpy as np
import pytest
import torch

from kornia_tpose.core.check import ShapeError
from kornia_tpose.texture import blur_images


@pytest.mark.parametrize("sigma", [0.5, 1.0, 1.5, 2.3])
def test_blur_equals_opencv_gaussian_blur_with_reflected_borders(sigma):
    g = torch.Generator().manual_seed(0)
    images = torch.rand(2, 3, 17, 23, generator=g)
    out = blur_images(images, sigma)
    size = 2 * int(np.ceil(2 * sigma)) + 1  # the documented +-2 sigma span
    for b in range(2):
        hwc = images[b].permute(1, 2, 0).numpy()
        ref = cv2.GaussianBlur(hwc, (size, size), sigmaX=sigma, sigmaY=sigma,
                               borderType=cv2.BORDER_REFLECT_101)
        np.testing.assert_allclose(out[b].permute(1, 2, 0).numpy(), ref, atol=2e-6)


def test_zero_sigma_returns_the_images_themselves():
    images = torch.rand(1, 3, 8, 8)
    assert blur_images(images, 0.0) is images


def test_blur_keeps_dtype_and_gradient():
    images = torch.rand(1, 3, 9, 9, dtype=torch.float64, requires_grad=True)
    out = blur_images(images, 1.0)
    assert out.dtype == torch.float64
    out.sum().backward()
    assert images.grad is not None and torch.isfinite(images.grad).all()


@pytest.mark.parametrize("sigma", [-1.0, float("nan"), float("inf"), True, "1"])
def test_bad_sigma_is_refused_by_name(sigma):
    with pytest.raises(ValueError, match="sigma"):
        blur_images(torch.rand(1, 3, 8, 8), sigma)


def test_bad_images_are_refused_by_name():
    with pytest.raises(ValueError, match="images"):
        blur_images(torch.rand(3, 8, 8), 1.0)
    with pytest.raises(TypeError, match="images"):
        blur_images(torch.zeros(1, 3, 8, 8, dtype=torch.int64), 1.0)


@pytest.mark.parametrize("shape", [(1, 1, 0, 4), (1, 1, 4, 0), (2, 3, 0, 0)])
@pytest.mark.parametrize("sigma", [0.0, 1.0])
def test_images_without_a_row_or_column_are_refused_by_name(shape, sigma):
    # the reproducer: (1, 1, 0, 4) with sigma 1 crashed in torch's padding
    with pytest.raises(ShapeError, match=r"^images: expected images of at least one pixel, "
                       rf"\(B, C, H >= 1, W >= 1\), got \({', '.join(map(str, shape))}\)"):
        blur_images(torch.zeros(shape), sigma)


def test_images_without_a_channel_or_sample_give_empty_images():
    # no channel: nothing to blur (the filter crashed on the empty input); no sample: as before
    for shape in ((2, 0, 5, 6), (0, 3, 5, 6)):
        images = torch.zeros(shape, requires_grad=True)
        out = blur_images(images, 1.5)
        assert out.shape == shape and out.dtype == images.dtype and out.requires_grad
