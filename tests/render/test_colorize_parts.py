"""colorize_parts: every integer dtype, empty images and the errors on bad labels."""

import pytest
import torch

from kornia_tpose.core.check import ShapeError
from kornia_tpose.render import colorize_parts
from kornia_tpose.render.io import PART_COLORS


def _colour_loop(labels):
    """The (3, H, W) image, pixel by pixel from PART_COLORS."""
    h, w = labels.shape
    out = torch.zeros(3, h, w)
    for y in range(h):
        for x in range(w):
            for c in range(3):
                out[c, y, x] = PART_COLORS[int(labels[y, x])][c]
    return out


@pytest.mark.parametrize("dtype", [torch.uint8, torch.int8, torch.int16, torch.int32,
                                   torch.int64])
def test_every_integer_dtype_gives_the_palette_colours(dtype):
    # a uint8 index tensor would be taken as a mask: every dtype must index the palette
    labels = torch.randint(0, len(PART_COLORS), (5, 7), generator=torch.Generator()
                           .manual_seed(0))
    labels[0, :len(PART_COLORS)] = torch.arange(len(PART_COLORS))  # every part occurs
    image = colorize_parts(labels.to(dtype))
    assert image.dtype == torch.float32 and image.shape == (3, 5, 7)
    assert torch.equal(image, _colour_loop(labels))


@pytest.mark.parametrize("shape", [(0, 4), (3, 0), (0, 0)])
@pytest.mark.parametrize("dtype", [torch.int64, torch.uint8])
def test_an_empty_image_gives_an_empty_image(shape, dtype):
    image = colorize_parts(torch.zeros(shape, dtype=dtype))
    assert image.shape == (3, *shape) and image.dtype == torch.float32


@pytest.mark.parametrize("dtype", [torch.bool, torch.float32, torch.float64,
                                   torch.complex64])
def test_labels_that_are_not_integers_are_refused(dtype):
    labels = torch.zeros(2, 3, dtype=dtype)
    with pytest.raises(TypeError, match=rf"^labels: expected an integer tensor of part ids "
                                        rf"in \[0, 6\], got {dtype}$"):
        colorize_parts(labels)
    with pytest.raises(TypeError, match="^labels: expected an integer tensor"):
        colorize_parts(torch.zeros(0, 4, dtype=dtype))  # empty too


@pytest.mark.parametrize(("values", "span"), [([0, -1, 3], r"\[-1, 3\]"),
                                              ([0, 7, 2], r"\[0, 7\]"),
                                              ([200, 3, 1], r"\[1, 200\]")])
def test_part_ids_out_of_range_are_refused_with_what_came(values, span):
    labels = torch.tensor([values])
    with pytest.raises(ValueError, match=rf"^labels: expected part ids in \[0, 6\], got "
                                         rf"values in {span}$"):
        colorize_parts(labels)
    if min(values) >= 0:  # uint8 labels the same (no wrap-around)
        with pytest.raises(ValueError, match=rf"got values in {span}$"):
            colorize_parts(labels.to(torch.uint8))


def test_not_a_tensor_or_not_two_dimensional():
    with pytest.raises(TypeError, match="^labels: expected a torch.Tensor, got list"):
        colorize_parts([[0, 1]])
    with pytest.raises(ShapeError, match=r"^labels: expected shape \(H, W\), got \(1, 2, 2\)"):
        colorize_parts(torch.zeros(1, 2, 2, dtype=torch.int64))
