import json
import os
import warnings

import cv2
import numpy as np
import pytest
import torch

from kornia_tpose.training.data.dataset import group_id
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
    # a 40 x 20 (W x H) image is padded to 40 x 40, 10 rows above: pixel centre (0, 0)
    # is (0, 10) of the square -> (-1 + 1/40, -1 + 21/40); the far corner
    # (W - 0.5, H - 0.5) = (39.5, 29.5) of the square -> (1, 0.5). (Before, the image was
    # stretched to a square and the keypoints normalised by W and H apart.)
    entry = {"image": "images/a.png", "group": 3, "frame": 1,
             "keypoints": [[0.0, 0.0, 1.0], [39.5, 19.5, 0.5]]}
    _write(tmp_path, [entry])
    data = load_folder(tmp_path, image_size=16)
    assert data.images.shape == (1, 3, 16, 16)
    torch.testing.assert_close(data.keypoints[0],
                               torch.tensor([[-1 + 1 / 40, -1 + 21 / 40], [1.0, 0.5]]))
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
    what = "an integer or a clip name" if field == "group" else "an integer"
    if isinstance(value, int) and not -2**63 <= value < 2**63:
        what = what.replace("an integer", "an integer within int64 (-2**63 to 2**63 - 1)")
    assert f"annotations.json: entry 1: field '{field}': expected {what}, got" in message
    assert expected in message


def test_a_group_may_be_a_clip_name_as_in_a_pose_sample(tmp_path):
    """The folder's groups are batched as PoseSample's: a clip name under group_id."""
    entries = _entries(count=3)
    for entry, group in zip(entries, ["S1_Walking", "S1_Walking", 7], strict=True):
        entry["group"] = group
    _write(tmp_path, entries)
    data = load_folder(tmp_path, image_size=16)
    assert data.group.tolist() == [group_id("S1_Walking")] * 2 + [7]
    entries[0]["group"] = " "
    _write(tmp_path, entries)
    assert "field 'group': expected an integer or a clip name, got an empty string" in \
        _error(tmp_path)
    # the same frame of one named clip twice is refused, as for an integer group
    entries[0]["group"] = "S1_Walking"
    entries[1]["frame"] = entries[0]["frame"]
    _write(tmp_path, entries)
    assert "expected each frame of a group once" in _error(tmp_path)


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
    for entry in entries:  # on the 1 x 1 images
        entry["keypoints"] = [[0.0, 0.0, c] for _, _, c in entry["keypoints"]]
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
    # a link that stays inside the folder is fine (to entry 1's own image: a link to
    # entry 0's would list that image twice)
    (root / "images" / "inside.png").symlink_to(root / "images" / "1.png")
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


@pytest.mark.parametrize("field, hint", [("jonts3d", " (did you mean 'joints3d'?)"),
                                         ("keypionts", " (did you mean 'keypoints'?)"),
                                         ("camera", "")])
def test_unknown_fields_are_refused(tmp_path, field, hint):
    # a misspelled "jonts3d" was ignored: no evaluation, and no word said
    entries = _entries(joints3d=True)
    entries[1][field] = entries[1].pop("joints3d")
    _write(tmp_path, entries)
    message = _error(tmp_path)
    assert (f"annotations.json: entry 1: unknown field {field!r}{hint}; the fields are "
            "'image', 'group', 'frame', 'keypoints', 'joints3d'") in message


def test_entries_sharing_a_group_and_frame_are_refused(tmp_path):
    entries = _entries(3)
    entries[2]["group"], entries[2]["frame"] = 0, 0
    _write(tmp_path, entries)
    assert ("annotations.json: entries 0 and 2: fields 'group', 'frame': expected each frame "
            "of a group once, got group 0 frame 0 twice") in _error(tmp_path)


@pytest.mark.parametrize("name", ["images/0.png", "images/../images/0.png", "./images/0.png"])
def test_an_image_listed_twice_is_refused(tmp_path, name):
    entries = _entries(3)
    _write(tmp_path, entries)
    entries[2]["image"] = name
    (tmp_path / "annotations.json").write_text(json.dumps(entries))
    message = _error(tmp_path)
    assert "annotations.json: entries 0 and 2: field 'image': expected each image once" in message
    assert repr(name) in message


