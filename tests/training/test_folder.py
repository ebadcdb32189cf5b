import json

import cv2
import numpy as np
import pytest
import torch

from kornia_tpose.training.folder import load_folder


def _write(root, entries, size=(20, 40)):
    (root / "images").mkdir(parents=True, exist_ok=True)
    for e in entries:
        cv2.imwrite(str(root / e["image"]), np.zeros((*size, 3), np.uint8))
    (root / "annotations.json").write_text(json.dumps(entries))


def test_convention_pixel_keypoints_become_normalised(tmp_path):
    # a 40 x 20 (W x H) image: pixel centre (0, 0) -> (-1 + 1/40, -1 + 1/20);
    # the far corner (W - 0.5, H - 0.5) -> (1, 1)
    entry = {"image": "images/a.png", "group": 3, "frame": 1,
             "keypoints": [[0.0, 0.0, 1.0], [39.5, 19.5, 0.5]]}
    _write(tmp_path, [entry])
    data = load_folder(tmp_path, image_size=16)
    assert data.images.shape == (1, 3, 16, 16)
    torch.testing.assert_close(data.keypoints[0],
                               torch.tensor([[-1 + 1 / 40, -1 + 1 / 20], [1.0, 1.0]]))
    assert data.confidence.tolist() == [[1.0, 0.5]]
    assert data.group.tolist() == [3] and data.frame.tolist() == [1]
    assert data.joints3d is None


def test_bad_folders(tmp_path):
    with pytest.raises(FileNotFoundError, match="annotations.json"):
        load_folder(tmp_path)
    _write(tmp_path, [{"image": "images/a.png", "group": 0}])
    with pytest.raises(ValueError, match="entry 0 lacks"):
        load_folder(tmp_path)
    _write(tmp_path, [{"image": "images/a.png", "group": 0, "keypoints": [[1.0, 2.0]]}])
    with pytest.raises(ValueError, match="keypoints must be"):
        load_folder(tmp_path)
    (tmp_path / "annotations.json").write_text(json.dumps(
        [{"image": "images/missing.png", "group": 0, "keypoints": [[1.0, 2.0, 1.0]]}]))
    with pytest.raises(FileNotFoundError, match="cannot read"):
        load_folder(tmp_path)
