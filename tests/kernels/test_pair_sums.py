"""The texture-consistency pair sums: the native kernel against the PyTorch expression."""

from __future__ import annotations

import pytest
import torch

import kornia_tpose.kernels.pairs as pairs
from kornia_tpose.kernels.pairs import pair_residual_sums, pair_residual_sums_reference

needs_kernel = pytest.mark.skipif(not pairs.native_pairs_available(),
                                  reason="the native pair kernel is not built")


def problem(seed, dtype, photometric, size=(9, 70)):
    """Frames with zero, fractional and full texel weights, pairs sharing frames."""
    gen = torch.Generator().manual_seed(seed)
    texture = torch.rand(6, 3, *size, generator=gen, dtype=torch.float64)
    weight = torch.rand(6, 1, *size, generator=gen, dtype=torch.float64)
    weight = torch.where(weight < 0.3, 0.0, torch.where(weight > 0.7, 1.0, weight))
    texture = torch.where(weight > 0, texture, torch.nan)  # unseen texels hold anything
    i = torch.tensor([0, 0, 1, 2, 3, 4, 5, 1])
    j = torch.tensor([1, 2, 2, 3, 5, 5, 0, 4])
    gain = bias = None
    if photometric:
        gain = 0.5 + torch.rand(8, 3, generator=gen, dtype=torch.float64)
        bias = 0.1 * torch.randn(8, 3, generator=gen, dtype=torch.float64)
        gain, bias = gain.to(dtype), bias.to(dtype)
    return texture.to(dtype), weight.to(dtype), i, j, gain, bias


def value_and_grad(function, texture, weight, i, j, gain, bias, penalty, upstream):
    leaf = texture.clone().requires_grad_()
    numerator, denominator = function(leaf, weight, i, j, penalty=penalty, eps=0.05,
                                      gain=gain, bias=bias)
    (grad,) = torch.autograd.grad((numerator * upstream).sum(), leaf)
    return numerator.detach(), denominator, grad


@needs_kernel
@pytest.mark.parametrize("penalty", ["l1", "l2", "charbonnier"])
@pytest.mark.parametrize("photometric", [False, True], ids=["plain", "gain and bias"])
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64], ids=["float32", "float64"])
def test_kernel_equals_the_pytorch_expression_and_its_gradient(penalty, photometric, dtype,
                                                                monkeypatch):
    texture, weight, i, j, gain, bias = problem(1, dtype, photometric)
    upstream = torch.linspace(-1.0, 2.0, 8, dtype=dtype)
    ran = []
    monkeypatch.setattr(pairs._PairSums, "apply",
                        lambda *a, _apply=pairs._PairSums.apply: ran.append(1) or _apply(*a))
    fast = value_and_grad(pair_residual_sums, texture, weight, i, j, gain, bias, penalty,
                          upstream)
    assert ran  # the kernel ran
    slow = value_and_grad(pair_residual_sums_reference, texture, weight, i, j, gain, bias,
                          penalty, upstream)
    tol = {"rtol": 1e-5, "atol": 1e-5} if dtype == torch.float32 else {"rtol": 1e-12,
                                                                        "atol": 1e-12}
    for got, expected in zip(fast, slow, strict=True):
        assert got.dtype == dtype and torch.isfinite(got).all()
        torch.testing.assert_close(got, expected, **tol)
    assert (fast[2] != 0).any()


@needs_kernel
@pytest.mark.parametrize("penalty", ["l2", "charbonnier"])
def test_double_backward_goes_through_the_gradients_expression(penalty):
    texture, weight, i, j, gain, bias = problem(2, torch.float64, True, size=(2, 3))
    texture = torch.nan_to_num(texture, nan=0.5).requires_grad_()

    def numerator(t):
        return pair_residual_sums(t, weight, i, j, penalty=penalty, eps=0.05, gain=gain,
                                  bias=bias)[0]

    assert torch.autograd.gradcheck(numerator, (texture,))
    assert torch.autograd.gradgradcheck(numerator, (texture,))


