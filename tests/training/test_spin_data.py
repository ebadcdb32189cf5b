"""SPIN's annotation .npz, written by the test in SPIN's exact layout."""

import re
import zipfile

import cv2
import numpy as np
import pytest

from kornia_tpose.geometry.camera import normalized_to_pixels
from kornia_tpose.training.data.dataset import collate_samples
from kornia_tpose.training.data.spin_data import (
    SPIN_J24_NAMES,
    SPIN_J24_TO_SMPL,
    SpinNpzDataset,
    read_spin_npz,
)


def _write(tmp_path, n=4, with_3d=True, **override):
    """n images of 120 x 160 with a bright dot at each SPIN keypoint, and the npz."""
    rng = np.random.default_rng(0)
    (tmp_path / "seq_a").mkdir()
    (tmp_path / "seq_b").mkdir()
    names, parts = [], []
    centers = np.array([[80.0, 60.0], [70.0, 55.0], [90.0, 65.0], [75.0, 60.0]])[:n]
    scales = np.array([0.5, 0.45, 0.55, 0.5])[:n]
    for i in range(n):
        image = np.zeros((120, 160, 3), np.uint8)
        part = np.zeros((24, 3))
        side = 200 * scales[i]
        for j in range(24):
            x, y = centers[i] + (rng.random(2) - 0.5) * 0.8 * side
            part[j] = [round(x), round(y), 1.0 if j != 3 else 0.0]
        k = 6  # the dot we look for: SPIN's right wrist
        cv2.circle(image, (int(part[k, 0]), int(part[k, 1])), 1, (255, 255, 255), -1)
        name = f"seq_{'ab'[i // 2]}/{i:04d}.png"
        cv2.imwrite(str(tmp_path / name), image)
        names.append(name)
        parts.append(part)
    fields = {"imgname": np.array(names), "center": centers, "scale": scales,
              "part": np.stack(parts)}
    if with_3d:
        s = np.concatenate([rng.normal(size=(n, 24, 3)), np.ones((n, 24, 1))], -1)
        fields.update(S=s, pose=rng.normal(scale=0.2, size=(n, 72)),
                      shape=rng.normal(size=(n, 10)))
    fields.update(override)
    np.savez(tmp_path / "train.npz", **fields)
    return tmp_path / "train.npz", fields


def test_keypoints_land_on_their_pixel_in_the_crop(tmp_path):
    path, fields = _write(tmp_path)
    data = SpinNpzDataset(path, tmp_path, image_size=64)
    names = fields["imgname"].tolist()
    # no clip layout: every image alone, named after the file
    assert data.groups == [f"{path}:{n}#{i}" for i, n in enumerate(names)]
    assert data.frames == [0, 0, 0, 0]
    by_folder = SpinNpzDataset(path, tmp_path, image_size=64, groups="folder")
    assert by_folder.groups == [f"{path}:seq_a"] * 2 + [f"{path}:seq_b"] * 2
    assert by_folder.frames == [0, 1, 0, 1]
    for i in range(len(data)):
        sample = data[i]
        wrist = SPIN_J24_TO_SMPL[6]  # SMPL right wrist
        assert wrist == 21 and SPIN_J24_NAMES[6] == "right_wrist"
        u, v = normalized_to_pixels(sample.keypoints[wrist].double(), (64, 64)).tolist()
        grey = sample.image.mean(0)
        y, x = np.unravel_index(int(grey.argmax()), grey.shape)
        assert abs(x - u) <= 1.0 and abs(y - v) <= 1.0
        # a keypoint whose SPIN confidence is 0 (left hip) stays missing; SMPL joints
        # without a SPIN keypoint (spine, hands, ...) have confidence 0
        assert float(sample.keypoint_confidence[1]) == 0.0
        assert float(sample.keypoint_confidence[3]) == 0.0


def test_3d_labels_follow_the_joint_map(tmp_path):
    path, fields = _write(tmp_path)
    data = SpinNpzDataset(path, tmp_path, image_size=32, labels="3d")
    sample = data[1]
    for spin, smpl in enumerate(SPIN_J24_TO_SMPL):
        if smpl >= 0:
            assert np.allclose(sample.joints3d[smpl].numpy(), fields["S"][1, spin], atol=1e-6)
    assert float(sample.joints3d[3, 3]) == 0.0  # SMPL spine1: no SPIN joint
    assert sample.pose.shape == (24, 3, 3) and sample.betas.shape == (10,)
    batch = collate_samples([data[i] for i in range(len(data))])
    assert batch.joints3d.shape == (4, 24, 4)
    assert data[0].joints3d is not None and SpinNpzDataset(path, tmp_path)[0].joints3d is None


