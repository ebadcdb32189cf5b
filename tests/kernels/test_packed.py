"""The pre-packed matrix product against the plain one."""

from __future__ import annotations

import copy
import pickle

import pytest
import torch

from kornia_tpose.kernels._packed import MIN_PACKED_ROWS, PackedRightOperand, mkl_packing_available

needs_mkl = pytest.mark.skipif(not mkl_packing_available(), reason="needs PyTorch with MKL")


def _case(rows=16, k=37, m=300, seed=0):
    gen = torch.Generator().manual_seed(seed)
    return torch.randn(rows, k, generator=gen), torch.randn(k, m, generator=gen)


@needs_mkl
def test_packed_values_are_the_plain_product_bit_for_bit():
    product = PackedRightOperand()
    x, matrix = _case()
    first = product(x, matrix)  # the first call with a batch size does not pack
    assert product._packs == {} and torch.equal(first, x @ matrix)
    for seed in range(3):
        y = _case(seed=seed + 1)[0]
        assert torch.equal(product(y, matrix), y @ matrix)
    assert list(product._packs) == [16]


@needs_mkl
def test_packed_gradients_and_double_backward():
    product = PackedRightOperand()
    x, matrix = _case()
    product(x, matrix)
    xs = [x.clone().requires_grad_() for _ in range(2)]
    g = torch.randn(16, 300)
    packed, plain = product(xs[0], matrix), xs[1] @ matrix
    assert list(product._packs) == [16]
    (ga,) = torch.autograd.grad((packed * g).sum(), xs[0])
    (gb,) = torch.autograd.grad((plain * g).sum(), xs[1])
    torch.testing.assert_close(ga, gb)
    # the backward is differentiable (double backward, through the output gradient)
    gg = torch.randn(16, 300, requires_grad=True)
    (gc,) = torch.autograd.grad(product(xs[0], matrix), xs[0], gg, create_graph=True)
    (second,) = torch.autograd.grad(gc.sum(), gg)
    torch.testing.assert_close(second, torch.ones(16, 37) @ matrix)


@needs_mkl
def test_packs_follow_the_matrix():
    product = PackedRightOperand()
    x, matrix = _case()
    for _ in range(2):
        product(x, matrix)
    matrix.mul_(2)  # in place: the version counter moves, the pack is remade
    assert torch.equal(product(x, matrix), x @ matrix)
    other = matrix.clone()  # another tensor: its own pack
    other[0] += 1
    assert torch.equal(product(x, other), x @ other)
    assert torch.equal(product(x, matrix), x @ matrix)


@needs_mkl
def test_packs_per_batch_size_least_recently_used_goes():
    product = PackedRightOperand(capacity=2)
    _, matrix = _case()
    for rows in (8, 8, 16, 16, 8, 32, 32):
        x = _case(rows=rows)[0]
        assert torch.equal(product(x, matrix), x @ matrix)
    assert list(product._packs) == [8, 32]
    product.clear()
    assert product._packs == {}


@needs_mkl
def test_plain_product_where_packs_do_not_apply():
    product = PackedRightOperand()
    x, matrix = _case()
    cases = [
        (x[: MIN_PACKED_ROWS - 1], matrix),  # too few rows to gain
        (x.double(), matrix.double()),  # MKL packs float32 only
        (x, matrix.clone().requires_grad_()),  # a trained matrix
    ]
    for a, b in cases:
        for _ in range(3):
            assert torch.allclose(product(a, b), a @ b)
    assert product._packs == {}
    # inside torch.func transforms (no batching rule for the MKL operator)
    for _ in range(3):
        got = torch.func.vmap(lambda rows: product(rows, matrix))(x.view(2, 8, 37))
        torch.testing.assert_close(got, (x @ matrix).view(2, 8, 300))
    jac = torch.func.jacrev(lambda a: product(a, matrix))(x[:4])
    assert jac.shape == (4, 300, 4, 37)


@needs_mkl
def test_copies_and_pickles_start_without_packs():
    product = PackedRightOperand(capacity=3)
    x, matrix = _case()
    for _ in range(2):
        product(x, matrix)
    assert list(product._packs) == [16]
    for clone in (copy.deepcopy(product), pickle.loads(pickle.dumps(product))):
        assert clone.capacity == 3 and clone._packs == {}
        for _ in range(2):
            assert torch.equal(clone(x, matrix), x @ matrix)


def test_bad_capacity():
    with pytest.raises(ValueError, match="capacity"):
        PackedRightOperand(capacity=0)
