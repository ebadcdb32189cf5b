"""The clips of SPIN's files: never two people in one group.

The image names are written as SPIN's preprocessing scripts write them
(datasets/preprocess/*.py of github.com/nkolot/SPIN): the expected groups are built
here from the (subject, action, camera, frame) each name was made of, not from the
code under test.
"""

import random

import numpy as np
import pytest

from kornia_tpose.training.data.sampler import GroupBatchSampler
from kornia_tpose.training.data.spin_data import SpinNpzDataset
from kornia_tpose.training.data.spin_groups import spin_groups


def _same_partition(groups, keys):
    """Whether ``groups`` puts two entries together exactly when their ``keys`` agree."""
    n = len(keys)
    return all((groups[i] == groups[j]) == (keys[i] == keys[j])
               for i in range(n) for j in range(n))


def _h36m(seed=0):
    """Human3.6M as h36m_train.py names it: '%s_%s.%s_%06d.jpg' (subject, action with
    spaces made '_', camera, frame + 1), every 5th frame, shuffled."""
    rows = [(subject, action, camera, frame)
            for subject in ("S1", "S11")
            for action in ("Directions_1", "Walking", "Sitting_Down_2")
            for camera in ("54138969", "60457274")
            for frame in range(1, 40, 5)]
    random.Random(seed).shuffle(rows)
    names = [f"images/{s}_{a}.{c}_{f:06d}.jpg" for s, a, c, f in rows]
    return names, rows


def test_human36m_clips_are_subject_action_camera_in_frame_order():
    names, rows = _h36m()
    found = spin_groups(names)
    assert _same_partition(found.groups, [r[:3] for r in rows])
    assert len(set(found.groups)) == 2 * 3 * 2
    for g in set(found.groups):
        members = [i for i, x in enumerate(found.groups) if x == g]
        by_frame = sorted(members, key=lambda i: rows[i][3])
        assert [found.frames[i] for i in by_frame] == list(range(len(members)))
    assert "Human3.6M" in found.rule
    # a folder per data set: the old default made all of them one group
    assert len(set(spin_groups(names, "folder").groups)) == 1


def test_mpi_inf_3dhp_videos_in_glob_order():
    # mpi_inf_3dhp.py: S{u}/Seq{s}/imageFrames/video_{v}/frame_%06d.jpg, in glob order
    rows = [(u, s, v, f) for u in (1, 2) for s in (1, 2) for v in (0, 8) for f in (1, 11, 21)]
    random.Random(1).shuffle(rows)
    names = [f"S{u}/Seq{s}/imageFrames/video_{v}/frame_{f:06d}.jpg" for u, s, v, f in rows]
    for rule in ("auto", "folder"):
        found = spin_groups(names, rule)
        assert _same_partition(found.groups, [r[:3] for r in rows])
        for i, row in enumerate(rows):
            assert found.frames[i] == (1, 11, 21).index(row[3])
    assert "MPI-INF-3DHP" in spin_groups(names).rule


@pytest.mark.parametrize("names", [
    # coco.py, mpii.py, lsp_dataset_original.py: one folder of different people
    [f"train2014/COCO_train2014_{i:012d}.jpg" for i in (36, 49, 61, 74, 77)],
    [f"images/{i:09d}.jpg" for i in (15601864, 15599452, 5808361)],
    [f"images/im{i:04d}.jpg" for i in range(1, 6)],
    # pw3d.py: a sequence folder, several people; here person 0 then person 1
    [f"imageFiles/courtyard_arguing_00/image_{i:05d}.jpg" for i in (0, 1, 2, 0, 1, 2)],
])
def test_photo_collections_and_several_people_stay_apart(names):
    found = spin_groups(names)
    assert found.groups == list(range(len(names))) and set(found.frames) == {0}
    assert found.rule == "every image alone (no clip layout recognised)"


def test_folder_grouping_refuses_a_folder_with_several_people():
    names = [f"imageFiles/courtyard_arguing_00/image_{i:05d}.jpg" for i in (0, 1, 0, 1)]
    with pytest.raises(ValueError, match=r"groups='folder': entries 0 and 2 list the image "
                       r"'imageFiles/courtyard_arguing_00/image_00000.jpg' twice"):
        spin_groups(names, "folder", source="x.npz: ")
    ok = spin_groups(names[:2], "folder")
    assert ok.groups == [0, 0] and ok.frames == [0, 1]


def test_folder_frames_by_number_or_file_order():
    names = ["clip/img_10.png", "clip/img_2.png", "clip/img_7.png"]
    assert spin_groups(names, "folder").frames == [2, 0, 1]  # numbers, not text order
    names = ["clip/b.png", "clip/a.png", "clip/c7.png"]  # not all numbered: file order
    assert spin_groups(names, "folder").frames == [0, 1, 2]


def test_a_function_of_the_name():
    names = ["p1/f3.jpg", "p1/f1.jpg", "p2/f1.jpg"]
    found = spin_groups(names, lambda n: (n.split("/")[0], int(n[-5])))
    assert found.groups == ["p1", "p1", "p2"] and found.frames == [1, 0, 0]
    with pytest.raises(TypeError, match=r"groups\('p1/f3.jpg'\) \(entry 0\): expected a "
                       r"\(group, frame\) tuple, got 'p1'"):
        spin_groups(names, lambda n: n.split("/")[0])
    with pytest.raises(TypeError, match=r"the frame: expected an integer, got 1.0"):
        spin_groups(names, lambda n: (0, 1.0))
    with pytest.raises(TypeError, match=r"the group"):
        spin_groups(names, lambda n: (0.5, 1))
    with pytest.raises(ValueError, match=r"entries 0 and 1 \('p1/f3.jpg' and 'p1/f1.jpg'\): "
                       r"expected each frame of a group once, got group 'p1' frame 0 twice"):
        spin_groups(names, lambda n: (n.split("/")[0], 0))


