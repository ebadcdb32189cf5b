import json
import os
import warnings

import cv2
import numpy as np
import pytest
import torch

from kornia_tpose.training.data.folder import load_folder, write_folder


def _write(root, entries, size=(20, 40)):
    (root / "images").mkdir(parents=True, exist_ok=True)
    for e in entries:
        if isinstance(e, dict) and isinstance(e.get("image"), str) and \
                e["image"].startswith("images/") and ".." not in e["image"]:
            cv2.imwrite(str(root / e["image"]), np.zeros((*size, 3), np.uint8))
    (root / "annotations.json").write_text(json.dumps(entries))


def _entries(count=2, joints=3, joints3d=False):
    """Valid entries: ``count`` images of 40 x 20, ``joints`` keypoints each."""
    out = []
    for i in range(count):
        entry = {"image": f"images/{i}.png", "group": 0, "frame": i,
                 "keypoints": [[1.0 + j, 2.0, 1.0] for j in range(joints)]}
        if joints3d:
            entry["joints3d"] = [[0.1 * j, 0.2, 3.0] for j in range(joints)]
        out.append(entry)
    return out


def _error(root, error=ValueError, **kwargs):
    with pytest.raises(error) as info:
        load_folder(root, image_size=8, **kwargs)
    message = str(info.value)
    assert "\n" not in message, message
    return message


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


def test_valid_folder_variants(tmp_path):
    # integral floats are integers, frame is optional, ints are numbers, joints3d
    # in every entry, a BOM before the JSON, the body's joint count given
    entries = _entries(joints3d=True)
    entries[0]["group"] = 2.0
    del entries[1]["frame"]
    entries[1]["keypoints"][0] = [3, 4, 0]
    _write(tmp_path, entries)
    index = tmp_path / "annotations.json"
    index.write_bytes(b"\xef\xbb\xbf" + index.read_bytes())
    data = load_folder(tmp_path, image_size=8, num_joints=3)
    assert data.group.tolist() == [2, 0] and data.frame.tolist() == [0, 0]
    assert data.group.dtype == torch.int64
    assert data.joints3d.shape == (2, 3, 3) and data.names == ["images/0.png", "images/1.png"]
    assert data.confidence[1].tolist() == [0.0, 1.0, 1.0]


def test_missing_folder_and_annotations(tmp_path):
    assert "annotations.json" in _error(tmp_path, FileNotFoundError)
    assert "does not exist" in _error(tmp_path / "nope", FileNotFoundError)
    (tmp_path / "file").write_text("x")
    assert "is not a folder" in _error(tmp_path / "file", FileNotFoundError)


@pytest.mark.parametrize("content, expected", [
    ("{}", "got an object"),
    ("[]", "got an empty list"),
    ("3", "got 3"),
    ('"a"', "got the string"),
    ("null", "got null"),
])
def test_not_a_list_of_entries(tmp_path, content, expected):
    _write(tmp_path, [])
    (tmp_path / "annotations.json").write_text(content)
    message = _error(tmp_path)
    assert "annotations.json" in message and "non-empty JSON list" in message
    assert expected in message


@pytest.mark.parametrize("raw, expected", [
    (b'[{"image": "images/\xe9.png"}]', "expected UTF-8 text, got the byte 0xe9"),
    (b"\xff\xfe[\x00]\x00", "expected UTF-8 text, got the byte 0xff"),
    (b'[{"image": "images/0.png",', "invalid JSON at line 1"),
    (b'[{"image": "images/0.png"},]', "invalid JSON at line 1"),
    (b"[\n{'image': 1}]", "invalid JSON at line 2"),
    (b"", "invalid JSON"),
    (b"[" * 100_000, "nested too deeply"),
])
def test_invalid_json_or_utf8(tmp_path, raw, expected):
    _write(tmp_path, [])
    (tmp_path / "annotations.json").write_bytes(raw)
    message = _error(tmp_path)
    assert str(tmp_path / "annotations.json") in message and expected in message


@pytest.mark.parametrize("entry, expected", [
    ([1, 2], "got a list of 2 items"),
    ("images/1.png", "got the string 'images/1.png'"),
    (None, "got null"),
    (7, "got 7"),
])
def test_entry_not_an_object(tmp_path, entry, expected):
    entries = _entries()
    entries[1] = entry
    _write(tmp_path, entries)
    message = _error(tmp_path)
    assert "annotations.json: entry 1: expected an object" in message and expected in message


