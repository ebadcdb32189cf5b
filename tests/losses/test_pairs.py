import pytest
import torch

from kornia_tpose.core.check import ShapeError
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
