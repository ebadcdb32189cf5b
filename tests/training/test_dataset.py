import hashlib
import re

import numpy as np
import pytest
import torch

from kornia_tpose.core.check import ShapeError, value_checks
from kornia_tpose.losses.pairs import group_pairs
from kornia_tpose.training.data.dataset import PoseSample, SampleListDataset, collate_samples


def _sample(group=0, frame=0, **kw):
    return PoseSample(torch.rand(3, 8, 6), group=group, frame=frame, **kw)


def test_collate_stacks_and_masks_missing_labels():
    kp = torch.rand(5, 2) * 2 - 1
    a = _sample(0, 0, keypoints=kp, keypoint_confidence=torch.ones(5), betas=torch.ones(10),
                pose=torch.eye(3).repeat(24, 1, 1) * 1.0)
    b = _sample(0, 1, mask=torch.ones(8, 6))
    batch = collate_samples([a, b])
    assert batch.images.shape == (2, 3, 8, 6)
    assert batch.group.tolist() == [0, 0] and batch.frame.tolist() == [0, 1]
    assert batch.group.dtype == torch.int64
    torch.testing.assert_close(batch.keypoints[0], kp)
    # a sample without keypoints has zero confidence everywhere: losses skip it
    assert batch.keypoint_confidence.tolist() == [[1.0] * 5, [0.0] * 5]
    assert batch.has_betas.tolist() == [True, False]
    assert torch.equal(batch.betas[1], torch.zeros(10))
    assert torch.equal(batch.pose[1], torch.eye(3).expand(24, 3, 3))
    assert batch.has_mask.tolist() == [False, True]
    assert batch.vertices is None and batch.has_vertices is None
    assert batch.joints3d is None and batch.extrinsics is None
    assert len(batch) == 2


def test_batch_to_device_keeps_fields():
    batch = collate_samples([_sample(betas=torch.zeros(10))])
    moved = batch.to("cpu")
    assert torch.equal(moved.images, batch.images) and moved.pose is None
    assert moved.has_betas.tolist() == [True]


def test_sample_validation():
    with pytest.raises(ValueError, match="keypoint_confidence"):
        _sample(keypoints=torch.zeros(4, 2))
    with pytest.raises(ShapeError, match="keypoint_confidence"):
        _sample(keypoints=torch.zeros(4, 2), keypoint_confidence=torch.ones(3))
    with pytest.raises(ShapeError, match="mask"):
        _sample(mask=torch.ones(6, 8))
    with pytest.raises(ShapeError, match="pose"):
        _sample(pose=torch.zeros(24, 3))
    with pytest.raises(ShapeError, match="extrinsics"):
        _sample(extrinsics=torch.eye(3))
    with pytest.raises(TypeError, match="image"):
        PoseSample(torch.zeros(3, 4, 4, dtype=torch.uint8), group=0)
    with pytest.raises(ShapeError, match="image"):
        PoseSample(torch.zeros(4, 4), group=0)


@pytest.mark.parametrize("channels", [1, 3, 4])
def test_channels_last_images_are_refused_saying_so(channels):
    # an (H, W, C) image (numpy, OpenCV, PIL) was taken as H channels of W x C pixels
    with pytest.raises(ShapeError, match=r"^image: expected channels first, \(\.\.\., C, "
                       rf"H, W\), got \(64, 48, {channels}\), which looks channels-last"):
        PoseSample(torch.rand(64, 48, channels), group=0)
    assert PoseSample(torch.rand(channels, 64, 48), group=0).image.shape == (channels, 64, 48)


@pytest.mark.parametrize("shape", [(32, 32, 3), (64, 48, 1)])
def test_the_channels_last_hint_works_on_a_single_image(shape):
    # the hint was image.permute(0, 3, 1, 2), for a batch: on an (H, W, C) image it fails
    image = torch.rand(*shape)
    with pytest.raises(ShapeError) as info:
        PoseSample(image, group=0)
    hint = re.search(r"pass image\.permute\(([\d, ]+)\)", str(info.value))
    assert hint is not None, str(info.value)
    fixed = image.permute(*(int(d) for d in hint.group(1).split(",")))  # as suggested
    # the independent reference: numpy's (H, W, C) -> (C, H, W)
    assert np.array_equal(fixed.numpy(), np.transpose(image.numpy(), (2, 0, 1)))
    assert PoseSample(fixed, group=0).image.shape == (shape[2], *shape[:2])


def test_collate_bad_input():
    with pytest.raises(ValueError, match="samples"):
        collate_samples([])
    with pytest.raises(TypeError, match=r"samples\[1\]"):
        collate_samples([_sample(), {"image": 1}])
    with pytest.raises(ValueError, match="images of one shape"):
        collate_samples([_sample(), PoseSample(torch.rand(3, 4, 4), group=0)])
    with pytest.raises(ValueError, match=r"samples\[1\]\.betas"):
        collate_samples([_sample(betas=torch.zeros(10)), _sample(betas=torch.zeros(8))])


def test_sample_list_dataset_with_dataloader():
    samples = [_sample(g, f, betas=torch.full((10,), float(g))) for g in range(2) for f in range(3)]
    ds = SampleListDataset(samples)
    assert ds.groups == [0, 0, 0, 1, 1, 1] and ds.frames == [0, 1, 2, 0, 1, 2]
    loader = torch.utils.data.DataLoader(ds, batch_size=3, collate_fn=collate_samples)
    batches = list(loader)
    assert [b.group.tolist() for b in batches] == [[0, 0, 0], [1, 1, 1]]
    assert batches[1].betas[:, 0].tolist() == [1.0, 1.0, 1.0]


