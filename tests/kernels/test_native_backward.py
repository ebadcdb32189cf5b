"""The native kernel's backward of the skinning against loops and the PyTorch path.

``FusedSkinning.backward`` computes the gradients of the blend-and-skin half (the
transforms ``flat`` and the rest vertices) with each vertex's nonzero weights only; the
PyTorch path (``_skin_grads``) multiplies by all ``J`` of them. Both must give the loop
reference's values; the kernel's must not depend on the thread count; a double backward
and a gradient of the weights must still take the PyTorch path.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
from test_native import needs_native, problem, sparse_weights

import kornia_tpose.kernels._native as fs
from kornia_tpose.body.lbs import articulate
from kornia_tpose.kernels import KernelCache
from kornia_tpose.kernels._dense import _skin_grads
from kornia_tpose.kernels._native import FusedSkinning, skinning_slots

pytestmark = needs_native


def loop_backward(flat, weights, v, g):
    """``dL/dflat`` and ``dL/dv`` of ``canon[b, i, n] = T[3 k + i] vh_k`` by loops, float64."""
    flat, weights, v, g = (np.asarray(x, dtype=np.float64) for x in (flat, weights, v, g))
    b, n, j = v.shape[0], v.shape[2], flat.shape[1]
    grad_flat, grad_v = np.zeros((b * 12, j)), np.zeros_like(v)
    for e in range(b):
        for m in range(n):
            t = flat[e * 12:(e + 1) * 12] @ weights[m]  # (12,) entries 3 k + i
            vh = [v[e, 0, m], v[e, 1, m], v[e, 2, m], 1.0]
            for k in range(3):
                grad_v[e, k, m] = sum(t[3 * k + i] * g[e, i, m] for i in range(3))
            for k in range(4):
                for i in range(3):
                    grad_flat[e * 12 + 3 * k + i] += weights[m] * g[e, i, m] * vh[k]
    return grad_flat, grad_v


def _case(b, n, j, max_nonzero, dtype, seed=0, transposed=True):
    rng = np.random.default_rng(seed)
    weights = torch.as_tensor(sparse_weights(rng, n, j, max_nonzero), dtype=dtype)
    flat = torch.as_tensor(rng.normal(size=(b * 12, j)), dtype=dtype)
    v = torch.as_tensor(rng.normal(size=(b, 3, n)), dtype=dtype)
    g = torch.as_tensor(rng.normal(size=(b, n, 3)), dtype=dtype)
    g = g.transpose(1, 2) if transposed else g.transpose(1, 2).contiguous()
    return flat, weights, v, g


def _skip_without(dtype):
    if dtype == torch.float64 and not fs._AVAILABLE_F64:
        pytest.skip("the float64 variant needs AVX2 + FMA")


@pytest.mark.parametrize(("b", "n", "j", "max_nonzero"), [
    (1, 1, 1, 1), (2, 37, 9, 4), (3, 101, 24, 8), (2, 50, 32, 3), (0, 5, 4, 2),
])
@pytest.mark.parametrize("transposed", [True, False], ids=["grad (B, N, 3)", "grad (B, 3, N)"])
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64], ids=["float32", "float64"])
def test_backward_matches_loops_and_the_pytorch_path(b, n, j, max_nonzero, transposed, dtype):
    _skip_without(dtype)
    flat, weights, v, g = _case(b, n, j, max_nonzero, dtype, transposed=transposed)
    got = FusedSkinning().backward(flat, skinning_slots(weights), v, g, True)
    assert got is not None
    pytorch = _skin_grads(flat, weights, v, g, (True, False, True))
    loops = loop_backward(flat, weights, v, g)
    tol = {"atol": 1e-4, "rtol": 1e-5} if dtype == torch.float32 else {"atol": 1e-11, "rtol": 0}
    for a, p, r in zip(got, (pytorch[0], pytorch[2]), loops, strict=True):
        assert a.dtype == dtype and a.shape == p.shape
        torch.testing.assert_close(a, torch.as_tensor(r, dtype=dtype), **tol)
        torch.testing.assert_close(a, p, **tol)


def test_backward_without_the_vertices_gives_the_same_transforms_gradient():
    flat, weights, v, g = _case(3, 40, 9, 4, torch.float32)
    slots = skinning_slots(weights)
    both = FusedSkinning().backward(flat, slots, v, g, True)
    alone = FusedSkinning().backward(flat, slots, v, g, False)
    assert alone[1] is None and torch.equal(alone[0], both[0])


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64], ids=["float32", "float64"])
def test_a_team_of_threads_gives_the_calling_threads_values_bit_for_bit(dtype, stand_in_team):
    _skip_without(dtype)
    flat, weights, v, g = _case(5, 300, 24, 4, dtype, seed=3)
    slots = skinning_slots(weights)
    stand_in_team.alone()
    alone = FusedSkinning().backward(flat, slots, v, g, True)
    stand_in_team.use(3)
    shared = FusedSkinning().backward(flat, slots, v, g, True)
    assert stand_in_team.requested == [(3, 0)]
    for a, e in zip(shared, alone, strict=True):
        assert torch.equal(a, e)


def test_it_declines_what_it_does_not_take(monkeypatch):
    flat, weights, v, g = _case(2, 20, 9, 3, torch.float32)
    slots, fused = skinning_slots(weights), FusedSkinning()
    assert fused.backward(flat.double(), slots, v.double(), g.double(), True) is None  # slots f32
    assert fused.backward(flat, slots, v, g.double(), True) is None
    many = torch.zeros(24, 40)
    assert fused.backward(many, slots, v, g, True) is None  # 40 joints: beyond the table
    monkeypatch.setenv("KORNIA_TPOSE_NATIVE", "0")
    assert fused.backward(flat, slots, v, g, True) is None


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64], ids=["float32", "float64"])
def test_articulate_gradients_through_the_kernels_backward(dtype, monkeypatch):
    """With weights that take no gradient (a body's buffer) the kernel's backward runs; its
    gradients are the PyTorch path's. Counted: the backward was asked and answered."""
    _skip_without(dtype)
    rotmats, v_posed, rest, parents, weights, transl = problem(5, 4, 60, 24, 4, True)
    rotmats, v_posed, rest, weights, transl = (
        x.to(dtype) for x in (rotmats, v_posed, rest, weights, transl))
    calls = []
    original = FusedSkinning.backward

    def counted(self, *args):
        out = original(self, *args)
        calls.append(out is not None)
        return out

    monkeypatch.setattr(FusedSkinning, "backward", counted)
    gen = torch.Generator().manual_seed(4)
    g_posed = torch.randn(4, 60, 3, generator=gen, dtype=dtype)
    g_canonical = torch.randn(4, 60, 3, generator=gen, dtype=dtype)

    def grads(cache):
        leaves = [x.clone().requires_grad_() for x in (rotmats, v_posed, rest, transl)]
        out = articulate(leaves[0], leaves[1], leaves[2], parents, weights, transl=leaves[3],
                         cache=cache)
        loss = (out.vertices * g_posed).sum() + (out.canonical_vertices * g_canonical).sum()
        return torch.autograd.grad(loss + out.joints.square().sum(), leaves)

    got, expected = grads(KernelCache()), grads(None)
    assert calls == [True]
    atol = 2e-5 if dtype == torch.float32 else 1e-12
    for a, e in zip(got, expected, strict=True):
        scale = float(e.abs().max()) + 1.0
        torch.testing.assert_close(a / scale, e / scale, atol=atol, rtol=0)


def test_second_order_and_weight_gradients(monkeypatch):
    """A backward with ``create_graph`` takes the PyTorch path's differentiable formulas
    (the kernel is not asked); the second backward may ask it for the first-order pass
    through the forward, and the second-order gradients equal the PyTorch path's. A
    gradient of the weights is the PyTorch path's (the kernel is not asked)."""
    calls = []
    original = FusedSkinning.backward
    monkeypatch.setattr(FusedSkinning, "backward",
                        lambda self, *a: calls.append(1) or original(self, *a))
    rotmats, v_posed, rest, parents, weights, _ = problem(6, 3, 50, 24, 4, False)

    def second_order(cache):
        leaves = [x.clone().requires_grad_() for x in (rotmats, v_posed, rest)]
        out = articulate(*leaves, parents, weights, cache=cache)
        first = torch.autograd.grad(out.vertices.square().sum(), leaves, create_graph=True)
        asked = len(calls)
        return asked, torch.autograd.grad(sum(g.square().sum() for g in first), leaves)

    asked, got = second_order(KernelCache())
    assert asked == 0 and calls  # the create_graph pass did not ask; the second one did
    _, expected = second_order(None)
    for a, e in zip(got, expected, strict=True):
        scale = float(e.abs().max()) + 1.0
        torch.testing.assert_close(a / scale, e / scale, atol=1e-12, rtol=0)
    calls.clear()
    leaf = weights.clone().requires_grad_()
    out = articulate(rotmats, v_posed, rest, parents, leaf, cache=KernelCache())
    out.vertices.sum().backward()
    assert calls == [] and leaf.grad is not None
