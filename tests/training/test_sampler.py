import pytest
import torch

from kornia_tpose.losses.pairs import group_pairs
from kornia_tpose.training.data.dataset import PoseSample, collate_samples
from kornia_tpose.training.data.sampler import GroupBatchSampler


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


# --- several processes (distributed data parallel) ------------------------------------

def _instants(sizes):
    """Groups of the given sizes (views of an instant), interleaved in dataset order."""
    groups = [g for g, n in enumerate(sizes) for _ in range(n)]
    order = sorted(range(len(groups)), key=lambda i: (i % 3, i))
    return [groups[i] for i in order]


def _rank_batches(groups, replicas, epoch, **kw):
    out = []
    for rank in range(replicas):
        sampler = GroupBatchSampler(groups, frames_per_group=None, num_replicas=replicas,
                                    rank=rank, **kw)
        sampler.set_epoch(epoch)
        batches = list(sampler)
        assert len(batches) == len(sampler)
        out.append(batches)
    return out


@pytest.mark.parametrize("replicas", [1, 2, 3, 4])
@pytest.mark.parametrize("groups_per_batch", [1, 2])
def test_ranks_get_whole_disjoint_groups_and_as_many_batches(replicas, groups_per_batch):
    sizes = [4, 2, 3, 4, 1, 4, 2]  # 7 groups: uneven for 2, 3 and 4 processes
    groups = _instants(sizes)
    members = {g: {i for i, x in enumerate(groups) if x == g} for g in range(len(sizes))}
    for epoch in range(3):
        per_rank = _rank_batches(groups, replicas, epoch, groups_per_batch=groups_per_batch,
                                 seed=5)
        assert len({len(b) for b in per_rank}) == 1  # the same number of batches
        seen = []
        for batches in per_rank:
            mine = set()
            for batch in batches:
                present = {groups[i] for i in batch}
                assert len(present) <= groups_per_batch
                for g in present:  # whole groups
                    assert {i for i in batch if groups[i] == g} == members[g]
                mine |= present
            assert len(mine) == len(sizes) // replicas
            seen.append(mine)
        union = set().union(*seen)
        assert sum(len(s) for s in seen) == len(union)  # disjoint across ranks
        assert len(union) == replicas * (len(sizes) // replicas)


def test_ranks_reshuffle_every_epoch_from_one_seed():
    groups = _instants([2] * 12)

    def partition(epoch, seed):
        return [frozenset(groups[i] for b in batches for i in b)
                for batches in _rank_batches(groups, 3, epoch, seed=seed)]

    assert partition(0, 1) == partition(0, 1)  # every process computes the same split
    assert len({tuple(partition(e, 1)) for e in range(4)}) == 4
    assert partition(0, 1) != partition(0, 2)
    # the left-over windows (12 mod 5 = 2) change from epoch to epoch
    left = [frozenset(range(12)) - frozenset().union(*[
        {groups[i] for b in bs for i in b} for bs in _rank_batches(groups, 5, e, seed=0)])
        for e in range(4)]
    assert all(len(x) == 2 for x in left) and len(set(left)) > 1


def test_ranks_split_the_single_process_order():
    """The processes share the windows of one shuffled order: rank r takes every
    R-th window from the r-th on, the last W mod R windows being left over."""
    groups, frames = _clips()
    single = GroupBatchSampler(groups, frames, frames_per_group=2, seed=4, num_replicas=1,
                               rank=0)
    single.set_epoch(2)
    windows = list(single)  # groups_per_batch=1: one window per batch
    for replicas in (2, 3):
        keep = len(windows) // replicas * replicas
        for rank in range(replicas):
            sampler = GroupBatchSampler(groups, frames, frames_per_group=2, seed=4,
                                        num_replicas=replicas, rank=rank)
            sampler.set_epoch(2)
            assert list(sampler) == windows[:keep][rank::replicas]


def test_labelled_draws_differ_between_ranks():
    groups = [0] * 5 + [1] * 5 + [2] * 5 + [3] * 5 + [-1] * 40
    labelled = list(range(20, 60))
    kw = dict(frames_per_group=5, groups_per_batch=1, labelled_indices=labelled,
              labelled_per_batch=8, seed=3)
    # the unlabelled "group" -1 also makes windows; the picks are what is checked here
    ranks = [list(GroupBatchSampler(groups, num_replicas=2, rank=r, **kw)) for r in (0, 1)]
    for batches in ranks:
        for batch in batches:
            assert all(i in labelled for i in batch[5:]) and len(batch) == 13
    assert [b[5:] for b in ranks[0]] != [b[5:] for b in ranks[1]]


def test_bad_replicas():
    with pytest.raises(ValueError, match=r"^num_replicas: expected an integer >= 1"):
        GroupBatchSampler([0, 1], num_replicas=0)
    with pytest.raises(ValueError, match=r"^rank: expected an integer in \[0, 2\)"):
        GroupBatchSampler([0, 1], num_replicas=2, rank=2)
    with pytest.raises(ValueError, match=r"^rank: expected an integer in \[0, num_replicas\)"):
        GroupBatchSampler([0, 1], rank=-1)
    with pytest.raises(ValueError, match=r"^rank: expected an integer in \[0, 1\), got 1"):
        len(GroupBatchSampler([0, 1], frames_per_group=None, rank=1))  # one process, no group
    few = GroupBatchSampler([0, 0, 1, 1], frames_per_group=None, num_replicas=3, rank=0)
    with pytest.raises(ValueError, match=r"num_replicas: 3 processes need at least one window "
                                         r"each, but the data has 2 windows"):
        list(few)


# --- position within an epoch --------------------------------------------------------

@pytest.mark.parametrize("replicas", [1, 2])
def test_state_resumes_with_the_next_batch(replicas):
    groups, frames = _clips()
    kw = dict(frames_per_group=2, groups_per_batch=1, labelled_indices=[0, 1, 2],
              labelled_per_batch=1, seed=9, num_replicas=replicas, rank=replicas - 1)
    full = GroupBatchSampler(groups, frames, **kw)
    full.set_epoch(1)
    want = list(full)
    assert len(want) >= 3
    first = GroupBatchSampler(groups, frames, **kw)
    first.set_epoch(1)
    it = iter(first)
    got = [next(it), next(it)]
    state = first.state_dict()
    assert state == {"epoch": 1, "batches": 2, "num_replicas": replicas}
    again = GroupBatchSampler(groups, frames, **kw)
    again.load_state_dict(state)
    again.set_epoch(1)  # as Lightning does: the same epoch, the position stays
    assert got + list(again) == want
    assert list(again) == want  # only the first iteration after loading skips
    # at the end of an epoch the state is the start of the next one
    assert again.state_dict() == {"epoch": 2, "batches": 0, "num_replicas": replicas}
    again.set_epoch(2)
    assert again.state_dict()["batches"] == 0


def test_state_for_another_epoch_or_world_size():
    groups, frames = _clips()
    sampler = GroupBatchSampler(groups, frames, frames_per_group=2, seed=1)
    sampler.load_state_dict({"epoch": 0, "batches": 3, "num_replicas": 1})
    sampler.set_epoch(1)  # another epoch than the saved one: nothing to skip
    assert len(list(sampler)) == len(sampler)
    with pytest.warns(UserWarning, match="saved with 2 processes, this run has 1"):
        sampler.load_state_dict({"epoch": 0, "batches": 3, "num_replicas": 2})
    assert len(list(sampler)) == len(sampler)
    with pytest.raises(ValueError, match=r"^state\['batches'\]: expected an integer >= 0"):
        sampler.load_state_dict({"epoch": 0, "batches": -1})
    with pytest.raises(ValueError, match=r"^state\['batches'\]: expected at most the 10"):
        sampler.load_state_dict({"epoch": 0, "batches": 11})
    with pytest.raises(ValueError, match=r"^state: expected a mapping with 'epoch'"):
        sampler.load_state_dict({"epoch": 0})


@pytest.mark.parametrize("shuffle", [False, True])
def test_string_group_ids_give_the_batches_of_integer_ids(shuffle):
    # clip names: the same windows as integer ids numbering the names in sorted order
    # (the order without shuffling), and each window is one group of the batch too
    groups, frames = _clips()
    names = {10: "S9_Walking", 20: "S1_Sitting", 30: "S5_Eating"}
    named = [names[g] for g in groups]
    rank = {name: r for r, name in enumerate(sorted(names.values()))}
    kwargs = dict(frames_per_group=5, groups_per_batch=2, shuffle=shuffle, seed=3)
    expected = list(GroupBatchSampler([rank[n] for n in named], frames, **kwargs))
    assert list(GroupBatchSampler(named, frames, **kwargs)) == expected
    samples = [PoseSample(torch.zeros(3, 4, 4), group=n, frame=f)
               for n, f in zip(named, frames, strict=True)]
    for batch in expected:
        windows = _check_windows(batch, named, frames, 5)
        ids = collate_samples([samples[i] for i in batch]).group
        i, j = group_pairs(ids)
        in_window = {(a, b) for w in windows for a in range(len(batch))
                     for b in range(a + 1, len(batch)) if batch[a] in w and batch[b] in w}
        assert set(zip(i.tolist(), j.tolist())) == in_window


def test_integer_and_string_group_ids_never_merge():
    # integer ids first by value, then names; "3" is not the group 3
    sampler = GroupBatchSampler([3, "3", "a", 3, "a", "3"], frames_per_group=None,
                                shuffle=False)
    assert list(sampler) == [[0, 3], [1, 5], [2, 4]]
    with pytest.raises(TypeError, match=r"^groups\[1\]: expected an integer or a string"):
        GroupBatchSampler([0, 0.5])


def test_a_sampler_that_would_yield_nothing_is_refused():
    # clips of 7, 5 and 11 frames: windows of 12 fit none; the sampler yielded [] and a
    # training loop over it silently trained on nothing
    groups, frames = _clips()
    with pytest.raises(ValueError, match=r"frames_per_group: expected at most the 11 frames "
                       r"of the longest group .* got 12"):
        GroupBatchSampler(groups, frames, frames_per_group=12)
    assert len(list(GroupBatchSampler(groups, frames, frames_per_group=11))) == 1
    with pytest.raises(ValueError, match="groups: expected the group id of at least one"):
        GroupBatchSampler([], frames_per_group=None)
    # drop_last with fewer windows than a batch holds: no batch left
    sampler = GroupBatchSampler(groups, frames, frames_per_group=5, groups_per_batch=5,
                                drop_last=True)  # 1 + 1 + 2 windows
    with pytest.raises(ValueError, match=r"groups_per_batch: with drop_last, expected at most "
                       r"the 4 windows of the data .* got 5"):
        list(sampler)
    with pytest.raises(ValueError, match="groups_per_batch: with drop_last"):
        len(sampler)
    full = GroupBatchSampler(groups, frames, frames_per_group=5, groups_per_batch=4,
                             drop_last=True)
    assert len(list(full)) == len(full) == 1


def test_whole_groups_are_never_cut_into_windows():
    """A 7-view instant among clips stays one window whatever ``frames_per_group`` is;
    the clips are still cut (by frame, whatever the dataset's order)."""
    groups = [0] * 12 + ["instant"] * 7 + [2] * 3
    frames = list(range(12)) + [6, 5, 4, 3, 2, 1, 0] + [0, 1, 2]
    sampler = GroupBatchSampler(groups, frames, frames_per_group=5, shuffle=False,
                                whole_groups=["instant"])
    # group 2 (3 frames) is dropped; the instant comes in frame order, views 18 to 12
    assert list(sampler) == [list(range(5)), list(range(5, 10)), list(range(18, 11, -1))]
    assert len(sampler) == 3
    # the windows of a shuffled epoch: still the instant whole, once
    shuffled = GroupBatchSampler(groups, frames, frames_per_group=5, seed=4,
                                 whole_groups=["instant"], keep_short_groups=True)
    windows = list(shuffled)
    assert sorted(map(len, windows)) == [3, 5, 5, 7] and len(shuffled) == 4
    assert sorted(range(12, 19)) in [sorted(w) for w in windows]
    # without: the instant is cut into one window of 5 views, two views are dropped
    cut = GroupBatchSampler(groups, frames, frames_per_group=5, shuffle=False)
    assert [len(w) for w in cut] == [5, 5, 5]


@pytest.mark.parametrize(("whole", "error", "expected"), [
    ([5], ValueError, r"whole_groups: expected ids of the samples' groups, got 1 that no "
                      r"sample has \(ids \[5\]\)"),
    ("ab", TypeError, r"whole_groups: expected a collection of group ids, got the string "
                      r"'ab' \(write \['ab'\]\)"),
    ([0.5], TypeError, r"whole_groups\[0\]"),
])
def test_whole_groups_that_name_no_group_are_refused(whole, error, expected):
    with pytest.raises(error, match=expected):
        GroupBatchSampler([0, 0, 1], whole_groups=whole)
