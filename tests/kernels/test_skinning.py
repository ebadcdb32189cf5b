"""The narrow functions of kornia_tpose.kernels against their documented references."""

from __future__ import annotations

import copy
import pickle

import numpy as np
import pytest
import torch

import kornia_tpose.kernels as kernels
from kornia_tpose.geometry.rotations import axis_angle_to_rotmat
from kornia_tpose.kernels import KernelCache, blend_path, blend_product, skin, skin_and_place
from kornia_tpose.kernels._dense import offset_basis


@pytest.fixture(params=["one block", "blocks of 4 vertices"])
def blocks(request, monkeypatch):
    """Skinning in one block, or in many small ones (as for SMPL-size meshes)."""
    import kornia_tpose.kernels._dense as module

    if request.param != "one block":
        monkeypatch.setattr(module, "_MIN_BLOCK", 1)
        monkeypatch.setattr(module, "_BLOCK_BYTES", 12 * 2 * 4 * 8)
    return request.param


def problem(dtype, b=3, n=13, j=5, seed=0):
    rng = np.random.default_rng(seed)
    t = lambda x: torch.as_tensor(x, dtype=dtype)  # noqa: E731
    rot = axis_angle_to_rotmat(t(rng.normal(size=(b, j, 3))))
    transforms = torch.cat([rot, t(rng.normal(size=(b, j, 3, 1)))], dim=-1)
    weights = t(rng.random((n, j)) * 1.3)  # rows need not sum to one
    vertices = t(rng.normal(size=(b, 3, n)))
    rotation = axis_angle_to_rotmat(t(rng.normal(size=(b, 3))))
    return transforms, weights, vertices, rotation, t(rng.normal(size=(b, 3))), t(
        rng.normal(size=(b, 3)))


def reference_skin(transforms, weights, vertices):
    """The documented reference of ``skin``."""
    return (torch.einsum("nj,bjik,bkn->bin", weights, transforms[..., :3], vertices)
            + torch.einsum("nj,bji->bin", weights, transforms[..., 3]))


def tolerance(dtype):
    return {"atol": 1e-5, "rtol": 1e-5} if dtype == torch.float32 else {"atol": 1e-12, "rtol": 0}


def test_skin_matches_its_reference(dtype, blocks):
    transforms, weights, vertices, *_ = problem(dtype)
    torch.testing.assert_close(skin(transforms, weights, vertices),
                               reference_skin(transforms, weights, vertices), **tolerance(dtype))


@pytest.mark.parametrize("with_transl", [False, True], ids=["no transl", "transl"])
@pytest.mark.parametrize("with_cache", [False, True], ids=["no cache", "cache"])
def test_skin_and_place_matches_its_reference_values_and_gradients(dtype, blocks, with_transl,
                                                                    with_cache):
    inputs = list(problem(dtype, seed=1))
    if not with_transl:
        inputs = inputs[:5]
    leaves = [x.clone().requires_grad_() for x in inputs]
    refs = [x.clone().requires_grad_() for x in inputs]
    cache = KernelCache() if with_cache else None

    def run(args, reference):
        transforms, weights, vertices, rotation, shift = args[:5]
        transl = args[5] if with_transl else None
        if reference:
            canonical = reference_skin(transforms, weights, vertices).transpose(1, 2)
            s = weights.sum(-1)
            posed = canonical @ rotation.transpose(1, 2) + s[:, None] * shift[:, None]
            return canonical, posed if transl is None else posed + transl[:, None]
        return skin_and_place(transforms, vertices, weights, rotation=rotation, shift=shift,
                              transl=transl, cache=cache)

    got, expected = run(leaves, False), run(refs, True)
    for a, e in zip(got, expected, strict=True):
        torch.testing.assert_close(a, e, **tolerance(dtype))
        assert a.is_contiguous() and a.shape == e.shape
    gen = torch.Generator().manual_seed(2)
    g = [torch.randn(e.shape, generator=gen, dtype=dtype) for e in expected]
    grads = torch.autograd.grad(sum((a * w).sum() for a, w in zip(got, g, strict=True)), leaves)
    ref_grads = torch.autograd.grad(sum((e * w).sum() for e, w in zip(expected, g, strict=True)),
                                    refs)
    for a, e in zip(grads, ref_grads, strict=True):
        torch.testing.assert_close(a, e, **tolerance(dtype))


def test_launches_on_a_device_do_not_grow_with_the_batch():
    # On a device every block of vertices costs kernel launches: blocks there hold a
    # whole batch (the CPU's cache-sized ones would be 3 and 11 blocks of SMPL here).
    from kornia_tpose.body.synthetic import synthetic_smpl
    from tests.simulated_device import SimulatedDevice

    body, counts = synthetic_smpl(), []
    for batch in (64, 256):
        pose = 0.1 * torch.randn(batch, 24, 3, generator=torch.Generator().manual_seed(0))
        expected = pose.clone().requires_grad_()
        reference = body(pose=expected)
        reference.vertices.square().sum().backward()
        with SimulatedDevice() as sim:
            on_device = pose.to(sim.device).requires_grad_()
            out = synthetic_smpl().to(sim.device)(pose=on_device)
            out.vertices.square().sum().backward()
            counts.append(sum(sim.ops.values()))
            vertices, grad = out.vertices.cpu(), on_device.grad.cpu()
        torch.testing.assert_close(vertices, reference.vertices)
        torch.testing.assert_close(grad, expected.grad, rtol=1e-4, atol=1e-3)
    assert counts[1] == counts[0]


