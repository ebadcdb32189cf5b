"""The public wrappers of the native kernels check what the kernels would read.

The kernels read raw memory: a direct call with a bad index, shape or channel count must
raise an error that names the argument (or take the PyTorch expression where that is the
documented behaviour), never read or write out of bounds.
"""

from __future__ import annotations

import pytest
import torch

import kornia_tpose.kernels.occlusion as occlusion
import kornia_tpose.kernels.pairs as pairs
from kornia_tpose.core.check import ShapeError
from kornia_tpose.kernels import native_occlusion
from kornia_tpose.kernels.pairs import pair_residual_sums, pair_residual_sums_reference
from kornia_tpose.losses import texture_consistency_loss

needs_pairs = pytest.mark.skipif(not pairs.native_pairs_available(),
                                 reason="the native pair kernel is not built")
needs_occlusion = pytest.mark.skipif(not occlusion.native_occlusion_available(),
                                     reason="the native occlusion kernel is not built")


@pytest.fixture(params=["kernel", "pytorch"])
def pair_path(request, monkeypatch):
    """Both paths of pair_residual_sums: the checks do not depend on which runs."""
    if request.param == "pytorch":
        monkeypatch.setenv("KORNIA_TPOSE_NATIVE", "0")
    elif not pairs.native_pairs_available():
        pytest.skip("the native pair kernel is not built")
    return request.param


def pair_problem(channels=3, frames=4):
    gen = torch.Generator().manual_seed(0)
    texture = torch.rand(frames, channels, 16, 16, generator=gen).requires_grad_()
    weight = torch.ones(frames, 1, 16, 16)
    return texture, weight, torch.tensor([0, 1]), torch.tensor([1, 2])


@pytest.mark.parametrize(("i", "j", "name", "values"), [
    ([0, 1], [1, 4_000_000], "j", "[1, 4000000]"),  # far past the frames: a segfault before
    ([0, 1], [1, -1], "j", "[-1, 1]"),  # before them: garbage, then a corrupted heap
    ([4, 1], [1, 2], "i", "[1, 4]"),  # one past the last frame
], ids=["far", "negative", "one-past"])
def test_pair_indices_out_of_range_are_refused(pair_path, i, j, name, values):
    texture, weight, *_ = pair_problem()
    with pytest.raises(IndexError, match=rf"^{name}: expected frame indices in \[0, 3\] "
                                         rf"\(of 4 frames\), got values in \{values}"):
        pair_residual_sums(texture, weight, torch.tensor(i), torch.tensor(j))


def test_pair_shapes_and_dtypes_are_checked(pair_path):
    texture, weight, i, j = pair_problem()
    ones = torch.ones(2, 3)
    cases = [  # (arguments, error, message)
        # another layout of the weights, read as (B, 1, H, W) by the kernel before
        ({"weight": torch.rand(4, 3, 16, 16)}, ShapeError, r"^weight: expected shape \(B=4, 1"),
        # fewer frames of weights than of texture: read past the buffer before
        ({"weight": torch.ones(1, 1, 16, 16)}, ShapeError, r"^weight: expected shape \(B=4, 1"),
        # a (P, 1) gain and bias, read as (P, C) before
        ({"gain": torch.ones(2, 1), "bias": torch.zeros(2, 1)}, ShapeError,
         r"^gain: expected shape \(P=2, C=3\), got \(2, 1\)"),
        ({"gain": ones, "bias": torch.zeros(3, 3)}, ShapeError, r"^bias: expected shape \(P=2"),
        ({"gain": ones}, ValueError, r"^gain, bias: expected both or neither, got gain alone"),
        ({"i": torch.tensor([0.0, 1.0])}, TypeError, r"^i: expected an integer tensor"),
        ({"j": torch.tensor([True, False])}, TypeError, r"^j: expected an integer tensor"),
        ({"i": torch.tensor([[0], [1]]), "j": torch.tensor([[1], [2]])}, ShapeError,
         r"^i: expected shape \(P\), got \(2, 1\)"),
        ({"j": torch.tensor([1, 2, 3])}, ShapeError, r"^j: expected shape \(P=2\), got \(3,\)"),
        ({"texture": texture[0]}, ShapeError, r"^texture: expected shape \(B, C, H, W\)"),
        ({"penalty": "l3"}, ValueError, r"^penalty: expected one of"),
    ]
    for change, error, message in cases:
        args = {"texture": texture, "weight": weight, "i": i, "j": j} | change
        with pytest.raises(error, match=message):
            pair_residual_sums(**args)
    # the checks take nothing valid away: int32 indices, no pairs, a frame with itself
    expected = pair_residual_sums_reference(texture, weight, i, j)
    for got in (pair_residual_sums(texture, weight, i.int(), j.int()),
                pair_residual_sums(texture, weight, i, j)):
        torch.testing.assert_close(got, expected)
    none = torch.zeros(0, dtype=torch.int64)
    assert [t.shape for t in pair_residual_sums(texture, weight, none, none)] == [(0,), (0,)]
    same = torch.tensor([1, 2])
    torch.testing.assert_close(pair_residual_sums(texture, weight, same, same),
                               pair_residual_sums_reference(texture, weight, same, same))