@pytest.mark.parametrize("override,message", [
    ({"part": np.zeros((4, 17, 3))}, "'part': expected shape"),
    ({"scale": np.array([0.5, -1.0, 0.5, 0.5])}, "'scale': entry 1: expected a positive"),
    ({"center": np.full((4, 2), np.nan)}, "'center': expected finite"),
    ({"S": np.zeros((4, 24, 3))}, "'S': expected shape"),
    ({"group": np.array([0.0, 0.5, 1.0, 1.0])}, "'group': entry 1: expected an integer id"),
])
def test_malformed_fields_are_named(tmp_path, override, message):
    path, _ = _write(tmp_path, **override)
    with pytest.raises(ValueError, match=message):
        read_spin_npz(path)


def test_missing_fields_and_images(tmp_path):
    np.savez(tmp_path / "bad.npz", imgname=np.array(["x.png"]), center=np.zeros((1, 2)))
    with pytest.raises(ValueError, match="missing fields \\['scale', 'part'\\]"):
        read_spin_npz(tmp_path / "bad.npz")
    path, _ = _write(tmp_path / "ok" if (tmp_path / "ok").mkdir() is None else tmp_path)
    (path.parent / "seq_a" / "0000.png").unlink()
    # Found when the dataset is made (the header of every image is read), not when
    # the sampler reaches the image.
    with pytest.raises(FileNotFoundError, match=r"train.npz: field 'imgname': entry 0: "
                       r"cannot read .*seq_a/0000.png: no such file"):
        SpinNpzDataset(path, path.parent)


def test_has_smpl_zero_means_no_pose_nor_betas_label(tmp_path):
    """SPIN's ``has_smpl``: images without an SMPL fit store zeros in ``pose`` / ``shape``;
    those zeros are no label (else the T-pose and the mean shape would be supervised)."""
    path, fields = _write(tmp_path, has_smpl=np.array([1.0, 0.0, 1.0, 0.0]))
    fields["pose"][[1, 3]] = 0.0  # SPIN's placeholders where there is no fit
    fields["shape"][[1, 3]] = 0.0
    np.savez(path, **fields)
    data = SpinNpzDataset(path, tmp_path, image_size=16, labels="3d")
    samples = [data[i] for i in range(len(data))]
    assert [s.pose is not None for s in samples] == [True, False, True, False]
    assert [s.betas is not None for s in samples] == [True, False, True, False]
    assert all(s.joints3d is not None for s in samples)  # S does not depend on has_smpl
    batch = collate_samples(samples)
    assert batch.has_pose.tolist() == [True, False, True, False]
    assert batch.has_betas.tolist() == [True, False, True, False]
    # the fitted samples keep their own labels, against an independent Rodrigues
    from scipy.spatial.transform import Rotation

    want = Rotation.from_rotvec(fields["pose"][2].reshape(24, 3)).as_matrix()
    np.testing.assert_allclose(samples[2].pose.numpy(), want, atol=1e-5)
    np.testing.assert_allclose(samples[2].betas.numpy(), fields["shape"][2], atol=1e-6)
    # without has_smpl every image with pose and shape has the label (as before)
    plain, _ = _write(tmp_path / "plain" if (tmp_path / "plain").mkdir() is None else tmp_path)
    assert all(SpinNpzDataset(plain, plain.parent, 16, labels="3d")[i].pose is not None
               for i in range(4))
    with pytest.raises(ValueError, match="'has_smpl': expected 0 or 1"):
        read_spin_npz(_write(tmp_path / "bad" if (tmp_path / "bad").mkdir() is None
                             else tmp_path, has_smpl=np.array([1.0, 2.0, 0.0, 1.0]))[0])


def _error(path, error=ValueError, **kwargs):
    with pytest.raises(error) as info:
        read_spin_npz(path, **kwargs)
    return str(info.value)