@pytest.mark.parametrize("field", ["image", "group", "keypoints"])
def test_missing_field(tmp_path, field):
    entries = _entries()
    del entries[1][field]
    _write(tmp_path, entries)
    assert f"annotations.json: entry 1: lacks the field '{field}'" in _error(tmp_path)


@pytest.mark.parametrize("field", ["image", "group", "frame", "keypoints", "joints3d"])
def test_null_field(tmp_path, field):
    entries = _entries(joints3d=True)
    entries[1][field] = None
    _write(tmp_path, entries)
    message = _error(tmp_path)
    assert f"annotations.json: entry 1: field '{field}': expected a value, got null" in message


@pytest.mark.parametrize("field, value, expected", [
    ("group", 0.7, "got 0.7"),          # truncated to 0 before
    ("frame", 1.5, "got 1.5"),
    ("group", -0.5, "got -0.5"),
    ("group", True, "got true"),
    ("frame", False, "got false"),
    ("group", "0", "got the string '0'"),
    ("frame", "1", "got the string '1'"),
    ("group", [0], "got a list of 1 item"),
    ("group", {"id": 0}, "got an object"),
    ("group", float("nan"), "got nan"),
    ("frame", float("inf"), "got inf"),
    ("group", 2**70, "got 1180591620717411303424"),
])
def test_group_and_frame_must_be_integers(tmp_path, field, value, expected):
    entries = _entries()
    entries[1][field] = value
    _write(tmp_path, entries)
    message = _error(tmp_path)
    assert f"annotations.json: entry 1: field '{field}': expected an integer" in message
    assert expected in message


@pytest.mark.parametrize("value, expected", [
    ([[1.0, 2.0]] * 3, "row 0: expected [u, v, c] (3 numbers, a row of keypoints"),
    ([[1.0, 2.0, 1.0], [1.0, 2.0], [1.0, 2.0, 1.0]], "row 1: expected [u, v, c]"),  # ragged
    ([[1.0, 2.0, 1.0, 0.0]] * 3, "got a row of 4 numbers"),
    ([1.0, 2.0, 1.0], "row 0: expected [u, v, c]"),
    ([], "with at least one row, got an empty list"),
    ("1 2 1", "expected a list of keypoints [[u, v, c], ...], got the string"),
    (5, "expected a list of keypoints [[u, v, c], ...], got 5"),
    ({"u": 1}, "got an object"),
    ([[1.0, 2.0, 1.0]] * 2, "expected 3 rows of keypoints [[u, v, c], ...] (as many as entry 0)"),
    ([[1.0, 2.0, 1.0]] * 4, "got 4 rows"),
])
def test_keypoints_shape(tmp_path, value, expected):
    entries = _entries()
    entries[1]["keypoints"] = value
    _write(tmp_path, entries)
    message = _error(tmp_path)
    assert "annotations.json: entry 1: field 'keypoints'" in message
    assert expected in message
    assert "uv" not in message  # speaks of keypoints, not of an internal argument


@pytest.mark.parametrize("joints", [2, 3, 25])
def test_keypoint_count_against_the_body(tmp_path, joints):
    _write(tmp_path, _entries(joints=joints))
    message = _error(tmp_path, num_joints=24)
    assert "annotations.json: entry 0: field 'keypoints'" in message
    assert "expected 24 rows" in message and "the body, which has 24" in message
    assert f"got {joints} rows" in message


def test_keypoint_count_matches_the_body(tmp_path):
    _write(tmp_path, _entries(joints=24))
    assert load_folder(tmp_path, image_size=8, num_joints=24).keypoints.shape == (2, 24, 2)
    with pytest.raises(ValueError, match="num_joints: expected a positive integer"):
        load_folder(tmp_path, num_joints=0)
    with pytest.raises(ValueError, match="image_size: expected a positive integer"):
        load_folder(tmp_path, image_size=0)


@pytest.mark.parametrize("row, column, value, expected", [
    (0, 0, "12", "got the string '12' for u"),
    (2, 1, None, "got null for v"),
    (1, 2, "1", "got the string '1' for c"),
    (1, 2, True, "got true for c"),
    (0, 1, [2.0], "got a list of 1 item for v"),
])
def test_keypoints_must_be_numbers(tmp_path, row, column, value, expected):
    entries = _entries()
    entries[1]["keypoints"][row][column] = value
    _write(tmp_path, entries)
    message = _error(tmp_path)
    assert f"annotations.json: entry 1: field 'keypoints': row {row}" in message
    assert expected in message