def test_skin_and_place_gradgradcheck():
    transforms, weights, vertices, rotation, shift, transl = (
        x.requires_grad_() for x in problem(torch.float64, b=2, n=5, j=3, seed=3))

    def f(*args):
        return skin_and_place(args[0], args[1], args[2], rotation=args[3], shift=args[4],
                              transl=args[5], cache=KernelCache())

    args = (transforms, vertices, weights, rotation, shift, transl)
    assert torch.autograd.gradcheck(f, args, fast_mode=True)
    assert torch.autograd.gradgradcheck(f, args, fast_mode=True)


def test_bad_shapes_name_the_argument():
    transforms, weights, vertices, rotation, shift, _ = problem(torch.float32)
    with pytest.raises(ValueError, match="transforms"):
        skin(transforms[..., :3], weights, vertices)
    with pytest.raises(ValueError, match="vertices"):
        skin(transforms, weights, vertices.transpose(1, 2))
    with pytest.raises(ValueError, match="lbs_weights"):
        skin(transforms, weights[None], vertices)
    with pytest.raises(TypeError, match="vertices"):
        skin_and_place(transforms, vertices.long(), weights, rotation=rotation, shift=shift)
    with pytest.raises(ValueError, match=r"coefficients \(3, 4\) and matrix \(5, 6\)"):
        blend_product(torch.ones(3, 4), torch.ones(5, 6))
    with pytest.raises(TypeError, match="matrix"):
        blend_product(torch.ones(3, 4), torch.ones(4, 6, dtype=torch.int64))


@pytest.mark.parametrize("rows", [1, 8, 64])
def test_blend_product_equals_the_plain_product(rows):
    """Bit for bit on the MKL packs and the plain path; up to float32 rounding of the sum
    on the native panels (float64 product as the reference)."""
    gen = torch.Generator().manual_seed(rows)
    matrix = torch.randn(30, 200, generator=gen)
    cache = KernelCache()
    for _ in range(3):  # the first call, the one that packs, and one with the pack
        x = torch.randn(rows, 30, generator=gen)
        got = blend_product(x, matrix, cache=cache)
        if blend_path() == "native avx2 panels":
            exact = x.double() @ matrix.double()
            bound = 30 * 2.0**-24 * (x.double().abs() @ matrix.double().abs()) * 1.01
            assert ((got.double() - exact).abs() <= bound).all()
        else:
            assert torch.equal(got, x @ matrix)
    x = torch.randn(rows, 30, generator=gen, dtype=torch.float64)
    assert torch.equal(blend_product(x, matrix.double(), cache=cache), x @ matrix.double())


def test_the_cache_keeps_the_offset_basis_of_a_tensor_and_remakes_it_on_change():
    cache = KernelCache()
    sums = torch.rand(6, dtype=torch.float64)
    basis = cache.offset_basis(sums)
    assert torch.equal(basis, offset_basis(sums))
    assert cache.offset_basis(sums) is basis
    sums.mul_(2.0)  # an in-place change
    again = cache.offset_basis(sums)
    assert again is not basis and torch.equal(again, offset_basis(sums))
    assert cache.offset_basis(sums.clone()) is not again  # another tensor
    leaf = sums.clone().requires_grad_()
    assert cache.offset_basis(leaf).requires_grad  # a gradient flows: nothing kept
    for clone in (copy.deepcopy(cache), pickle.loads(pickle.dumps(cache))):
        assert clone._basis is None and clone._skinning._entry is None
    cache.clear()
    assert cache._basis is None


def test_a_body_forward_keeps_its_weight_sums_and_offset_basis(monkeypatch):
    """The body layer passes no row sums: skin_and_place takes the cache's, kept between calls.

    (Sums made anew per call would be another tensor each time, and the basis made from
    them would be remade on every forward.)
    """
    import kornia_tpose.kernels.cache as cache_module
    from kornia_tpose.body.synthetic import synthetic_smpl

    builds = []
    real = cache_module.offset_basis
    monkeypatch.setattr(cache_module, "offset_basis",
                        lambda sums: builds.append(sums) or real(sums))
    body = synthetic_smpl()
    for _ in range(3):
        body(pose=0.1 * torch.ones(2, 24, 3))
    assert len(builds) == 1
    assert builds[0] is body.weight_sums
    torch.testing.assert_close(builds[0], body.lbs_weights.sum(-1), rtol=0, atol=0)


def test_offset_basis_matches_loop(dtype):
    s = torch.as_tensor(np.random.default_rng(7).random(5), dtype=dtype)
    c = torch.as_tensor(np.random.default_rng(8).normal(size=(2, 6)), dtype=dtype)
    got = (c @ offset_basis(s)).view(2, 5, 3)
    expected = torch.zeros(2, 5, 3, dtype=dtype)
    for b in range(2):
        for n in range(5):
            expected[b, n] = s[n] * c[b, :3] + c[b, 3:]
    torch.testing.assert_close(got, expected)
    with pytest.raises(ValueError, match="weight_sums"):
        offset_basis(torch.ones(5, 1, dtype=dtype))
    with pytest.raises(TypeError, match="weight_sums"):
        offset_basis(torch.ones(5, dtype=torch.int64))


def test_the_public_names_are_the_narrow_functions():
    assert sorted(kernels.__all__) == ["KernelCache", "blend_path", "blend_product",
                                       "clear_caches", "native_available",
                                       "native_blend_available",
                                       "native_occlusion", "native_occlusion_available",
                                       "native_pairs_available", "native_path", "run_chunks",
                                       "skin", "skin_and_place"]
    assert kernels.native_path() in ("pytorch", "native avx2", "native avx512")
    assert (kernels.native_path() == "pytorch") == (not kernels.native_available())
