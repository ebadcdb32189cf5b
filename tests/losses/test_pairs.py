import pytest
import torch

from kornia_tpose.core.check import ShapeError, ValueCheckError
from kornia_tpose.losses.pairs import (
    first_in_group,
    group_pairs,
    group_pairs_naive,
    pairwise_penalty,
)


@pytest.mark.parametrize("mode", ["all", "consecutive"])
@pytest.mark.parametrize("seed", range(5))
def test_group_pairs_matches_naive_loop(mode, seed, device):
    g = torch.Generator().manual_seed(seed)
    group = torch.randint(0, 4, (int(torch.randint(1, 20, (1,), generator=g)),), generator=g)
    i, j = group_pairs(group.to(device), mode)
    assert i.device.type == device.type
    assert list(zip(i.tolist(), j.tolist())) == group_pairs_naive(group, mode)


def test_convention_group_pairs_order_and_membership():
    group = torch.tensor([7, 2, 7, 7, 2, 9])
    i, j = group_pairs(group, "all")
    assert list(zip(i.tolist(), j.tolist())) == [(0, 2), (0, 3), (1, 4), (2, 3)]
    assert bool((i < j).all()) and bool((group[i] == group[j]).all())
    i, j = group_pairs(group, "consecutive")
    # ordered by group id (2 before 7), batch order within a group; 9 is alone
    assert list(zip(i.tolist(), j.tolist())) == [(1, 4), (0, 2), (2, 3)]


def test_group_pairs_empty_and_singletons():
    for group in (torch.zeros(0, dtype=torch.long), torch.arange(5)):
        for mode in ("all", "consecutive"):
            i, j = group_pairs(group, mode)
            assert i.numel() == 0 and j.numel() == 0 and i.dtype == torch.long


def test_group_pairs_bad_input():
    with pytest.raises(TypeError, match="group"):
        group_pairs(torch.zeros(3))
    with pytest.raises(ShapeError, match="group"):
        group_pairs(torch.zeros(3, 1, dtype=torch.long))
    with pytest.raises(ValueError, match="mode"):
        group_pairs(torch.zeros(3, dtype=torch.long), "neighbours")


def test_first_in_group():
    group = torch.tensor([4, 1, 4, 1, 1, 0])
    expected = [min(k for k in range(6) if group[k] == group[b]) for b in range(6)]
    assert first_in_group(group).tolist() == expected


def test_pairwise_penalty_no_pair_is_zero_with_zero_gradient():
    x = torch.randn(3, 4, dtype=torch.float64, requires_grad=True)
    loss = pairwise_penalty(x, torch.arange(3))
    loss.backward()
    assert float(loss.detach()) == 0.0 and bool((x.grad == 0).all())


def _pairwise_naive(values, group, mode):
    """A loop over the pairs of group_pairs_naive: mean squared difference."""
    diffs = [(values[i] - values[j]) ** 2 for i, j in group_pairs_naive(group, mode)]
    if not diffs:
        return 0.0
    return float(torch.stack(diffs).sum()) / (len(diffs) * values[0].numel())


@pytest.mark.parametrize("rows, ids", [(5, 4), (4, 5), (1, 0), (0, 1), (3, 1)])
def test_pairwise_penalty_needs_a_group_id_per_row(rows, ids):
    # the reproducer: 5 rows and a group of 4 ignored row 5 silently (4 and 5 crashed
    # in index_select)
    values = torch.randn(rows, 3)
    with pytest.raises(ShapeError, match=rf"^group: expected shape \(B={rows}\), got \({ids},\)"):
        pairwise_penalty(values, torch.zeros(ids, dtype=torch.long))


def test_pairwise_penalty_bad_values_and_groups():
    with pytest.raises(ShapeError, match=r"^values: expected shape \(B, \.\.\.\), got \(\)"):
        pairwise_penalty(torch.tensor(1.0), torch.zeros(1, dtype=torch.long))
    with pytest.raises(TypeError, match=r"^values: expected a floating-point tensor"):
        pairwise_penalty(torch.ones(2, 3, dtype=torch.long), torch.zeros(2, dtype=torch.long))
    with pytest.raises(TypeError, match=r"^values: expected a torch.Tensor, got list"):
        pairwise_penalty([[0.0], [1.0]], torch.zeros(2, dtype=torch.long))
    with pytest.raises(TypeError, match=r"^group: expected an integer tensor"):
        pairwise_penalty(torch.ones(2, 3), torch.tensor([0.0, 0.7]))
    bad = torch.randn(4, 3)
    bad[1, 2] = float("nan")
    with pytest.raises(ValueCheckError, match=r"^values: expected finite values in frames that "
                       r"have a pair, got 1 NaN or infinite value\(s\) of 12 \(the first at "
                       r"index \(1, 2\)\)"):
        pairwise_penalty(bad, torch.tensor([0, 0, 1, 1]))


@pytest.mark.parametrize("mode", ["all", "consecutive"])
@pytest.mark.parametrize("group", [[0, 0, 1, 0, 1], [3, 3, 3, 3, 3], [0, 1, 2, 3, 4],
                                   [2, 0, 0, 9, 2], [-1, 5, -1, 7, 5]])
def test_pairwise_penalty_groups_of_one_add_nothing_and_are_never_read(mode, group):
    group = torch.tensor(group)
    values = torch.randn(5, 2, 3, dtype=torch.float64, generator=torch.Generator().manual_seed(1))
    counts = {int(g): int((group == g).sum()) for g in group}
    alone = torch.tensor([counts[int(g)] == 1 for g in group])
    values[alone] = float("nan")  # a frame without a pair is never read
    loss = pairwise_penalty(values, group, pairs=mode)
    assert torch.isfinite(loss)
    assert float(loss) == pytest.approx(_pairwise_naive(values, group, mode), rel=1e-12)


def test_pairwise_penalty_empty_batch_is_zero():
    values = torch.zeros(0, 4, requires_grad=True)
    loss = pairwise_penalty(values, torch.zeros(0, dtype=torch.long))
    loss.backward()
    assert float(loss.detach()) == 0.0 and values.grad.shape == (0, 4)
