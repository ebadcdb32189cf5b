import pytest
import torch
from scipy.spatial.transform import Rotation

from kornia_tpose.core.check import ShapeError
from kornia_tpose.metrics import pa_mpjpe, procrustes_align, procrustes_align_naive, scale_align


def test_matches_naive_reference(dtype, device):
    g = torch.Generator().manual_seed(0)
    src = torch.randn(6, 14, 3, generator=g).to(dtype=dtype, device=device)
    tgt = torch.randn(6, 14, 3, generator=g).to(dtype=dtype, device=device)
    fast = procrustes_align(src, tgt)
    slow = procrustes_align_naive(src.cpu(), tgt.cpu())
    tol = dict(atol=1e-5, rtol=1e-4) if dtype == torch.float32 else {}
    torch.testing.assert_close(fast.aligned.cpu(), slow.aligned, **tol)
    torch.testing.assert_close(fast.rotation.cpu(), slow.rotation, **tol)
    torch.testing.assert_close(fast.scale.cpu(), slow.scale, **tol)
    torch.testing.assert_close(fast.translation.cpu(), slow.translation, **tol)


def test_recovers_a_similarity_and_fixes_reflections():
    src = torch.randn(3, 10, 3, dtype=torch.float64)
    rot = torch.from_numpy(Rotation.random(3, random_state=1).as_matrix())
    tgt = 0.7 * src @ rot.transpose(1, 2) + torch.tensor([0.1, 0.2, 0.3], dtype=torch.float64)
    out = procrustes_align(src, tgt)
    torch.testing.assert_close(out.rotation, rot)
    torch.testing.assert_close(out.scale, torch.full((3,), 0.7, dtype=torch.float64))
    torch.testing.assert_close(out.aligned, tgt)
    mirrored = tgt * torch.tensor([-1.0, 1.0, 1.0], dtype=torch.float64)
    out = procrustes_align(src, mirrored)
    dets = torch.linalg.det(out.rotation)
    torch.testing.assert_close(dets, torch.ones(3, dtype=torch.float64))
    assert float((out.aligned - mirrored).abs().max()) > 1e-3  # a rotation cannot mirror


@pytest.mark.parametrize("case", ["coincident", "zeros", "collinear", "planar", "two_points"])
def test_degenerate_sets_are_finite_with_finite_gradients(case):
    n = 2 if case == "two_points" else 8
    g = torch.Generator().manual_seed(2)
    src = {
        "coincident": torch.ones(1, n, 3, dtype=torch.float64) * 0.3,
        "zeros": torch.zeros(1, n, 3, dtype=torch.float64),
        "collinear": torch.linspace(-1, 1, n, dtype=torch.float64)[None, :, None]
        * torch.tensor([1.0, 2.0, 0.5], dtype=torch.float64),
        "planar": torch.cat(
            [torch.randn(1, n, 2, generator=g, dtype=torch.float64),
             torch.zeros(1, n, 1, dtype=torch.float64)], -1),
        "two_points": torch.randn(1, n, 3, generator=g, dtype=torch.float64),
    }[case].requires_grad_()
    tgt = torch.randn(1, n, 3, generator=g, dtype=torch.float64)
    out = procrustes_align(src, tgt)
    for value in (out.aligned, out.scale, out.rotation, out.translation):
        assert bool(torch.isfinite(value).all())
    torch.testing.assert_close(torch.linalg.det(out.rotation), torch.ones(1, dtype=torch.float64))
    error = pa_mpjpe(src, tgt)
    error.backward()
    assert torch.isfinite(error) and bool(torch.isfinite(src.grad).all())
    if case in ("coincident", "zeros"):
        assert float(out.scale.detach()) == 0.0
        torch.testing.assert_close(out.aligned[0], tgt.mean(1).expand(n, 3))


def test_alignment_never_worse_than_identity():
    g = torch.Generator().manual_seed(3)
    src = torch.randn(20, 14, 3, generator=g, dtype=torch.float64)
    tgt = torch.randn(20, 14, 3, generator=g, dtype=torch.float64)
    aligned = procrustes_align(src, tgt).aligned
    centred = src - src.mean(1, keepdim=True) + tgt.mean(1, keepdim=True)
    assert bool(((aligned - tgt) ** 2).sum((1, 2)).le(((centred - tgt) ** 2).sum((1, 2))).all())


def test_gradcheck():
    src = torch.randn(2, 6, 3, dtype=torch.float64, requires_grad=True)
    tgt = torch.randn(2, 6, 3, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda s, t: procrustes_align(s, t).aligned, (src, tgt))
    assert torch.autograd.gradcheck(scale_align, (src, tgt))


def test_scale_align_zero_source():
    out = scale_align(torch.zeros(1, 4, 3), torch.ones(1, 4, 3))
    assert bool((out == 0).all())


def test_bad_input():
    with pytest.raises(ShapeError, match="target"):
        procrustes_align(torch.zeros(2, 5, 3), torch.zeros(2, 6, 3))
    with pytest.raises(TypeError, match="target"):
        procrustes_align(torch.zeros(2, 5, 3), torch.zeros(2, 5, 3, dtype=torch.float64))


@pytest.mark.parametrize("low", [torch.bfloat16, torch.float16])
def test_under_autocast_the_alignment_is_that_of_the_sets_dtype(low):
    # PA-MPJPE in a validation step under Lightning's "bf16-mixed": autocast made the
    # rotation's product bfloat16, whose determinant torch has no kernel for (lu_cpu)
    g = torch.Generator().manual_seed(3)
    source, target = torch.randn(4, 17, 3, generator=g), torch.randn(4, 17, 3, generator=g)
    expected = procrustes_align(source, target)
    with torch.autocast("cpu", dtype=low):
        got = procrustes_align(source, target)
        error = pa_mpjpe(source, target)
    for name in ("aligned", "scale", "rotation", "translation"):
        assert torch.equal(getattr(got, name), getattr(expected, name)), name
    assert torch.equal(error, pa_mpjpe(source, target))
