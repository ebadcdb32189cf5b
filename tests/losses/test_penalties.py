import pytest
import torch

from kornia_tpose.losses.penalties import apply_penalty, charbonnier


def test_penalties_values(dtype, device):
    x = torch.tensor([-2.0, 0.0, 0.5], dtype=dtype, device=device)
    torch.testing.assert_close(apply_penalty(x, "l1"), x.abs())
    torch.testing.assert_close(apply_penalty(x, "l2"), x * x)
    eps = 0.1
    expected = torch.tensor([(4 + 0.01) ** 0.5 - 0.1, 0.0, (0.25 + 0.01) ** 0.5 - 0.1])
    torch.testing.assert_close(
        apply_penalty(x, "charbonnier", eps), expected.to(dtype=dtype, device=device)
    )


def test_charbonnier_gradient_finite_at_zero_and_gradcheck():
    x = torch.zeros(3, dtype=torch.float64, requires_grad=True)
    charbonnier(x).sum().backward()
    assert bool(torch.isfinite(x.grad).all())
    y = torch.randn(5, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda t: charbonnier(t, 0.3), (y,))


def test_penalty_bad_input():
    with pytest.raises(ValueError, match="penalty"):
        apply_penalty(torch.zeros(2), "huber")
    with pytest.raises(ValueError, match="eps"):
        charbonnier(torch.zeros(2), eps=0.0)
    for eps in (float("inf"), float("nan"), -1.0):  # inf gave inf - inf = NaN
        with pytest.raises(ValueError, match=r"^eps: expected a finite positive number"):
            charbonnier(torch.zeros(2), eps=eps)