@needs_pairs
def test_the_kernel_takes_at_most_max_channels(monkeypatch):
    """Beyond the kernel's fixed-size per-channel arrays the PyTorch expression runs."""
    assert pairs._native.MAX_CHANNELS == pairs.MAX_CHANNELS == 64
    ran = []
    monkeypatch.setattr(pairs._PairSums, "apply",
                        lambda *a, _apply=pairs._PairSums.apply: ran.append(1) or _apply(*a))
    for channels, kernel in ((pairs.MAX_CHANNELS, True), (pairs.MAX_CHANNELS + 1, False)):
        texture, weight, i, j = pair_problem(channels)
        ran.clear()
        got = pair_residual_sums(texture, weight, i, j, penalty="l2")
        assert bool(ran) == kernel
        expected = pair_residual_sums_reference(texture, weight, i, j, penalty="l2")
        torch.testing.assert_close(got, expected, rtol=1e-5, atol=1e-5)
    # the kernel itself refuses more channels than its arrays hold
    texture, weight, i, j = (t.detach().contiguous() for t in pair_problem(65))
    out = torch.empty(2, 2, dtype=torch.float64)
    with pytest.raises(ValueError, match="C <= 64"):
        pairs._native.forward(*pairs._pointers(texture, weight, i, j, None, None), 0, 1e-3,
                              out.data_ptr())


@needs_pairs
def test_many_channels_no_longer_overflow_the_stack(monkeypatch):
    """600000 channels: a variable-length array of 9.6 MB on the stack, a segfault before."""
    gen = torch.Generator().manual_seed(0)
    texture = torch.rand(2, 600_000, 1, 5, generator=gen)
    visibility, group = torch.ones(2, 1, 1, 5), torch.tensor([0, 0])
    got = texture_consistency_loss(texture, visibility, group)
    monkeypatch.setenv("KORNIA_TPOSE_NATIVE", "0")
    torch.testing.assert_close(got, texture_consistency_loss(texture, visibility, group))
    assert 0.3 < float(got) < 0.37  # the mean |a - b| of uniform values: 1/3


def occlusion_problem():
    gen = torch.Generator().manual_seed(0)
    texels = torch.rand(2, 5, 3, generator=gen) * 4
    verts = torch.rand(2, 4, 3, generator=gen) * 4
    return (texels, verts, torch.tensor([[0, 1, 2], [1, 2, 3]]), torch.full((2,), 1e-3),
            False, torch.ones(2, 5, dtype=torch.bool))


@needs_occlusion
@pytest.mark.parametrize("corner", [10**9, 4, -1], ids=["far", "one-past", "negative"])
def test_occlusion_face_indices_out_of_range_are_refused(corner):
    texels, verts, _, tolerance, perspective, query = occlusion_problem()
    faces = torch.tensor([[0, 1, corner]])
    with pytest.raises(ValueError, match=r"^faces: expected vertex indices in \[0, 3\]"):
        native_occlusion(texels, verts, faces, tolerance, perspective, query)
    with pytest.raises(ValueError, match=r"^faces: expected vertex indices"):  # int32 too
        native_occlusion(texels, verts, faces.int(), tolerance, perspective, query)


