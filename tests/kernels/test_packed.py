"""The pre-packed matrix product against the plain one, on each path this CPU has."""

from __future__ import annotations

import copy
import os
import pickle
import subprocess
import sys

import pytest
import torch

from kornia_tpose.kernels import _packed
from kornia_tpose.kernels._packed import (
    MIN_PACKED_ROWS,
    PackedRightOperand,
    mkl_packing_available,
    native_blend_available,
)


@pytest.fixture
def mkl_path(monkeypatch):
    """The MKL packs, whichever path this CPU takes by default."""
    if not mkl_packing_available():
        pytest.skip("needs PyTorch with MKL")
    monkeypatch.setattr(_packed, "_PATH", "mkl packs")


@pytest.fixture
def panels_path(monkeypatch):
    """The native panels, whichever path this CPU takes by default."""
    if not native_blend_available():
        pytest.skip("needs the native blend kernel (x86-64 with AVX2 + FMA)")
    monkeypatch.setattr(_packed, "_PATH", "native avx2 panels")


def _case(rows=16, k=37, m=300, seed=0):
    gen = torch.Generator().manual_seed(seed)
    return torch.randn(rows, k, generator=gen), torch.randn(k, m, generator=gen)


@pytest.mark.usefixtures("mkl_path")
def test_packed_values_are_the_plain_product_bit_for_bit():
    product = PackedRightOperand()
    x, matrix = _case()
    first = product(x, matrix)  # the first call with a batch size does not pack
    assert product._packs == {} and torch.equal(first, x @ matrix)
    for seed in range(3):
        y = _case(seed=seed + 1)[0]
        assert torch.equal(product(y, matrix), y @ matrix)
    assert list(product._packs) == [16]


@pytest.mark.usefixtures("mkl_path")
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


@pytest.mark.usefixtures("mkl_path")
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


@pytest.mark.usefixtures("mkl_path")
def test_packs_per_batch_size_least_recently_used_goes():
    product = PackedRightOperand(capacity=2)
    _, matrix = _case()
    for rows in (8, 8, 16, 16, 8, 32, 32):
        x = _case(rows=rows)[0]
        assert torch.equal(product(x, matrix), x @ matrix)
    assert list(product._packs) == [8, 32]
    product.clear()
    assert product._packs == {}


@pytest.mark.usefixtures("mkl_path")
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


@pytest.mark.usefixtures("mkl_path")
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


# ---------------------------------------------------------------- the native panels


def _within_rounding(got: torch.Tensor, x: torch.Tensor, matrix: torch.Tensor) -> bool:
    """Whether ``got`` is ``x @ matrix`` up to float32 rounding of a K-term sum.

    The float64 product is the reference; a sum of K float32 products, each rounded
    once, is within ``K u sum_k |x_k m_k|`` of it (u = 2^-24, to first order).
    """
    exact = x.double() @ matrix.double()
    bound = matrix.shape[0] * 2.0**-24 * (x.double().abs() @ matrix.double().abs()) * 1.01
    return bool(((got.double() - exact).abs() <= bound).all())


@pytest.mark.usefixtures("panels_path")
@pytest.mark.parametrize(("rows", "k", "m"), [
    (1, 5, 7), (6, 37, 16), (7, 37, 300), (64, 218, 20670), (97, 30, 33), (200, 1, 17),
    (1, 37, 300), (2, 37, 300), (3, 37, 100), (9, 37, 100), (98, 20, 70),
])
def test_panels_are_the_product_up_to_rounding(rows, k, m):
    """Every row block (6 rows, the last partial: below 4 rows over several panels at
    once) and panel (16 columns, the last partial), beyond one row block of 96 rows too,
    against the float64 product."""
    product = PackedRightOperand()
    x, matrix = _case(rows, k, m)
    for _ in range(2):  # the call that packs and one with the pack
        got = product(x, matrix)
        assert got.shape == (rows, m) and got.dtype == torch.float32
        assert _within_rounding(got, x, matrix)
    assert product._panels is not None and product._packs == {}


