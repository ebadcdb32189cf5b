import pytest
import torch

from kornia_tpose.losses.photometric import fit_gain_bias, fit_gain_bias_naive


@pytest.mark.parametrize("eps", [0.0, 1e-2])
def test_fit_gain_bias_matches_normal_equations(eps):
    g = torch.Generator().manual_seed(0)
    source = torch.rand(4, 3, 6, 6, generator=g, dtype=torch.float64)
    target = torch.rand(4, 3, 6, 6, generator=g, dtype=torch.float64)
    weight = (torch.rand(4, 1, 6, 6, generator=g) > 0.4).double()
    weight[2] = 0.0
    gain, bias = fit_gain_bias(source, target, weight, eps=eps)
    gain_ref, bias_ref = fit_gain_bias_naive(source, target, weight, eps=eps)
    torch.testing.assert_close(gain, gain_ref)
    torch.testing.assert_close(bias, bias_ref)
    assert gain[2].tolist() == [1.0] * 3 and bias[2].tolist() == [0.0] * 3


def test_fit_gain_bias_recovers_an_affine_change(dtype, device):
    g = torch.Generator().manual_seed(1)
    source = torch.rand(2, 3, 5, 5, generator=g).to(dtype=dtype, device=device)
    gain = torch.tensor([[0.5, 1.5, 2.0], [1.0, 0.8, 1.2]], dtype=dtype, device=device)
    bias = torch.tensor([[0.1, -0.2, 0.0], [0.3, 0.0, -0.1]], dtype=dtype, device=device)
    target = gain[..., None, None] * source + bias[..., None, None]
    weight = torch.ones(2, 1, 5, 5, dtype=dtype, device=device)
    fit_g, fit_b = fit_gain_bias(source, target, weight, eps=0.0)
    tol = 1e-4 if dtype == torch.float32 else 1e-10
    torch.testing.assert_close(fit_g, gain, atol=tol, rtol=0)
    torch.testing.assert_close(fit_b, bias, atol=tol, rtol=0)


def test_fit_gain_bias_flat_source_is_identity_gain():
    source = torch.full((1, 1, 4), 0.3, dtype=torch.float64)
    target = torch.tensor([[[0.0, 1.0, 0.0, 1.0]]], dtype=torch.float64)
    gain, bias = fit_gain_bias(source, target, torch.ones(1, 1, 4, dtype=torch.float64), eps=0.0)
    assert float(gain) == 1.0
    torch.testing.assert_close(float(bias), 0.5 - 0.3)


def test_fit_gain_bias_bad_input():
    with pytest.raises(ValueError, match="target"):
        fit_gain_bias(torch.zeros(2, 3, 4), torch.zeros(2, 3, 5), torch.zeros(2, 1, 4))
    with pytest.raises(ValueError, match="weight"):
        fit_gain_bias(torch.zeros(2, 3, 4), torch.zeros(2, 3, 4), torch.zeros(2, 3, 4))


def test_fit_gain_bias_gradcheck():
    g = torch.Generator().manual_seed(3)
    source = torch.rand(2, 2, 5, generator=g, dtype=torch.float64, requires_grad=True)
    target = torch.rand(2, 2, 5, generator=g, dtype=torch.float64, requires_grad=True)
    weight = torch.rand(2, 1, 5, generator=g, dtype=torch.float64)
    assert torch.autograd.gradcheck(
        lambda s, t: fit_gain_bias(s, t, weight, eps=1e-3), (source, target)
    )