def test_windows_separators_are_read_as_slashes():
    # SPIN's os.path.join wrote "\\" on Windows: every image alone (auto), one group of
    # different people (folder)
    names, rows = _h36m()
    found = spin_groups([n.replace("/", "\\") for n in names])
    assert _same_partition(found.groups, [r[:3] for r in rows])
    mpi = ["S1\\Seq1\\imageFrames\\video_0\\frame_000006.jpg",
           "S2\\Seq1\\imageFrames\\video_0\\frame_000001.jpg"]
    for rule in ("auto", "folder"):
        assert spin_groups(mpi, rule).groups == [0, 1]


def test_a_function_gets_numpy_frames_its_errors_name_the_image_and_the_file():
    import numpy as np

    found = spin_groups(["a/1.jpg", "a/2.jpg"], lambda n: ("a", np.int64(n[2])))
    assert found.frames == [0, 1]
    with pytest.raises(KeyError) as error:
        spin_groups(["a/1.jpg"], lambda n: {}[n], source="x.npz: ")
    assert "raised by x.npz: groups('a/1.jpg') (entry 0)" in error.value.__notes__
    # one function for the files of a ConcatDataset: its ids named after the file too
    rule = lambda n: (n.split("/")[0], int(n[3]))  # noqa: E731
    a = spin_groups(["S1/1.jpg"], rule, namespace="h36m.npz").groups
    b = spin_groups(["S1/1.jpg"], rule, namespace="mpi.npz").groups
    assert a == ["h36m.npz:S1"] and b == ["mpi.npz:S1"]


def test_an_unknown_rule_is_named():
    with pytest.raises(ValueError, match=r"groups: expected 'auto', 'folder', 'image' or a "
                       r"function .* got 'clips'"):
        spin_groups(["a.jpg"], "clips")


def _write_npz(tmp_path, names, **extra):
    import cv2

    for name in set(names):
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(tmp_path / name), np.full((40, 40, 3), 100, np.uint8))
    n = len(names)
    centers = np.array([[20.0 + (i % 3), 20.0] for i in range(n)])  # one box per entry
    part = np.concatenate([np.full((n, 24, 2), 20.0), np.ones((n, 24, 1))], -1)  # pixels
    fields = {"imgname": np.array(names), "center": centers, "scale": np.full(n, 0.15),
              "part": part, **extra}
    np.savez(tmp_path / "d.npz", **fields)
    return tmp_path / "d.npz"


def test_the_dataset_uses_the_field_else_the_names(tmp_path):
    names, rows = _h36m()
    names, rows = names[:12], rows[:12]
    path = _write_npz(tmp_path, names)
    data = SpinNpzDataset(path, tmp_path, 16)
    assert _same_partition(data.groups, [r[:3] for r in rows])
    assert "Human3.6M" in data.group_rule
    assert data[0].group == data.groups[0] and data[0].frame == data.frames[0]
    path = _write_npz(tmp_path, names, group=np.arange(12) % 2)
    assert SpinNpzDataset(path, tmp_path, 16).groups == [0, 1] * 6  # the field first
    alone = SpinNpzDataset(path, tmp_path, 16, groups="image").groups
    assert len(set(alone)) == 12


def test_the_clips_of_two_files_never_share_a_group(tmp_path):
    # two files of the same layout (say, two Human3.6M splits, or COCO and a copy):
    # numbered 0, 1, ... each, their clips became one group in a ConcatDataset
    import torch

    from kornia_tpose.training.data.dataset import group_id

    names, _ = _h36m()
    names = names[:6] + ["train2014/COCO_train2014_000000000036.jpg"]
    first = SpinNpzDataset(_write_npz(tmp_path / "a", names), tmp_path / "a", 16)
    second = SpinNpzDataset(_write_npz(tmp_path / "b", names), tmp_path / "b", 16)
    ids = [{group_id(g) for g in data.groups} for data in (first, second)]
    assert ids[0] and not ids[0] & ids[1]
    both = torch.utils.data.ConcatDataset([first, second])
    sampler = GroupBatchSampler(first.groups + second.groups, first.frames + second.frames,
                                frames_per_group=None, shuffle=False)
    for batch in sampler:  # never images of both files in one window
        assert len({i < len(first) for i in batch}) == 1
        assert len({both[i].group for i in batch}) == 1


def test_short_groups_are_windows_of_their_own():
    # a clip of 7 frames, single images, a clip of 3: windows of 5
    groups = [0] * 7 + [1, 2, 3] + [4] * 3
    kept = GroupBatchSampler(groups, frames_per_group=5, shuffle=False, keep_short_groups=True)
    assert list(kept) == [[0, 1, 2, 3, 4], [7], [8], [9], [10, 11, 12]]
    assert len(kept) == 5
    dropped = GroupBatchSampler(groups, frames_per_group=5, shuffle=False)
    assert list(dropped) == [[0, 1, 2, 3, 4]]
    # without short groups, the same batches either way (the same random stream)
    clips = [g for g in range(6) for _ in range(7)]
    a = GroupBatchSampler(clips, frames_per_group=5, groups_per_batch=2, seed=3)
    b = GroupBatchSampler(clips, frames_per_group=5, groups_per_batch=2, seed=3,
                          keep_short_groups=True)
    assert list(a) == list(b)
    with pytest.raises(TypeError, match="keep_short_groups: expected a bool, got 1"):
        GroupBatchSampler(groups, keep_short_groups=1)