@pytest.mark.usefixtures("panels_path")
def test_panels_of_empty_and_strided_operands():
    product = PackedRightOperand()
    x, matrix = _case(9, 12, 40)
    assert product(x[:0], matrix).shape == (0, 40)
    assert torch.equal(product(torch.randn(3, 0), torch.randn(0, 5)), torch.zeros(3, 5))
    assert product(x, matrix[:, :0]).shape == (9, 0)
    wide = torch.randn(40, 12)  # a transposed view of a matrix, and a strided batch
    assert _within_rounding(product(x, wide.t()), x, wide.t())
    batch = torch.randn(12, 9).t()
    assert _within_rounding(product(batch, matrix), batch, matrix)


@pytest.mark.usefixtures("panels_path")
def test_panel_rows_do_not_depend_on_the_batch_nor_the_threads():
    product = PackedRightOperand()
    x, matrix = _case(100, 37, 300)
    whole = product(x, matrix)
    for row in (0, 5, 6, 95, 96, 99):  # first, last of a sliver and of a row block
        assert torch.equal(product(x[row:row + 1], matrix)[0], whole[row])
    for rows in (2, 3):  # the narrow slivers (below 4 rows) against the six-row ones
        assert torch.equal(product(x[6:6 + rows], matrix), whole[6:6 + rows])
    threads = torch.get_num_threads()
    try:
        torch.set_num_threads(1)
        alone = product(x, matrix)
    finally:
        torch.set_num_threads(threads)
    assert torch.equal(alone, whole)


@pytest.mark.usefixtures("panels_path")
def test_panels_follow_the_matrix():
    product = PackedRightOperand()
    x, matrix = _case()
    product(x, matrix)
    panels = product._panels[2]
    product(x[:3], matrix)  # every batch size uses the same panels
    assert product._panels[2] is panels
    matrix.mul_(2)  # in place: the version counter moves, the panels are remade
    assert _within_rounding(product(x, matrix), x, matrix)
    assert product._panels[2] is not panels
    other = matrix.clone()  # another tensor: its own panels
    other[0] += 1
    assert _within_rounding(product(x, other), x, other)
    assert _within_rounding(product(x, matrix), x, matrix)
    product.clear()
    assert product._panels is None


@pytest.mark.usefixtures("panels_path")
def test_panel_gradients_and_double_backward():
    product = PackedRightOperand()
    x, matrix = _case()
    xs = [x.clone().requires_grad_() for _ in range(2)]
    g = torch.randn(16, 300)
    (ga,) = torch.autograd.grad((product(xs[0], matrix) * g).sum(), xs[0])
    (gb,) = torch.autograd.grad(((xs[1] @ matrix) * g).sum(), xs[1])
    assert product._panels is not None
    torch.testing.assert_close(ga, gb)
    gg = torch.randn(16, 300, requires_grad=True)
    (gc,) = torch.autograd.grad(product(xs[0], matrix), xs[0], gg, create_graph=True)
    (second,) = torch.autograd.grad(gc.sum(), gg)
    torch.testing.assert_close(second, torch.ones(16, 37) @ matrix)


@pytest.mark.usefixtures("panels_path")
def test_no_panels_where_they_do_not_apply():
    product = PackedRightOperand()
    x, matrix = _case()
    for a, b in [(x.double(), matrix.double()), (x, matrix.clone().requires_grad_())]:
        assert torch.equal(product(a, b), a @ b)
    got = torch.func.vmap(lambda rows: product(rows, matrix))(x.view(2, 8, 37))
    torch.testing.assert_close(got, (x @ matrix).view(2, 8, 300))
    assert product._panels is None


def test_native_blend_is_turned_off_by_the_environment():
    code = ("from kornia_tpose.kernels._packed import blend_path, native_blend_available, "
            "mkl_packing_available as mkl\n"
            "print(native_blend_available(), blend_path() == ('mkl packs' if mkl() else 'plain'))")
    env = {**os.environ, "KORNIA_TPOSE_NATIVE": "0"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         check=True)
    assert out.stdout.split() == ["False", "True"]
