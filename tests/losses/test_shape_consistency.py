import pytest
import torch

from kornia_tpose.core.check import ShapeError
from kornia_tpose.losses import ShapeConsistencyLoss, apply_penalty, shape_consistency_loss


def _naive(betas, group, penalty, consecutive):
    ids = group.tolist()
    terms = []
    for i in range(len(ids)):
        later = [j for j in range(i + 1, len(ids)) if ids[j] == ids[i]]
        for j in later[:1] if consecutive else later:
            terms.append(apply_penalty(betas[i] - betas[j], penalty, 0.01).mean())
    return torch.stack(terms).mean() if terms else betas.sum() * 0


@pytest.mark.parametrize("pairs", ["all", "consecutive"])
@pytest.mark.parametrize("penalty", ["l1", "l2", "charbonnier"])
def test_matches_naive_loop(pairs, penalty, dtype, device):
    g = torch.Generator().manual_seed(0)
    betas = torch.randn(9, 10, generator=g).to(dtype=dtype, device=device)
    group = torch.randint(0, 3, (9,), generator=g)
    loss = shape_consistency_loss(betas, group.to(device), pairs=pairs, penalty=penalty, eps=0.01)
    expected = _naive(betas, group, penalty, pairs == "consecutive")
    torch.testing.assert_close(loss, expected)


@pytest.mark.parametrize("penalty", ["l1", "l2", "charbonnier"])
def test_gradcheck(penalty):
    betas = torch.randn(5, 4, dtype=torch.float64, requires_grad=True)
    group = torch.tensor([0, 1, 0, 1, 0])
    assert torch.autograd.gradcheck(
        lambda b: shape_consistency_loss(b, group, penalty=penalty, eps=0.1), (betas,)
    )


def test_never_crosses_groups_and_singletons_give_zero():
    betas = torch.tensor([[0.0, 0.0], [0.0, 0.0], [3.0, 3.0]], requires_grad=True)
    assert float(shape_consistency_loss(betas, torch.tensor([0, 0, 1])).detach()) == 0.0
    loss = shape_consistency_loss(betas, torch.tensor([0, 1, 2]))
    loss.backward()
    assert float(loss.detach()) == 0.0 and bool((betas.grad == 0).all())


def test_module_and_bad_input():
    betas = torch.randn(4, 10)
    group = torch.tensor([0, 0, 1, 1])
    module = ShapeConsistencyLoss(penalty="l1")
    expected = shape_consistency_loss(betas, group, penalty="l1")
    torch.testing.assert_close(module(betas, group), expected)
    with pytest.raises(ShapeError, match="group"):
        shape_consistency_loss(betas, torch.tensor([0, 0, 1]))
    with pytest.raises(ShapeError, match="betas"):
        shape_consistency_loss(torch.randn(4, 10, 1), group)
