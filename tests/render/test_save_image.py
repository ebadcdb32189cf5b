"""The library's one image writer and one conversion: float tensors and OpenCV arrays."""

import cv2
import numpy as np
import pytest
import torch

from kornia_tpose.render import encode_image, image_to_uint8, save_image


def test_scale_repeats_pixels(tmp_path):
    image = torch.zeros(3, 2, 3)
    image[0, 0, 0] = 1.0  # red top-left
    path = save_image(tmp_path / "x.png", image, scale=3)
    read = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    assert read.shape == (6, 9, 3)
    assert (read[:3, :3] == [0, 0, 255]).all() and (read[3:, :] == 0).all()
    assert (read[:3, 3:] == 0).all()


def test_uint8_arrays_are_written_as_they_are(tmp_path):
    bgr = np.arange(2 * 3 * 3, dtype=np.uint8).reshape(2, 3, 3)
    read = cv2.imread(str(save_image(tmp_path / "a.png", bgr)), cv2.IMREAD_UNCHANGED)
    np.testing.assert_array_equal(read, bgr)
    assert image_to_uint8(bgr) is bgr
    grey = np.full((2, 2), 7, np.uint8)
    decoded = cv2.imdecode(np.frombuffer(encode_image(grey), np.uint8), cv2.IMREAD_UNCHANGED)
    np.testing.assert_array_equal(decoded, grey)


def test_encode_equals_the_file(tmp_path):
    image = torch.rand(3, 5, 4, generator=torch.Generator().manual_seed(0))
    path = save_image(tmp_path / "b.png", image, scale=2)
    assert path.read_bytes() == encode_image(image, ".png", scale=2)


def test_bad_input():
    with pytest.raises(TypeError, match=r"^image: expected a float tensor or a uint8 array"):
        image_to_uint8(np.zeros((2, 2, 3), np.float32))
    with pytest.raises(TypeError, match=r"^image: expected a float tensor or a uint8 array"):
        image_to_uint8(np.zeros((2, 2, 4), np.uint8))
    for scale in (0, 1.5, True):
        with pytest.raises(ValueError, match=r"^scale: expected an integer >= 1"):
            encode_image(torch.zeros(3, 2, 2), scale=scale)
    with pytest.raises(ValueError, match=r"^path: OpenCV could not write an image to .*\.xyz"):
        save_image("/tmp/never-written.xyz", torch.zeros(3, 2, 2))