def test_damaged_or_foreign_files_are_named(tmp_path):
    # a truncated or CRC-damaged file raised zipfile.BadZipFile; a text file named .npz
    # gave numpy's "contains pickled (object) data"; a folder "does not exist"
    path, _ = _write(tmp_path)
    raw = path.read_bytes()
    (tmp_path / "trunc.npz").write_bytes(raw[: len(raw) // 2])
    assert _error(tmp_path / "trunc.npz").startswith(
        f"{tmp_path / 'trunc.npz'}: expected a SPIN .npz (a zip archive of .npy arrays")
    (tmp_path / "text.npz").write_text("imgname,center\n")
    assert "got a file that is not a zip archive" in _error(tmp_path / "text.npz")
    np.save(tmp_path / "array.npy", np.zeros(3))
    (tmp_path / "array.npy").rename(tmp_path / "array.npz")
    assert "got a file that is not a zip archive" in _error(tmp_path / "array.npz")
    # one byte of the (stored, uncompressed) imgname array flipped: its CRC fails
    with zipfile.ZipFile(path) as archive:
        info = archive.getinfo("imgname.npy")
    damaged = bytearray(raw)
    damaged[info.header_offset + 30 + len(info.filename) + info.file_size - 1] ^= 0xFF
    (tmp_path / "crc.npz").write_bytes(bytes(damaged))
    message = _error(tmp_path / "crc.npz")
    assert message.startswith(f"{tmp_path / 'crc.npz'}: field 'imgname': cannot read it, the "
                              "file is damaged or truncated")
    assert _error(tmp_path / "seq_a", FileNotFoundError) == (
        f"npz: expected a SPIN .npz file, got {tmp_path / 'seq_a'}, which is a folder")
    assert "which does not exist" in _error(tmp_path / "nope.npz", FileNotFoundError)


def test_object_arrays_are_refused_naming_the_field(tmp_path):
    path, fields = _write(tmp_path)
    names = np.array([str(n) for n in fields["imgname"]], dtype=object)
    np.savez(path, **{**fields, "imgname": names})
    message = _error(path)
    assert message.startswith(f"{path}: field 'imgname': expected an array of strings or "
                              "numbers, got an array of Python objects")


def test_an_npz_without_images_is_refused(tmp_path):
    # it gave 0 training updates and exit status 0
    path, fields = _write(tmp_path)
    np.savez(path, imgname=np.array([], dtype=str), center=np.zeros((0, 2)),
             scale=np.zeros(0), part=np.zeros((0, 24, 3)))
    assert _error(path) == (f"{path}: field 'imgname': expected at least one image, got an "
                            "empty array (no image to train or validate on)")


def test_required_fields(tmp_path):
    # --val-npz without S validated nothing ("validation": {}) without a word
    path, _ = _write(tmp_path, with_3d=False)
    message = _error(path, required=("S",))
    assert message.startswith(f"{path}: missing the field 'S' (the 3D joints), which is "
                              "required here")
    with pytest.raises(ValueError, match="missing the field 'S'"):
        SpinNpzDataset(path, tmp_path, 16, labels="3d", required=("S",))
    assert len(SpinNpzDataset(path, tmp_path, 16, labels="3d")) == 4
    with pytest.raises(ValueError, match=r"^required: expected fields among"):
        read_spin_npz(path, required=("joints3d",))


def test_required_3d_joints_need_a_pelvis(tmp_path):
    root = tmp_path / "a"
    root.mkdir()
    path, fields = _write(root)
    s = fields["S"].copy()
    s[:, SPIN_J24_NAMES.index("pelvis"), 3] = 0.0  # no image's 3D joints are usable
    np.savez(path, **{**fields, "S": s})
    assert "field 'S': expected 3D joints with the pelvis" in _error(path, required=("S",))
    s[2, SPIN_J24_NAMES.index("pelvis"), 3] = 1.0
    np.savez(path, **{**fields, "S": s})
    assert read_spin_npz(path, required=("S",))["S"].shape == (4, 24, 4)


@pytest.mark.parametrize("dtype", [str, bytes])
def test_group_may_hold_clip_names(tmp_path, dtype):
    # clip names were refused ("expected numbers"): they batch like the integer ids
    # numbering them
    names = np.array(["S9_Walking", "S1_Sitting", "S9_Walking", "S1_Sitting"]).astype(dtype)
    path, _ = _write(tmp_path, group=names)
    ds = SpinNpzDataset(path, tmp_path, 16)
    assert ds.groups == ["S9_Walking", "S1_Sitting", "S9_Walking", "S1_Sitting"]
    assert ds.frames == [0, 0, 1, 1]
    batch = collate_samples([ds[i] for i in range(4)])
    ids = batch.group.tolist()
    assert ids[0] == ids[2] != ids[1] == ids[3]
    (tmp_path / "b").mkdir()
    path, _ = _write(tmp_path / "b", group=names[:3])
    with pytest.raises(ValueError, match=r"field 'group': expected shape \(4,\)"):
        read_spin_npz(path)


@pytest.mark.parametrize("size", [(224, 224), 64.0, 4, True])
def test_image_size_is_the_side_of_the_crops(tmp_path, size):
    # a (H, W) pair failed comparing a tuple with an int; a float reached cv2
    path, _ = _write(tmp_path)
    with pytest.raises(ValueError, match=r"image_size: expected an int >= 8 \(the side of the "
                       r"square crops\), got " + re.escape(repr(size))):
        SpinNpzDataset(path, path.parent, image_size=size)


def test_every_image_is_checked_when_the_dataset_is_made(tmp_path, monkeypatch):
    """A missing image is found at once, not when the sampler reaches it; only the
    headers are read (nothing is decoded)."""
    path, fields = _write(tmp_path)
    monkeypatch.setattr(cv2, "imdecode", pytest.fail)  # nothing decoded when made
    assert len(SpinNpzDataset(path, tmp_path)) == 4
    names = list(fields["imgname"][:3]) + ["seq_b/missing.png"]
    np.savez(path, **{**fields, "imgname": np.array(names)})
    with pytest.raises(FileNotFoundError, match=r"train.npz: field 'imgname': entry 3: cannot "
                       r"read .*seq_b/missing.png: no such file"):
        SpinNpzDataset(path, tmp_path)
    (tmp_path / "seq_b/missing.png").mkdir()  # a folder where an image should be
    with pytest.raises(OSError, match=r"field 'imgname': entry 3: cannot read"):
        SpinNpzDataset(path, tmp_path)
    (tmp_path / "seq_b/missing.png").rmdir()
    (tmp_path / "seq_b/missing.png").write_bytes(b"GIF89a" + bytes(64))
    with pytest.raises(ValueError, match=r"field 'imgname': entry 3: cannot read .*not a PNG"):
        SpinNpzDataset(path, tmp_path)


def test_a_box_under_a_pixel_is_refused(tmp_path):
    """scale = 1e-300 made the crop's affine map overflow: non-finite keypoints."""
    path, _ = _write(tmp_path, scale=np.array([0.5, 0.5, 1e-300, 0.5]))
    with pytest.raises(ValueError, match=r"field 'scale': entry 2: expected a positive box "
                       r"scale, with a side 200 \* scale of at least 1 pixel, got 1e-300"):
        SpinNpzDataset(path, tmp_path)


def test_a_box_wholly_outside_its_image_is_refused(tmp_path):
    """A box off the image gave an all-black crop whose keypoints had confidence 1."""
    centers = np.array([[80.0, 60.0], [1e6, 1e6], [90.0, 65.0], [75.0, 60.0]])
    path, fields = _write(tmp_path, center=centers)
    with pytest.raises(ValueError, match=r"field 'center': entry 1: expected a box that "
                       r"overlaps the image .seq_a/0001.png. \(160 x 120 pixels, either way "
                       r"round\), got center \[1000000.0, 1000000.0\]"):
        SpinNpzDataset(path, tmp_path)
    # A box (side 90) that reaches into the image from beyond its left edge is kept.
    centers[1] = [-40.0, 60.0]
    np.savez(path, **{**fields, "center": centers, "scale": np.array([0.5, 0.45, 0.55, 0.5])})
    assert len(SpinNpzDataset(path, tmp_path)) == 4


def test_a_person_box_listed_twice_is_refused(tmp_path):
    path, fields = _write(tmp_path)
    twice = {**fields, "imgname": np.array(["seq_a/0000.png", "seq_a/0001.png",
                                            "seq_b/0002.png", "seq_a/0001.png"]),
             "center": fields["center"][[0, 1, 2, 1]], "scale": fields["scale"][[0, 1, 2, 1]]}
    np.savez(path, **twice)
    with pytest.raises(ValueError, match=r"field 'imgname': entries 1 and 3: expected each "
                       r"person box once, got the image 'seq_a/0001.png' with the same center"):
        SpinNpzDataset(path, tmp_path)
    # One image holding two people (two boxes), as SPIN's COCO and MPII files list it.
    twice["center"] = fields["center"][[0, 1, 2, 0]]
    np.savez(path, **twice)
    assert len(SpinNpzDataset(path, tmp_path)) == 4


def test_negative_confidences_are_refused_with_the_entry(tmp_path):
    path, fields = _write(tmp_path)
    s = fields["S"].copy()
    s[2, 5, 3] = -1.0
    np.savez(path, **{**fields, "S": s})
    with pytest.raises(ValueError, match=r"field 'S': entry 2: joint 5 \(left_ankle\): "
                       r"expected a confidence >= 0 .*got -1.0"):
        read_spin_npz(path)
    s[:, :, 3] = -1.0  # every one: used to be "got confidence 0 for it in every image"
    np.savez(path, **{**fields, "S": s})
    with pytest.raises(ValueError, match=r"field 'S': entry 0: joint 0 \(right_ankle\): "
                       r"expected a confidence >= 0"):
        read_spin_npz(path, required=("S",))
    part = fields["part"].copy()
    part[1, 7, 2] = -0.5
    np.savez(path, **{**fields, "part": part})
    with pytest.raises(ValueError, match=r"field 'part': entry 1: joint 7 \(right_elbow\): "
                       r"expected a confidence >= 0 .*got -0.5"):
        read_spin_npz(path)


def test_image_names_are_utf8_bytes_or_text(tmp_path):
    path, fields = _write(tmp_path)
    name = "seq_a/caf\u00e9.png"
    (tmp_path / "seq_a/0000.png").rename(tmp_path / name)
    names = [name.encode("utf-8")] + [n.encode("ascii") for n in fields["imgname"][1:]]
    np.savez(path, **{**fields, "imgname": np.array(names)})  # dtype S (bytes)
    data = SpinNpzDataset(path, tmp_path, image_size=16)
    assert data.data["imgname"][0] == name
    assert data[0].image.shape == (3, 16, 16)
    names[2] = b"seq_b/\xff.png"
    np.savez(path, **{**fields, "imgname": np.array(names)})
    with pytest.raises(ValueError, match=r"field 'imgname': entry 2: expected UTF-8 text, got "
                       r"the bytes b'seq_b/\\xff.png' \(byte 0xff at offset 6"):
        read_spin_npz(path)


def test_group_ids_are_exact_int64(tmp_path):
    big = 2**60
    path, fields = _write(tmp_path, group=np.array([big, big + 1, 3, 3], np.int64))
    data = SpinNpzDataset(path, tmp_path)
    assert data.groups == [big, big + 1, 3, 3]  # float64 made the first two one group
    assert data.frames == [0, 0, 0, 1]
    np.savez(path, **{**fields, "group": np.array([0, 1e23, 1, 1])})
    with pytest.raises(ValueError, match=r"field 'group': entry 1: expected an integer id "
                       r"within int64 .*got 1e\+23"):
        read_spin_npz(path)
    np.savez(path, **{**fields, "group": np.array([0, 1, 2**63, 1], np.uint64)})
    with pytest.raises(ValueError, match=r"field 'group': entry 2: expected an integer within "
                       r"int64 .*got 9223372036854775808"):
        read_spin_npz(path)


def test_keypoints_beyond_float32_in_the_crop_are_refused(tmp_path):
    path, fields = _write(tmp_path)
    part = fields["part"].copy()
    part[3, 0, 0] = 1e300  # finite in float64, infinite once a float32 tensor
    np.savez(path, **{**fields, "part": part})
    with pytest.raises(ValueError, match=r"field 'part': entry 3: expected keypoints whose "
                       r"crop coordinates are finite in float32, got 1e\+300"):
        SpinNpzDataset(path, tmp_path)


def test_labelled_keypoints_far_from_the_box_are_refused_when_made(tmp_path):
    # accepted, then refused by PoseSample (or the loss) when the sampler reached it
    path, fields = _write(tmp_path)
    part = fields["part"].copy()
    part[1, 6, :2] = [5000.0, 60.0]  # SPIN's right wrist, an SMPL joint, labelled
    np.savez(path, **{**fields, "part": part})
    with pytest.raises(ValueError, match=r"field 'part': entry 1: expected labelled keypoints "
                       r"within 4 crop half-widths .* got right_wrist at pixel \[5000.0, 60.0\]"):
        SpinNpzDataset(path, tmp_path, 16)
    part[1, 6, 2] = 0.0  # unlabelled: anything goes
    part[2, 13, :2] = [5000.0, 60.0]  # head_top, which SMPL has not: dropped
    np.savez(path, **{**fields, "part": part})
    data = SpinNpzDataset(path, tmp_path, 16)
    assert data[1].keypoint_confidence[SPIN_J24_TO_SMPL[6]] == 0
    data[2]  # made without a complaint


def test_a_scale_in_pixels_is_refused(tmp_path):
    """``scale`` as the box side in pixels (200 times SPIN's side / 200): the crops were
    black and the keypoints collapsed onto the crop's centre, trained on silently."""
    path, fields = _write(tmp_path)
    pixels = 200 * fields["scale"]  # the sides, 100, 90, 110, 100 pixels
    np.savez(path, **{**fields, "scale": pixels})
    with pytest.raises(ValueError, match=r"field 'scale': entry 0: expected a box of side "
                       r"200 \* scale at most 10 times the image's longer side "
                       r"\('seq_a/0000.png', 160 x 120 pixels\), got scale 100.0, a side of "
                       r"20000 pixels: scale is the box side / 200, not the side in pixels "
                       r"\(a side of 100 pixels is scale 0.5\)$"):
        SpinNpzDataset(path, tmp_path)
    # Boxes larger than the image, up to 10 times its longer side (160), are kept.
    for scale, kept in ((1.2, True), (8.0, True), (8.01, False)):  # sides 240, 1600, 1602
        np.savez(path, **{**fields, "scale": np.array([0.5, 0.45, 0.55, scale])})
        if kept:
            assert len(SpinNpzDataset(path, tmp_path, 16)) == 4
        else:
            with pytest.raises(ValueError, match=r"field 'scale': entry 3: .* a side of 1602 "):
                SpinNpzDataset(path, tmp_path, 16)


@pytest.mark.parametrize("low", [-1.0, 0.0])
def test_keypoints_in_normalised_coordinates_are_refused(tmp_path, low):
    """``part`` in [-1, 1] or [0, 1] (of the 160 x 120 images) instead of pixels: every
    keypoint was at the image's corner pixel, trained on silently."""
    path, fields = _write(tmp_path)
    part = fields["part"].copy()
    part[..., :2] = low + (1 - low) * (part[..., :2] + 0.5) / np.array([160.0, 120.0])
    assert np.abs(part[..., :2]).max() <= 1.0
    np.savez(path, **{**fields, "part": part})
    with pytest.raises(ValueError, match=r"field 'part': expected keypoints in pixels of the "
                       r"image \(SPIN's layout\), got values within \[-1.5, 1.5\] .* for every "
                       r"labelled keypoint of every entry \(4 entries, images of at least 120 "
                       r"pixels a side\): normalised coordinates\?"):
        SpinNpzDataset(path, tmp_path)
    # Only labelled keypoints count: one beyond 1.5 with confidence 0 changes nothing...
    part[0, 3, :2] = [80.0, 60.0]  # SPIN's left hip, confidence 0 in _write
    assert fields["part"][0, 3, 2] == 0
    np.savez(path, **{**fields, "part": part})
    with pytest.raises(ValueError, match=r"normalised coordinates\?"):
        SpinNpzDataset(path, tmp_path)
    # ... but a labelled one in pixels does: pixels are not judged one by one.
    part[0, 3, 2] = 1.0
    np.savez(path, **{**fields, "part": part})
    assert len(SpinNpzDataset(path, tmp_path, 16)) == 4


def test_3d_joints_in_millimetres_are_refused(tmp_path):
    """``S`` in millimetres scored an MPJPE of hundreds of thousands of "millimetres"."""
    path, fields = _write(tmp_path)
    s = fields["S"].copy()
    s[1, :, :3] *= 1000.0
    np.savez(path, **{**fields, "S": s})
    span = np.ptp(s[1, :, :3], axis=0).max()  # every joint of _write is labelled
    assert span > 10
    with pytest.raises(ValueError, match=rf"field 'S': entry 1: expected 3D joints in metres "
                       rf"\(a body spans about 2 m\), got labelled joints spanning {span:.4g} "
                       r"along an axis, more than 10: millimetres\? \(1 such entries\)$"):
        read_spin_npz(path)
    # A joint of confidence 0 (a placeholder) does not count, nor a body far away.
    s = fields["S"].copy()
    s[1, 5] = [4000.0, 0.0, 0.0, 0.0]
    s[2, :, 2] += 50.0
    np.savez(path, **{**fields, "S": s})
    assert np.array_equal(read_spin_npz(path)["S"], s)
