import pytest
import torch

from kornia_tpose.core.check import ShapeError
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
    with pytest.raises(ShapeError, match=r"^image: expected channels first, \(\.\.\., C, H, "
                       rf"W\), got \(64, 48, {channels}\), which looks channels-last"):
        PoseSample(torch.rand(64, 48, channels), group=0)
    assert PoseSample(torch.rand(channels, 64, 48), group=0).image.shape == (channels, 64, 48)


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