@pytest.mark.parametrize("column, value, expected", [
    (0, float("nan"), "expected finite u, v"),
    (1, float("inf"), "expected finite u, v"),
    (0, float("-inf"), "expected finite u, v"),
    (0, 10**400, "expected finite u, v"),          # an integer beyond the float range
    (2, float("nan"), "confidence c that is finite and >= 0"),
    (2, float("inf"), "confidence c that is finite and >= 0"),
    (2, -1.0, "confidence c that is finite and >= 0 (0 for a missing keypoint), got -1.0"),
    (2, -1e-9, "confidence c that is finite and >= 0"),
])
def test_keypoints_non_finite_or_negative(tmp_path, column, value, expected):
    entries = _entries()
    entries[1]["keypoints"][2][column] = value
    _write(tmp_path, entries)
    message = _error(tmp_path)
    assert "annotations.json: entry 1: field 'keypoints': row 2" in message
    assert expected in message


@pytest.mark.parametrize("value, expected", [
    (1e39, "row 0: expected finite u, v (pixels, within float32"),
    (3e38, "expected values within float32 once normalised to the 1 x 1 image"),
])
def test_keypoints_beyond_float32(tmp_path, value, expected):
    entries = _entries()
    entries[1]["keypoints"][0][0] = value
    _write(tmp_path, entries, size=(1, 1))
    message = _error(tmp_path)
    assert "annotations.json: entry 1: field 'keypoints'" in message and expected in message


def test_all_zero_confidences_warn(tmp_path):
    entries = _entries(count=3)
    for kp in entries[1]["keypoints"]:
        kp[2] = 0.0
    _write(tmp_path, entries)
    with pytest.warns(UserWarning, match=r"annotations.json: entry 1 \(images/1.png\).*"
                      "every confidence is 0"):
        data = load_folder(tmp_path, image_size=8)
    assert data.confidence[1].tolist() == [0.0, 0.0, 0.0]
    entries[1]["keypoints"][0][2] = 0.5
    _write(tmp_path, entries)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        load_folder(tmp_path, image_size=8)


@pytest.mark.parametrize("value, expected", [
    ([[0.1, 0.2]] * 3, "row 0: expected [x, y, z]"),
    ([[0.1, 0.2, 3.0], [0.1, 0.2], [0.1, 0.2, 3.0]], "row 1: expected [x, y, z]"),
    ([[0.1, 0.2, 3.0, 1.0]] * 3, "got a row of 4 numbers"),
    ([[0.1, "0.2", 3.0]] * 3, "got the string '0.2' for y"),
    ([[0.1, float("nan"), 3.0]] * 3, "row 0: expected finite x, y, z"),
    ([[0.1, 0.2, float("inf")]] * 3, "row 0: expected finite x, y, z"),
    ([[0.1, 0.2, 1e39]] * 3, "within float32"),
    ([[0.1, 0.2, 3.0]] * 2, "expected 3 rows of 3D joints [[x, y, z], ...] (one per keypoint"),
    ([[0.1, 0.2, 3.0]] * 4, "got 4 rows"),
    ([], "got an empty list"),
    ("joints", "got the string"),
])
def test_joints3d(tmp_path, value, expected):
    entries = _entries(joints3d=True)
    entries[1]["joints3d"] = value
    _write(tmp_path, entries)
    message = _error(tmp_path)
    assert "annotations.json: entry 1: field 'joints3d'" in message and expected in message


@pytest.mark.parametrize("lacking, expected", [
    ([0], "2 entries with it and 1 without (entries 0)"),
    ([0, 2], "1 entries with it and 2 without (entries 0, 2)"),
])
def test_joints3d_in_every_entry_or_none(tmp_path, lacking, expected):
    entries = _entries(count=3, joints3d=True)
    for i in lacking:
        del entries[i]["joints3d"]
    _write(tmp_path, entries)
    message = _error(tmp_path)
    assert "annotations.json: field 'joints3d': expected in every entry or in none" in message
    assert expected in message


def _outside_image(tmp_path):
    outside = tmp_path / "outside.png"
    cv2.imwrite(str(outside), np.zeros((20, 40, 3), np.uint8))
    return outside


