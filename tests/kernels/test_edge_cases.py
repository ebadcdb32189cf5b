"""Edge cases of the kernels' state and shapes: inference tensors, no vertices, clearing."""

from __future__ import annotations

import copy

import pytest
import torch

import kornia_tpose.kernels._native as fs
from kornia_tpose.body.synthetic import synthetic_smpl
from kornia_tpose.kernels import KernelCache, blend_product, skin, skin_and_place
from kornia_tpose.kernels._dense import offset_basis
from kornia_tpose.kernels.cache import clear_caches


@pytest.fixture(params=["native", "pytorch"])
def path(request, monkeypatch):
    """The native skinning kernel where it runs, or the PyTorch path."""
    if request.param == "pytorch":
        monkeypatch.setattr(fs, "_AVAILABLE", False)
        monkeypatch.setattr(fs, "_AVAILABLE_F64", False)
    elif not fs._AVAILABLE:
        pytest.skip("the native skinning kernel does not run here")
    return request.param


def test_a_body_made_under_inference_mode_can_be_called(path):
    """Its buffers are inference tensors, which have no version counter to key on."""
    pose = torch.randn(6, 24, 3, generator=torch.Generator().manual_seed(0)) * 0.4
    with torch.no_grad():
        expected = synthetic_smpl()(pose=pose).vertices
        expected64 = synthetic_smpl().to(torch.float64)(pose=pose.double()).vertices
    with torch.inference_mode():
        body = synthetic_smpl()
        converted = synthetic_smpl().to(torch.float64)
    assert body.blend_dirs.is_inference()
    for _ in range(3):  # the calls that would make and then use the kept state
        torch.testing.assert_close(body(pose=pose).vertices, expected, atol=1e-5, rtol=0)
        with torch.inference_mode():
            torch.testing.assert_close(body(pose=pose).vertices, expected, atol=1e-5, rtol=0)
            torch.testing.assert_close(converted(pose=pose.double()).vertices, expected64,
                                       atol=1e-12, rtol=0)
    assert body._kernels._skinning._entry is None and body._kernels._basis is None


def test_nothing_is_kept_for_an_inference_tensor_written_in_place():
    """Inside inference mode an inference tensor can change in place unseen: never kept."""
    cache = KernelCache()
    with torch.inference_mode():
        matrix = torch.randn(6, 40)
        sums = torch.rand(9, dtype=torch.float64)
        weights = torch.rand(9, 5)
    x = torch.randn(8, 6)
    for _ in range(3):
        with torch.inference_mode():
            assert torch.equal(blend_product(x, matrix, cache=cache), x @ matrix)
            assert torch.equal(cache.offset_basis(sums), offset_basis(sums))
            slots = cache._skinning.slots(weights)
            assert torch.equal(slots.weights, fs.skinning_slots(weights).weights)
            matrix.mul_(2.0)
            sums.add_(1.0)
            weights[:, 1] = 0.0
        assert torch.equal(blend_product(x, matrix, cache=cache), x @ matrix)  # outside too
    assert cache._packs._packs == {} and cache._basis is None and cache._skinning._entry is None


@pytest.mark.parametrize("with_cache", [False, True], ids=["no cache", "cache"])
def test_no_vertices_give_empty_outputs(path, with_cache):
    gen = torch.Generator().manual_seed(1)
    transforms = torch.randn(2, 4, 3, 4, generator=gen).requires_grad_()
    weights = torch.rand(0, 4).requires_grad_()
    vertices = torch.randn(2, 3, 0).requires_grad_()
    rotation = torch.eye(3).repeat(2, 1, 1).requires_grad_()
    shift, transl = (torch.randn(2, 3, generator=gen).requires_grad_() for _ in "ab")
    cache = KernelCache() if with_cache else None
    skinned = skin(transforms, weights, vertices)
    assert skinned.shape == (2, 3, 0)
    canonical, posed = skin_and_place(transforms, vertices, weights, rotation=rotation,
                                      shift=shift, transl=transl, cache=cache)
    assert canonical.shape == posed.shape == (2, 0, 3)
    leaves = (transforms, weights, vertices, rotation, shift, transl)
    for create_graph in (False, True):  # the two backwards of the PyTorch path
        loss = skinned.sum() + canonical.sum() + posed.sum()
        grads = torch.autograd.grad(loss, leaves, create_graph=create_graph, allow_unused=True,
                                    retain_graph=True)
        for grad, leaf in zip(grads, leaves, strict=True):
            assert grad is None or (grad.shape == leaf.shape and not grad.any())


def test_clear_caches_refreshes_after_writes_the_version_counter_misses(path):
    """Writes through ``.data`` bump no version: the kept state is stale until cleared."""
    pose = torch.randn(6, 24, 3, generator=torch.Generator().manual_seed(2)) * 0.3
    body = synthetic_smpl()
    for _ in range(3):  # the MKL pack (batch 6, from the second call on) and the slots
        body(pose=pose)
    body.blend_dirs.data[0] += 0.5  # moves the template
    body.lbs_weights_t.data.copy_(torch.roll(body.lbs_weights_t, 1, 0))  # other weights
    assert clear_caches(body) == 1
    with torch.no_grad():
        got = body(pose=pose).vertices
        expected = copy.deepcopy(body)(pose=pose).vertices  # a copy keeps nothing
    torch.testing.assert_close(got, expected, atol=1e-5, rtol=0)
    holder = torch.nn.ModuleList([synthetic_smpl(), torch.nn.Linear(2, 2), synthetic_smpl()])
    assert clear_caches(holder) == 2
    with pytest.raises(TypeError, match="module"):
        clear_caches(KernelCache())