@needs_kernel
def test_the_team_gives_the_same_sums_and_gradient_bit_for_bit(stand_in_team):
    texture, weight, i, j, gain, bias = problem(3, torch.float32, False)
    texture = torch.rand(6, 3, 64, 80, generator=torch.Generator().manual_seed(0))
    weight = (torch.rand(6, 1, 64, 80, generator=torch.Generator().manual_seed(1)) > 0.4)
    weight = weight.float()  # 5120 texels: three slabs of the kernel
    upstream = torch.linspace(-1.0, 2.0, 8)

    stand_in_team.alone()
    alone = value_and_grad(pair_residual_sums, texture, weight, i, j, None, None, "l1",
                           upstream)
    stand_in_team.use(3)
    shared = value_and_grad(pair_residual_sums, texture, weight, i, j, None, None, "l1",
                            upstream)
    assert stand_in_team.requested == [(3, 0), (3, 0)]  # the forward and the backward
    for got, expected in zip(shared, alone, strict=True):
        assert torch.equal(got, expected)


def test_the_pytorch_expression_runs_where_the_kernel_does_not(monkeypatch):
    texture, weight, i, j, gain, bias = problem(4, torch.float64, False)
    monkeypatch.setenv("KORNIA_TPOSE_NATIVE", "0")
    monkeypatch.setattr(pairs._PairSums, "apply", None)  # would fail if called
    numerator, denominator = pair_residual_sums(texture, weight, i, j)
    expected = pair_residual_sums_reference(texture, weight, i, j)
    assert torch.equal(numerator, expected[0]) and torch.equal(denominator, expected[1])
    monkeypatch.delenv("KORNIA_TPOSE_NATIVE")
    half = pair_residual_sums(texture.half(), weight.half(), i, j)  # other dtypes
    assert half[0].dtype == torch.float16


def test_a_frame_paired_with_itself_takes_the_pytorch_expression(monkeypatch):
    texture, weight, _, _, gain, bias = problem(5, torch.float32, True)
    i, j = torch.tensor([0, 2, 3]), torch.tensor([1, 2, 4])  # (2, 2): outputs would alias
    gain, bias = gain[:3], bias[:3]
    monkeypatch.setattr(pairs._PairSums, "apply", None)  # would fail if called
    got = value_and_grad(pair_residual_sums, texture, weight, i, j, gain, bias, "l1",
                         torch.ones(3))
    expected = value_and_grad(pair_residual_sums_reference, texture, weight, i, j, gain,
                              bias, "l1", torch.ones(3))
    for a, b in zip(got, expected, strict=True):
        assert torch.equal(a, b)


@needs_kernel
def test_frames_in_no_pair_get_a_zero_gradient():
    texture, weight, _, _, _, _ = problem(6, torch.float32, False, size=(50, 90))  # 3 slabs
    i, j = torch.tensor([0, 1]), torch.tensor([1, 2])  # frames 3-5 in no pair
    for _ in range(3):  # fresh buffers may hold what earlier tensors left there
        _, _, grad = value_and_grad(pair_residual_sums, texture, weight, i, j, None, None,
                                    "l2", torch.ones(2))
        assert torch.equal(grad[3:], torch.zeros_like(grad[3:]))
        assert (grad[:3] != 0).any()


@needs_kernel
@pytest.mark.parametrize("penalty", ["l1", "l2", "charbonnier"])
@pytest.mark.parametrize("channels", [1, 4])
def test_other_channel_counts_than_three(penalty, channels):
    """Three channels run a loop specialised for them; other counts the general one."""
    gen = torch.Generator().manual_seed(channels)
    texture = torch.rand(4, channels, 30, 40, generator=gen)
    weight = (torch.rand(4, 1, 30, 40, generator=gen) > 0.3).float()
    i, j = torch.tensor([0, 0, 1, 2]), torch.tensor([1, 3, 2, 3])
    gain = 0.5 + torch.rand(4, channels, generator=gen)
    bias = 0.1 * torch.randn(4, channels, generator=gen)
    upstream = torch.linspace(0.5, 2.0, 4)
    fast = value_and_grad(pair_residual_sums, texture, weight, i, j, gain, bias, penalty,
                          upstream)
    slow = value_and_grad(pair_residual_sums_reference, texture, weight, i, j, gain, bias,
                          penalty, upstream)
    for got, expected in zip(fast, slow, strict=True):
        torch.testing.assert_close(got, expected, rtol=1e-5, atol=1e-5)