@pytest.mark.parametrize("make, expected", [
    (lambda root, out: "../outside.png", "expected a path inside the folder"),
    (lambda root, out: "images/../../outside.png", "expected a path inside the folder"),
    (lambda root, out: str(out), "got the absolute path"),
    (lambda root, out: str(root / "images" / "0.png"), "got the absolute path"),
])
def test_image_paths_stay_inside_the_folder(tmp_path, make, expected):
    root = tmp_path / "data"
    outside = _outside_image(tmp_path)  # a readable image: refused all the same
    entries = _entries()
    _write(root, entries)
    entries[1]["image"] = make(root, outside)
    (root / "annotations.json").write_text(json.dumps(entries))
    message = _error(root)
    assert "annotations.json: entry 1: field 'image'" in message and expected in message


@pytest.mark.skipif(not hasattr(os, "symlink"), reason="needs symbolic links")
def test_symlinks_leading_out_of_the_folder(tmp_path):
    root = tmp_path / "data"
    outside = _outside_image(tmp_path)
    entries = _entries()
    _write(root, entries)
    (root / "images" / "link.png").symlink_to(outside)
    (root / "linked").symlink_to(tmp_path, target_is_directory=True)
    for name in ("images/link.png", "linked/outside.png"):
        entries[1]["image"] = name
        (root / "annotations.json").write_text(json.dumps(entries))
        message = _error(root)
        assert "annotations.json: entry 1: field 'image'" in message
        assert "expected a path inside the folder" in message and str(outside) in message
    # a link that stays inside the folder is fine
    (root / "images" / "inside.png").symlink_to(root / "images" / "0.png")
    entries[1]["image"] = "images/inside.png"
    (root / "annotations.json").write_text(json.dumps(entries))
    assert load_folder(root, image_size=8).names[1] == "images/inside.png"


@pytest.mark.parametrize("content, expected", [
    (None, "no such file"),
    (b"", "an empty file"),
    (b"not an image", "not a PNG, JPEG, BMP, WebP, TIFF or Netpbm image"),
    ("truncated", "not an image OpenCV decodes"),
    ("folder", "is not a file"),
])
def test_images_must_be_readable(tmp_path, capfd, content, expected):
    entries = _entries()
    _write(tmp_path, entries)
    file = tmp_path / "images" / "1.png"
    if content is None:
        file.unlink()
    elif content == "truncated":
        file.write_bytes(file.read_bytes()[:40])
    elif content == "folder":
        file.unlink()
        file.mkdir()
    else:
        file.write_bytes(content)
    capfd.readouterr()
    message = _error(tmp_path, FileNotFoundError if content is None else ValueError)
    assert "annotations.json: entry 1: field 'image': cannot read the image 'images/1.png'" \
        in message and expected in message
    assert capfd.readouterr().err == ""  # our message only, no OpenCV log lines


@pytest.mark.parametrize("value, expected", [
    (5, "got 5"), ("", "got the string ''"), (["a.png"], "got a list of 1 item"),
])
def test_image_field_must_be_a_path(tmp_path, value, expected):
    entries = _entries()
    entries[1]["image"] = value
    _write(tmp_path, entries)
    message = _error(tmp_path)
    assert "annotations.json: entry 1: field 'image': expected a path relative" in message
    assert expected in message


def test_fields_are_checked_before_the_images(tmp_path):
    # entry 0's image is missing, entry 1 has a bad group: every field is checked first
    entries = _entries()
    entries[1]["group"] = 0.7
    _write(tmp_path, entries)
    (tmp_path / "images" / "0.png").unlink()
    assert "entry 1: field 'group'" in _error(tmp_path)


def test_write_folder_round_trip(tmp_path):
    g = torch.Generator().manual_seed(0)
    images = torch.rand(2, 3, 8, 8, generator=g)
    keypoints = torch.rand(2, 5, 2, generator=g) * 2 - 1
    confidence = torch.ones(2, 5)
    root = write_folder(tmp_path, images, keypoints, confidence, torch.tensor([0, 0]),
                        torch.tensor([0, 1]), torch.rand(2, 5, 3, generator=g))
    data = load_folder(root, image_size=8, num_joints=5)
    assert (data.keypoints - keypoints).abs().max() < 1e-5
    assert data.joints3d.shape == (2, 5, 3) and data.frame.tolist() == [0, 1]