@pytest.mark.parametrize("height, width", [(21, 40), (40, 26), (9, 9)])
def test_non_square_images_are_padded_not_stretched(tmp_path, height, width):
    # a non-square image was stretched to a square (the person distorted), silently
    rng = np.random.default_rng(0)
    bgr = rng.integers(0, 256, (height, width, 3), dtype=np.uint8)
    (tmp_path / "images").mkdir()
    cv2.imwrite(str(tmp_path / "images" / "a.png"), bgr)
    pixels = [(0, 0), (width - 1, height - 1), (width // 3, height // 2)]  # (x, y)
    entry = {"image": "images/a.png", "group": 0,
             "keypoints": [[float(x), float(y), 1.0] for x, y in pixels]}
    (tmp_path / "annotations.json").write_text(json.dumps([entry]))
    side = max(height, width)
    data = load_folder(tmp_path, image_size=side)  # no resize: the padded image itself
    top, left = (side - height) // 2, (side - width) // 2
    padded = np.zeros((side, side, 3), np.uint8)
    padded[top:top + height, left:left + width] = bgr
    expected = torch.from_numpy(padded[..., ::-1].copy()).permute(2, 0, 1).float() / 255
    torch.testing.assert_close(data.images[0], expected, rtol=0, atol=0)
    # each keypoint still points at its pixel: sampled at the keypoint (the
    # grid_sample convention of the docs), the image gives the pixel's colour
    grid = data.keypoints[0].view(1, 1, -1, 2)
    sampled = torch.nn.functional.grid_sample(data.images, grid, mode="nearest",
                                              align_corners=False)[0, :, 0].T
    for (x, y), colour in zip(pixels, sampled, strict=True):
        rgb = torch.from_numpy(bgr[y, x, ::-1].copy()).float() / 255
        torch.testing.assert_close(colour, rgb, rtol=0, atol=0)


def test_write_folder_never_replaces_nor_merges_into_a_data_set(tmp_path):
    # writing into a folder with a data set replaced its annotations.json (4 entries
    # became 1) and left the old images
    g = torch.Generator().manual_seed(0)
    args = (torch.rand(4, 3, 8, 8, generator=g), torch.rand(4, 5, 2, generator=g) * 2 - 1,
            torch.ones(4, 5), torch.tensor([0, 0, 1, 1]), torch.tensor([0, 1, 0, 1]))
    root = write_folder(tmp_path / "data", *args)
    before = {p: p.read_bytes() for p in root.rglob("*") if p.is_file()}
    with pytest.raises(FileExistsError, match=r"^path: expected a new or empty folder, got "
                       r".*data, which holds 2 items \(annotations.json, images\)"):
        write_folder(root, *(a[:1] for a in args))
    assert {p: p.read_bytes() for p in root.rglob("*") if p.is_file()} == before
    assert len(load_folder(root, image_size=8).names) == 4
    (tmp_path / "a_file").write_text("x")
    with pytest.raises(FileExistsError, match="which is a file"):
        write_folder(tmp_path / "a_file", *args)
    empty = tmp_path / "empty"
    empty.mkdir()
    assert len(load_folder(write_folder(empty, *args), image_size=8).names) == 4


def test_write_folder_refuses_what_load_folder_would_and_leaves_nothing(tmp_path,
                                                                       monkeypatch):
    g = torch.Generator().manual_seed(0)
    args = (torch.rand(2, 3, 8, 8, generator=g), torch.zeros(2, 5, 2), torch.ones(2, 5),
            torch.tensor([3, 3]), torch.tensor([1, 1]))
    with pytest.raises(ValueError, match=r"^write_folder: images 0 and 1: fields 'group', "
                       r"'frame': expected each frame of a group once, got group 3 frame 1 "
                       r"twice"):
        write_folder(tmp_path / "dup", *args)
    assert not (tmp_path / "dup").exists()
    # an error while writing (the disk full at the second image) removes what was
    # written: no annotations listing lost images
    calls, real = [], cv2.imwrite

    def imwrite(name, image):
        calls.append(name)
        return len(calls) < 2 and real(name, image)

    monkeypatch.setattr(cv2, "imwrite", imwrite)
    with pytest.raises(OSError, match=r"^path: cannot write the image .*00001\.png"):
        write_folder(tmp_path / "bad", args[0], args[1], args[2], torch.tensor([0, 1]),
                     args[4])
    assert len(calls) == 2 and not (tmp_path / "bad").exists()


def _rotation(angle):
    """A rotation about y by ``angle`` (scipy, an independent reference)."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_euler("y", angle).as_matrix()


def _views(count=3, extrinsics=False, group="instant"):
    """Entries of one instant seen by ``count`` cameras (cameras turned about y)."""
    out = []
    for v, entry in enumerate(_entries(count)):
        entry.update(group=group, frame=7, view=v)
        if extrinsics:
            transform = np.eye(4)
            transform[:3, :3] = _rotation(0.5 * v)
            transform[:3, 3] = [0.0, 0.1 * v, 3.0]
            entry["extrinsics"] = transform.tolist()
        out.append(entry)
    return out


def test_the_views_of_an_instant_and_their_extrinsics(tmp_path):
    clip = _entries(2)
    for i, entry in enumerate(clip):
        entry["image"] = f"images/clip{i}.png"
    _write(tmp_path, _views(3) + clip)
    data = load_folder(tmp_path, image_size=8)
    assert data.view.tolist() == [0, 1, 2, -1, -1]  # -1: a clip's frame
    assert data.instants() == [group_id("instant")]
    assert data.extrinsics is None
    _write(tmp_path, _views(3, extrinsics=True))
    data = load_folder(tmp_path, image_size=8)
    assert data.extrinsics.shape == (3, 4, 4) and data.extrinsics.dtype == torch.float32
    np.testing.assert_allclose(data.extrinsics[2, :3, :3].numpy(), _rotation(1.0), atol=1e-6)
    np.testing.assert_allclose(data.extrinsics[2, :3, 3].numpy(), [0.0, 0.2, 3.0], atol=1e-6)
    _write(tmp_path, _entries(2))  # a folder of clips only: no views at all
    assert load_folder(tmp_path, image_size=8).view is None
    assert load_folder(tmp_path, image_size=8).instants() == []


def _scaled(transform):
    transform[:3, :3] *= 1.1
    return transform


def _reflected(transform):
    transform[:3, 0] *= -1
    return transform


def _projective(transform):
    transform[3, 2] = 0.5
    return transform


@pytest.mark.parametrize(("change", "expected"), [
    (_scaled, "expected a rotation R in the first 3 rows and columns (orthonormal, "
              "determinant +1, within 0.01), got one where R R^T differs from the "
              "identity by 0.21"),
    (_reflected, "got one where its determinant is -1, a reflection"),
    (_projective, "row 3: expected [0, 0, 0, 1] (a rigid camera-from-world transform), got "
                  "[0.0, 0.0, 0.5, 1.0]"),
])
def test_extrinsics_that_are_not_rigid_are_refused(tmp_path, change, expected):
    entries = _views(2, extrinsics=True)
    entries[1]["extrinsics"] = change(np.array(entries[1]["extrinsics"])).tolist()
    _write(tmp_path, entries)
    message = _error(tmp_path)
    assert "entry 1: field 'extrinsics'" in message and expected in message, message


def _view_in_one_entry_only(entries):
    for entry in entries:
        del entry["extrinsics"]
    del entries[2]["view"]


def _two_frames(entries):
    entries[1]["frame"] = 8


def _the_same_view_twice(entries):
    entries[2]["view"] = 0


def _extrinsics_without_view(entries):
    del entries[1]["view"]
    entries[1]["group"] = "clip"


def _extrinsics_in_some_entries(entries):
    del entries[0]["extrinsics"]


@pytest.mark.parametrize(("change", "expected"), [
    (_view_in_one_entry_only, "entries 0 and 2: field 'view': expected for every entry of "
                              "group 'instant' or for none"),
    (_two_frames, "entries 0 and 1: field 'frame': expected one frame for the views of "
                  "instant 'instant'"),
    (_the_same_view_twice, "entries 0 and 2: fields 'group', 'view': expected each view of a "
                           "group once, got group instant view 0 twice"),
    (_extrinsics_without_view, "entry 1: field 'extrinsics': expected only with 'view'"),
    (_extrinsics_in_some_entries, "field 'extrinsics': expected in every entry or in none, "
                                  "got 2 entries with it and 1 without (entries 0)"),
])
def test_instants_that_are_not_one_moment_seen_once_per_camera(tmp_path, change, expected):
    entries = _views(3, extrinsics=True)
    change(entries)
    _write(tmp_path, entries)
    message = _error(tmp_path)
    assert expected in message, message


@pytest.mark.parametrize("view", [-1, 0.5, "0", True])
def test_a_view_is_an_integer_at_least_zero(tmp_path, view):
    entries = _views(2)
    entries[1]["view"] = view
    _write(tmp_path, entries)
    assert "entry 1: field 'view': expected an integer >= 0" in _error(tmp_path)


def test_write_folder_writes_views_and_extrinsics(tmp_path):
    g = torch.Generator().manual_seed(0)
    images, keypoints = torch.rand(4, 3, 8, 8, generator=g), torch.rand(4, 5, 2, generator=g)
    transforms = torch.eye(4).repeat(4, 1, 1)
    transforms[:, :3, :3] = torch.from_numpy(np.stack([_rotation(a) for a in
                                                       (0.0, 1.0, 2.0, 3.0)])).float()
    transforms[:, 2, 3] = 3.0
    group, frame, view = torch.tensor([0, 0, 1, 1]), torch.tensor([4, 4, 0, 0]), \
        torch.tensor([0, 1, 1, 0])
    root = write_folder(tmp_path / "data", images, keypoints, torch.ones(4, 5), group, frame,
                        view=view, extrinsics=transforms)
    data = load_folder(root, image_size=8, num_joints=5)
    assert data.view.tolist() == [0, 1, 1, 0] and data.instants() == [0, 1]
    torch.testing.assert_close(data.extrinsics, transforms, rtol=0, atol=1e-6)
    with pytest.raises(ValueError, match=r"^extrinsics: expected only with a view >= 0 for "
                       r"every image .*got no view"):
        write_folder(tmp_path / "no_view", images, keypoints, torch.ones(4, 5), group, frame,
                     extrinsics=transforms)
    with pytest.raises(ValueError, match=r"^write_folder: images 0 and 1: fields 'group', "
                       r"'view': expected each view of a group once, got group 0 view 0 "
                       r"twice"):
        write_folder(tmp_path / "twice", images, keypoints, torch.ones(4, 5), group, frame,
                     view=torch.tensor([0, 0, 1, 0]))
    assert not (tmp_path / "no_view").exists() and not (tmp_path / "twice").exists()


@pytest.mark.parametrize("low", [-1.0, 0.0])
def test_keypoints_in_normalised_coordinates_are_refused(tmp_path, low):
    """``keypoints`` in [-1, 1] or [0, 1] (of the 40 x 20 images) instead of pixels: every
    keypoint landed at the image's corner pixel, fitted silently."""
    entries = _entries(count=3, joints=4)
    for e in entries:
        e["keypoints"] = [[low + (1 - low) * (u + 0.5) / 40, low + (1 - low) * (v + 0.5) / 20,
                           c] for u, v, c in e["keypoints"]]
    entries[2]["keypoints"][1] = [30.0, 15.0, 0.0]  # confidence 0: does not count
    _write(tmp_path, entries)
    labelled = [x for e in entries for u, v, c in e["keypoints"] if c > 0 for x in (u, v)]
    assert max(map(abs, labelled)) <= 1.0
    message = _error(tmp_path)
    assert message.endswith(
        "annotations.json: field 'keypoints': expected u, v in pixels of the image, got values "
        f"within [-1.5, 1.5] (from {min(labelled):.3g} to {max(labelled):.3g}) for every labelled "
        "keypoint of every entry (3 entries, images of at least 20 pixels a side): "
        "normalised coordinates? Convert them to pixels of the image"), message
    # the same values are pixels of images of 16 x 16 or less: not judged
    _write(tmp_path, entries, size=(16, 16))
    assert load_folder(tmp_path, image_size=8).keypoints.shape == (3, 4, 2)
    # one labelled keypoint beyond 1.5 pixels: pixels (keypoints are not judged one by one)
    entries[2]["keypoints"][1][2] = 1.0
    _write(tmp_path, entries)
    assert load_folder(tmp_path, image_size=8).confidence[2, 1] == 1.0


def test_joints3d_in_millimetres_are_refused(tmp_path):
    """``joints3d`` in millimetres scored an MPJPE of 515007 "mm"."""
    entries = _entries(joints3d=True)
    entries[1]["joints3d"] = [[1000 * x, 1000 * y, 1000 * z] for x, y, z in
                              entries[1]["joints3d"]]  # x from 0 to 200 mm
    _write(tmp_path, entries)
    assert _error(tmp_path).endswith(
        "annotations.json: entry 1: field 'joints3d': expected 3D joints in metres (a body "
        "spans about 2 m), got joints spanning 200 along an axis, more than 10: millimetres?")
    # a body far away, in metres, is no body in millimetres: the span counts
    entries[1]["joints3d"] = [[x + 30.0, y, z + 40.0] for x, y, z in entries[0]["joints3d"]]
    _write(tmp_path, entries)
    torch.testing.assert_close(load_folder(tmp_path, image_size=8).joints3d[1],
                               torch.tensor(entries[1]["joints3d"]))


def test_extrinsics_rounded_as_calibration_files_round_them_are_taken(tmp_path):
    """Rotations rounded to 3 or 4 decimals (R R^T up to ~3e-3 from the identity) were
    refused by a 1e-4 tolerance: a quarter of random rotations at 4 decimals."""
    from scipy.spatial.transform import Rotation

    turns = Rotation.random(20, random_state=0).as_matrix()
    for decimals in (3, 4):
        entries = _views(2, extrinsics=True)
        for v, entry in enumerate(entries):
            transform = np.array(entry["extrinsics"])
            transform[:3, :3] = turns[v].round(decimals)
            entry["extrinsics"] = transform.tolist()
        _write(tmp_path, entries)
        data = load_folder(tmp_path, image_size=8)
        np.testing.assert_allclose(data.extrinsics[1, :3, :3].numpy(), turns[1].round(decimals),
                                   atol=1e-6)