@needs_occlusion
def test_occlusion_shapes_and_dtypes_are_checked():
    texels, verts, faces, tolerance, perspective, query = occlusion_problem()
    expected = native_occlusion(texels, verts, faces, tolerance, perspective, query)
    assert torch.equal(native_occlusion(texels, verts, faces.int(), tolerance, perspective,
                                        query), expected)  # int32 faces as before
    cases = [  # (position, value, error, message)
        (0, texels[:, :, :2], ShapeError, r"^texel_screen: expected shape \(B, M, 3\)"),
        (1, verts[:1], ShapeError, r"^screen_vertices: expected shape \(B=2, N, 3\)"),
        (1, verts[:, :, :2], ShapeError, r"^screen_vertices: expected shape"),
        (2, faces[:, :2], ShapeError, r"^faces: expected shape \(F, 3\)"),
        (2, faces.double(), TypeError, r"^faces: expected an integer tensor"),
        (3, tolerance[:1], ShapeError, r"^tolerance: expected shape \(B=2\)"),
        (5, query[:, :3], ShapeError, r"^query: expected shape \(B=2, M=5\)"),
        (5, query[0], ShapeError, r"^query: expected shape"),
    ]
    for position, value, error, message in cases:
        args = [texels, verts, faces, tolerance, perspective, query]
        args[position] = value
        with pytest.raises(error, match=message):
            native_occlusion(*args)


@pytest.mark.parametrize("native", [True, False])
def test_skinning_wrappers_name_mismatched_inputs(native, monkeypatch):
    # skin and skin_and_place hand their inputs to a product (or the native kernel):
    # another dtype, shape or device is named before either runs
    from kornia_tpose.kernels import KernelCache, skin, skin_and_place

    if not native:
        monkeypatch.setenv("KORNIA_TPOSE_NATIVE", "0")
    gen = torch.Generator().manual_seed(0)
    transforms = torch.eye(3, 4).expand(2, 5, 3, 4).contiguous()
    weights = torch.rand(7, 5, generator=gen)
    vertices = torch.randn(2, 3, 7, generator=gen)
    rotation, shift = torch.eye(3).expand(2, 3, 3).contiguous(), torch.zeros(2, 3)
    torch.testing.assert_close(skin(transforms, weights, vertices),
                               vertices * weights.sum(-1), rtol=1e-6, atol=1e-6)
    skin_cases = [
        ((transforms, weights.double(), vertices), TypeError,
         r"^lbs_weights: expected dtype torch.float32, got torch.float64"),
        ((transforms, weights, vertices.double()), TypeError, r"^vertices: expected dtype"),
        ((transforms, weights[:, :4], vertices), ShapeError,
         r"^lbs_weights: expected shape \(N=7, J=5\), got \(7, 4\)"),
        ((transforms, weights, vertices[:1]), ShapeError,
         r"^vertices: expected shape \(B=2, 3, N\)"),
        ((transforms, weights, vertices.to("meta")), ValueError,
         r"^vertices: expected a tensor on cpu"),
    ]
    for args, error, message in skin_cases:
        with pytest.raises(error, match=message):
            skin(*args)
    place = {"rotation": rotation, "shift": shift, "transl": torch.zeros(2, 3),
             "weight_sums": weights.sum(-1), "cache": KernelCache()}
    skin_and_place(transforms, vertices, weights, **place)
    place_cases = [
        ("rotation", rotation[:1], ShapeError, r"^rotation: expected shape \(B=2, 3, 3\)"),
        ("shift", shift.double(), TypeError, r"^shift: expected dtype torch.float32"),
        ("transl", torch.zeros(2, 2), ShapeError, r"^transl: expected shape \(B=2, 3\)"),
        ("weight_sums", weights.sum(-1)[:6], ShapeError,
         r"^weight_sums: expected shape \(N=7\), got \(6,\)"),
    ]
    for name, value, error, message in place_cases:
        with pytest.raises(error, match=message):
            skin_and_place(transforms, vertices, weights, **{**place, name: value})