def _pairs_by_name(names):
    """Slow reference: the index pairs i < j of equal group names."""
    return [(i, j) for i in range(len(names)) for j in range(i + 1, len(names))
            if names[i] == names[j]]


def test_string_group_ids_are_batched_as_their_names_group_them():
    # clip names were accepted by PoseSample, then collate failed inside torch
    # ("too many dimensions 'str'")
    names = ["S1_Walking_1", "S1_Walking_1", "S9_Sitting", 7, "S1_Walking_1", "S9_Sitting", 7]
    batch = collate_samples([_sample(g, f) for f, g in enumerate(names)])
    assert batch.group.dtype == torch.int64
    i, j = group_pairs(batch.group)
    assert list(zip(i.tolist(), j.tolist())) == _pairs_by_name(names)
    assert batch.group[3] == 7  # integer ids are kept
    # the same name gets the same id in every batch, so a texture-loss pair never
    # depends on which other samples share the batch
    again = collate_samples([_sample("S9_Sitting"), _sample("S1_Walking_1")])
    assert again.group.tolist() == [batch.group[2].item(), batch.group[0].item()]
    from kornia_tpose.training.data.dataset import group_id

    assert group_id("S9_Sitting") == batch.group[2].item() < 0


def test_string_group_ids_do_not_depend_on_the_process():
    # data-loader workers and data-parallel processes must agree, so the id is not
    # Python's hash() of the string (which changes with PYTHONHASHSEED) but the
    # documented BLAKE2b digest, recomputed here with hashlib
    from kornia_tpose.training.data.dataset import group_id

    for name in ("S1_Walking_1", "clip_b", "", "Übung 3"):
        digest = hashlib.blake2b(name.encode("utf-8"), digest_size=8).digest()
        assert group_id(name) == -1 - (int.from_bytes(digest, "little") >> 1)
    assert group_id("S1_Walking_1") != group_id("clip_b")


@pytest.mark.parametrize("group, shown", [
    (0.7, "0.7 (float)"), (2.0, "2.0 (float)"), (True, "True (bool)"), (None, "None"),
    (("a", 1), "('a', 1) (tuple)"), (torch.tensor([0, 1]), "a tensor of shape (2,)"),
    (torch.tensor(0.5), "a tensor of shape ()"),
])
def test_other_group_ids_are_refused(group, shown):
    with pytest.raises(TypeError, match=r"^group: expected an integer or a string \(a clip "
                       rf"name\), got {re.escape(shown)}"):
        _sample(group)


def test_integer_like_group_ids_become_ints():
    assert _sample(torch.tensor(4)).group == 4 and type(_sample(np.int64(5)).group) is int
    with pytest.raises(TypeError, match=r"^frame: expected an integer, got 1.5"):
        _sample(0, 1.5)


@pytest.mark.parametrize("scale, offset, hint", [
    (255.0, 0.0, "0-255 images are divided by 255"),
    # ImageNet's normalisation of a grey ramp: about -2.1 to 2.6
    (1 / 0.226, -0.449 / 0.226, "images normalised by a mean and a standard deviation"),
])
def test_images_outside_zero_one_are_refused_naming_the_fix(scale, offset, hint):
    # the texture losses' weights are set for colours in [0, 1]: a 0-255 image made the
    # texture term and its gradient 255 times larger, silently
    ramp = torch.linspace(0, 1, 3 * 8 * 8).reshape(3, 8, 8)
    with pytest.raises(ValueError, match=r"image: expected values in \[0, 1\] \(within 0.25\), "
                       rf"got values in .*; {hint}"):
        PoseSample(ramp * scale + offset, group=0)
    # a bicubic resize's overshoot is fine, and so is a black or a white image
    PoseSample(ramp * 1.2 - 0.1, group=0)
    PoseSample(torch.zeros(3, 8, 8), group=0)
    PoseSample(torch.ones(3, 8, 8), group=0)
    with value_checks(False):  # a value check: off, nothing is read
        PoseSample(ramp * scale + offset, group=0)


@pytest.mark.parametrize("value", [float("nan"), -1.0, 255.0])
def test_masks_outside_zero_one_are_refused(value):
    mask = torch.ones(8, 8)
    mask[0, 0] = value
    with pytest.raises(ValueError, match="mask: expected"):
        PoseSample(torch.rand(3, 8, 8), group=0, mask=mask)


def test_pixel_keypoints_are_refused_when_the_sample_is_made():
    # accepted here, refused only by keypoint_loss at the first training step
    from kornia_tpose.core.check import ValueCheckError

    image = torch.rand(3, 16, 24)
    pixels = torch.tensor([[12.0, 8.0], [3.0, 2.0]])
    with pytest.raises(ValueCheckError, match=r"^keypoints: expected normalised image "
                       r"coordinates .* pixels_to_normalized\(keypoints, \(H, W\)\)$"):
        PoseSample(image, group=0, keypoints=pixels, keypoint_confidence=torch.ones(2))
    # a keypoint without a label (confidence 0) may hold anything
    PoseSample(image, group=0, keypoints=pixels, keypoint_confidence=torch.tensor([0.0, 0.0]))
    with value_checks(False):  # a value check
        PoseSample(image, group=0, keypoints=pixels, keypoint_confidence=torch.ones(2))
