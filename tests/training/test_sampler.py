import pytest

from kornia_tpose.training.sampler import GroupBatchSampler


def _clips():
    # 3 clips of lengths 7, 5, 11, stored out of frame order and interleaved
    groups, frames = [], []
    for g, n in [(10, 7), (20, 5), (30, 11)]:
        for f in reversed(range(n)):
            groups.append(g)
            frames.append(f)
    order = sorted(range(len(groups)), key=lambda i: (i % 4, i))
    return [groups[i] for i in order], [frames[i] for i in order]


def _check_windows(batch, groups, frames, k):
    windows = [batch[i : i + k] for i in range(0, len(batch), k)]
    for w in windows:
        assert len({groups[i] for i in w}) == 1
        fr = [frames[i] for i in w]
        assert fr == list(range(fr[0], fr[0] + k))
    return windows


@pytest.mark.parametrize("shuffle", [False, True])
def test_consecutive_windows_of_one_group(shuffle):
    groups, frames = _clips()
    sampler = GroupBatchSampler(groups, frames, frames_per_group=5, groups_per_batch=2,
                                shuffle=shuffle, seed=3)
    batches = list(sampler)
    assert len(batches) == len(sampler)
    windows = [w for b in batches for w in _check_windows(b, groups, frames, 5)]
    # floor(7/5) + floor(5/5) + floor(11/5) windows
    assert len(windows) == 1 + 1 + 2
    flat = [i for b in batches for i in b]
    assert len(flat) == len(set(flat))


def test_shuffle_is_deterministic_per_epoch():
    groups, frames = _clips()
    sampler = GroupBatchSampler(groups, frames, frames_per_group=2, groups_per_batch=1, seed=0)
    first = list(sampler)
    assert list(sampler) == first
    sampler.set_epoch(1)
    assert list(sampler) != first


def test_all_views_of_an_instant():
    groups = [0, 1, 2, 0, 1, 2, 0, 1, 2, 0, 1, 2]  # 3 instants x 4 views
    frames = [0, 0, 0, 1, 1, 1, 2, 2, 2, 3, 3, 3]
    sampler = GroupBatchSampler(groups, frames, frames_per_group=None, groups_per_batch=2,
                                shuffle=False)
    batches = list(sampler)
    assert batches == [[0, 3, 6, 9, 1, 4, 7, 10], [2, 5, 8, 11]]
    assert len(sampler) == 2
    sampler = GroupBatchSampler(groups, frames, frames_per_group=None, groups_per_batch=2,
                                shuffle=False, drop_last=True)
    assert list(sampler) == [[0, 3, 6, 9, 1, 4, 7, 10]] and len(sampler) == 1


def test_mixes_in_labelled_samples():
    groups = [0] * 5 + [1] * 5 + [2, 3, 4]
    labelled = [10, 11, 12]
    sampler = GroupBatchSampler(groups, None, frames_per_group=5, groups_per_batch=1,
                                labelled_indices=labelled, labelled_per_batch=2, seed=1)
    for batch in sampler:
        assert len(batch) == 7
        assert all(i in labelled for i in batch[5:])
        assert len({groups[i] for i in batch[:5]}) == 1


def test_bad_arguments():
    with pytest.raises(ValueError, match="frames"):
        GroupBatchSampler([0, 0], [0])
    with pytest.raises(ValueError, match="frames_per_group"):
        GroupBatchSampler([0, 0], frames_per_group=0)
    with pytest.raises(ValueError, match="groups_per_batch"):
        GroupBatchSampler([0, 0], groups_per_batch=0)
    with pytest.raises(ValueError, match="labelled_per_batch"):
        GroupBatchSampler([0, 0], labelled_per_batch=1)
    with pytest.raises(ValueError, match="labelled_indices"):
        GroupBatchSampler([0, 0], labelled_indices=[5], labelled_per_batch=1)
