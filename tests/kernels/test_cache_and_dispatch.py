"""Kernel behaviours the rest of the suite left open, each against an independent reference.

Found by planting bugs (``benchmarks/mutation.py``): every
test here fails on one of them and passes on the real code.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

import kornia_tpose.kernels._native as native
import kornia_tpose.kernels._packed as packed
import kornia_tpose.kernels.occlusion as occlusion
from kornia_tpose.kernels import KernelCache, skin_and_place
from kornia_tpose.kernels.parallel import run_chunks
from kornia_tpose.texture import texel_occlusion_naive


@pytest.fixture
def two_threads():
    """torch's intra-op threads set to two for the test (run_chunks' threaded path)."""
    previous = torch.get_num_threads()
    torch.set_num_threads(2)
    yield
    torch.set_num_threads(previous)


def test_run_chunks_on_two_threads_raises_the_error_of_a_chunk(two_threads):
    done = []

    def work(part):
        if part.start == 2:
            raise ValueError("chunk 2 failed")
        done.append(part.start)

    with pytest.raises(ValueError, match="chunk 2 failed"):
        run_chunks(work, [slice(i, i + 1) for i in range(4)], torch.device("cpu"))
    assert sorted(done) == [0, 1, 3]  # the other chunks ran


@pytest.mark.parametrize("path", ["mkl packs", "native avx2 panels"])
def test_a_pack_is_not_reused_for_another_tensor_at_the_same_address(monkeypatch, path):
    """A new tensor over the same memory (here numpy's buffer, rewritten meanwhile) has
    the same address, version 0, shape and strides as the one packed: only the tensor's
    identity tells them apart (MKL's packs and the native panels alike)."""
    if not (packed._AVAILABLE if path == "mkl packs" else packed.native_blend_available()):
        pytest.skip(f"no {path} here")
    monkeypatch.setattr(packed, "_PATH", path)
    rng = np.random.default_rng(0)
    buffer = rng.standard_normal((64, 96)).astype(np.float32)
    x = torch.as_tensor(rng.standard_normal((8, 64)).astype(np.float32))
    product = packed.PackedRightOperand()
    first = torch.from_numpy(buffer)
    for _ in range(3):  # packed from the second call on
        product(x, first)
    address, version = first.data_ptr(), first._version
    del first
    buffer[...] = rng.standard_normal((64, 96)).astype(np.float32)
    second = torch.from_numpy(buffer)
    assert (second.data_ptr(), second._version) == (address, version)
    expected = torch.as_tensor(x.numpy().astype(np.float64) @ buffer.astype(np.float64))
    torch.testing.assert_close(product(x, second).double(), expected, atol=1e-4, rtol=1e-5)


@pytest.mark.skipif(not occlusion.native_occlusion_available(),
                    reason="the native occlusion kernel is not built")
def test_native_occlusion_declines_inputs_of_mixed_float_dtypes():
    """The kernel reads raw memory of one dtype: float32 among float64 inputs is left to
    the caller's PyTorch path (``None``); one dtype gives the loop reference's answer."""
    gen = torch.Generator().manual_seed(0)
    screen = torch.rand(2, 30, 3, generator=gen, dtype=torch.float64) * 10
    screen[..., 2] += 1
    faces = torch.arange(30).reshape(10, 3)
    texels = torch.rand(2, 40, 3, generator=gen, dtype=torch.float64) * 10
    texels[..., 2] += 1
    tolerance = torch.full((2,), 0.01, dtype=torch.float64)
    query = torch.ones(2, 40, dtype=torch.bool)
    for mixed in ((texels.float(), screen, tolerance), (texels, screen.float(), tolerance),
                  (texels, screen, tolerance.float())):
        assert occlusion.native_occlusion(*mixed[:2], faces, mixed[2], False, query) is None
    got = occlusion.native_occlusion(texels, screen, faces, tolerance, False, query)
    expected = texel_occlusion_naive(texels, screen, faces, tolerance, (12, 12), False,
                                     active=query)
    assert expected.any() and torch.equal(got, expected)


def _skinning_case(dtype, seed=0, b=3, n=50, j=6):
    """Transforms, strided (B, 3, N) vertices, sparse weights (3 per vertex), R0, shift."""
    from kornia_tpose.geometry.rotations import axis_angle_to_rotmat

    g = torch.Generator().manual_seed(seed)
    rotations = axis_angle_to_rotmat(torch.randn(b, j + 1, 3, generator=g, dtype=dtype))
    translations = torch.randn(b, j, 3, 1, generator=g, dtype=dtype)
    transforms = torch.cat([rotations[:, 1:], translations], dim=-1)
    vertices = torch.randn(b, n, 3, generator=g, dtype=dtype).transpose(1, 2)  # strided
    weights = torch.zeros(n, j, dtype=dtype)
    for i in range(n):
        picked = torch.randperm(j, generator=g)[:3]
        weights[i, picked] = torch.rand(3, generator=g, dtype=dtype)
    shift = torch.randn(b, 3, generator=g, dtype=dtype)
    return transforms, vertices, weights, rotations[:, 0], shift


def _reference(transforms, vertices, weights, rotation, shift, sums):
    """skin_and_place's documented reference expressions."""
    skinned = (torch.einsum("nj,bjik,bkn->bin", weights, transforms[..., :3], vertices)
               + torch.einsum("nj,bji->bin", weights, transforms[..., 3]))
    canonical = skinned.transpose(1, 2)
    return canonical, canonical @ rotation.transpose(1, 2) + sums[:, None] * shift[:, None]


@pytest.mark.skipif(not native.native_available(), reason="the native kernel is not built")
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64], ids=["float32", "float64"])
def test_skin_and_place_with_a_cache_takes_strided_vertices(dtype):
    """Vertices that are a transposed view (not contiguous) give the reference's values on
    the native path too (the kernel reads raw memory)."""
    transforms, vertices, weights, rotation, shift = _skinning_case(dtype)
    assert not vertices.is_contiguous()
    cache = KernelCache()
    inputs = native.SkinningInputs(
        transforms.permute(0, 3, 2, 1).reshape(-1, weights.shape[1]), vertices, weights,
        weights.sum(-1), rotation, torch.cat([shift, torch.zeros_like(shift)], dim=1))
    if cache._skinning.accepted_slots(inputs) is None:
        pytest.skip("the native kernel does not take this dtype on this CPU")
    canonical, posed = skin_and_place(transforms, vertices, weights, rotation=rotation,
                                      shift=shift, cache=cache)
    expected = _reference(transforms, vertices, weights, rotation, shift, weights.sum(-1))
    tolerance = 1e-5 if dtype == torch.float32 else 1e-12
    torch.testing.assert_close(canonical, expected[0], atol=tolerance, rtol=0)
    torch.testing.assert_close(posed, expected[1], atol=tolerance, rtol=0)


@pytest.mark.parametrize("calls", [1, 2])
def test_weight_sums_that_need_a_gradient_get_it_through_a_cache(calls):
    """The cache keeps the offset basis only for constant weight sums: for sums that need a
    gradient it is made anew (differentiable) on every call."""
    dtype = torch.float64
    transforms, vertices, weights, rotation, shift = _skinning_case(dtype, seed=1)
    sums = (weights.sum(-1) * 1.3).requires_grad_()
    cache = KernelCache()
    for _ in range(calls):
        _, posed = skin_and_place(transforms, vertices, weights, rotation=rotation,
                                  shift=shift, weight_sums=sums, cache=cache)
    probe = torch.randn(posed.shape, generator=torch.Generator().manual_seed(3), dtype=dtype)
    (grad,) = torch.autograd.grad((posed * probe).sum(), sums)
    _, reference = _reference(transforms, vertices, weights, rotation, shift, sums)
    (expected,) = torch.autograd.grad((reference * probe).sum(), sums)
    torch.testing.assert_close(grad, expected, atol=1e-12, rtol=0)
