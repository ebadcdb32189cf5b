"""Skinning, placement and the blend-shape product under the ``torch.func`` transforms.

A custom ``torch.autograd.Function`` without ``setup_context`` cannot run under them, so
there the plain PyTorch expressions run (no custom function, nothing kept). Each
transform's result is checked against ordinary autograd on the same function (which goes
through the hand-written backwards, and the native kernel where it runs), in float64.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

import kornia_tpose.kernels._native as fs
from kornia_tpose.body.synthetic import synthetic_smpl
from kornia_tpose.geometry.rotations import axis_angle_to_rotmat
from kornia_tpose.kernels import KernelCache, skin, skin_and_place

DTYPE = torch.float64
TOL = {"atol": 1e-10, "rtol": 1e-10}


@pytest.fixture(params=["native", "pytorch"])
def path(request, monkeypatch):
    """Outside the transforms: the native kernel where it runs, or the PyTorch path."""
    if request.param == "pytorch":
        monkeypatch.setattr(fs, "_AVAILABLE", False)
        monkeypatch.setattr(fs, "_AVAILABLE_F64", False)
        monkeypatch.setenv("KORNIA_TPOSE_NATIVE", "0")
    elif not fs._AVAILABLE_F64:
        pytest.skip("the float64 variant of the native kernel does not run here")
    return request.param


def problem(b=2, n=7, j=4, seed=0):
    rng = np.random.default_rng(seed)
    t = lambda x: torch.as_tensor(x, dtype=DTYPE)  # noqa: E731
    transforms = torch.cat([axis_angle_to_rotmat(t(rng.normal(size=(b, j, 3)))),
                            t(rng.normal(size=(b, j, 3, 1)))], dim=-1)
    weights = t(rng.random((n, j)))
    weights[weights < 0.3] = 0.0  # sparse, as a body's: the native kernel takes them
    weights[:, 0] += 0.1
    vertices = t(rng.normal(size=(b, 3, n)))
    rotation = axis_angle_to_rotmat(t(rng.normal(size=(b, 3))))
    return (transforms, weights, vertices, rotation, t(rng.normal(size=(b, 3))),
            t(rng.normal(size=(b, 3))))


def autograd_grads(function, args):
    leaves = [a.clone().requires_grad_() for a in args]
    return torch.autograd.grad(function(*leaves), leaves)


@pytest.mark.parametrize("with_cache", [False, True], ids=["no cache", "cache"])
def test_grad_and_jacrev_equal_autograd(path, with_cache):
    transforms, weights, vertices, rotation, shift, transl = problem()
    gen = torch.Generator().manual_seed(1)
    g_skin = torch.randn(2, 3, 7, generator=gen, dtype=DTYPE)
    g_canonical, g_posed = (torch.randn(2, 7, 3, generator=gen, dtype=DTYPE) for _ in "ab")
    cache = KernelCache() if with_cache else None

    def skinned(t, w, v):
        return (skin(t, w, v) * g_skin).sum()

    def placed(t, w, v, r, s, c):
        canonical, posed = skin_and_place(t, v, w, rotation=r, shift=s, transl=c, cache=cache)
        return (canonical * g_canonical).sum() + (posed * g_posed).sum()

    for function, args in ((skinned, (transforms, weights, vertices)),
                           (placed, (transforms, weights, vertices, rotation, shift, transl))):
        expected = autograd_grads(function, args)
        got = torch.func.grad(function, argnums=tuple(range(len(args))))(*args)
        for a, e in zip(got, expected, strict=True):
            torch.testing.assert_close(a, e, **TOL)

    def posed(t, w):
        return skin_and_place(t, vertices, w, rotation=rotation, shift=shift,
                              weight_sums=w.sum(-1), cache=cache)[1]

    got = torch.func.jacrev(posed, argnums=(0, 1))(transforms, weights)
    expected = torch.autograd.functional.jacobian(posed, (transforms, weights))
    for a, e in zip(got, expected, strict=True):
        torch.testing.assert_close(a, e, **TOL)
    got = torch.func.jacrev(lambda v: skin(transforms, weights, v))(vertices)
    expected = torch.autograd.functional.jacobian(lambda v: skin(transforms, weights, v),
                                                  vertices)
    torch.testing.assert_close(got, expected, **TOL)


def test_vmap_equals_the_batched_call(path):
    transforms, weights, vertices, rotation, shift, transl = problem(b=3)
    cache = KernelCache()
    got = torch.func.vmap(lambda t, v: skin(t[None], weights, v[None])[0])(transforms, vertices)
    torch.testing.assert_close(got, skin(transforms, weights, vertices), **TOL)

    def one(t, v, r, s, c):
        canonical, posed = skin_and_place(t[None], v[None], weights, rotation=r[None],
                                          shift=s[None], transl=c[None], cache=cache)
        return canonical[0], posed[0]

    got = torch.func.vmap(one)(transforms, vertices, rotation, shift, transl)
    expected = skin_and_place(transforms, vertices, weights, rotation=rotation, shift=shift,
                              transl=transl, cache=cache)
    for a, e in zip(got, expected, strict=True):
        torch.testing.assert_close(a, e, **TOL)
    # weights batched too (a batch of bodies)
    stack = torch.stack([weights, weights.flip(0)])
    got = torch.func.vmap(lambda w: skin(transforms, w, vertices))(stack)
    for k in range(2):
        torch.testing.assert_close(got[k], skin(transforms, stack[k], vertices), **TOL)


def test_a_body_under_the_transforms_equals_autograd(path):
    """Through the body: blend_product, skin_and_place and the cache, as a model calls them."""
    body = synthetic_smpl(dtype=DTYPE)
    pose = torch.randn(2, 24, 3, generator=torch.Generator().manual_seed(2), dtype=DTYPE) * 0.3
    weights = torch.linspace(-1.0, 1.0, 3 * body.num_vertices, dtype=DTYPE).view(-1, 3)

    def loss(p):
        out = body(pose=p)
        return (out.vertices * weights).sum() + out.canonical_vertices.square().sum()

    for _ in range(3):  # warm: the packs and the slots kept between calls are in use
        (expected,) = autograd_grads(loss, (pose,))
    torch.testing.assert_close(torch.func.grad(loss)(pose), expected, **TOL)
    few = lambda p: body(pose=p).vertices[:, :5]  # noqa: E731
    torch.testing.assert_close(torch.func.jacrev(few)(pose),
                               torch.autograd.functional.jacobian(few, pose), **TOL)
    # the value checks step aside under vmap (their branches cannot read batched values)
    got = torch.func.vmap(lambda p: body(pose=p[None]).vertices[0])(pose)
    torch.testing.assert_close(got, body(pose=pose).vertices, **TOL)
    both = torch.func.vmap(torch.func.grad(lambda p: loss(p[None])))(pose)
    torch.testing.assert_close(both, expected, **TOL)
