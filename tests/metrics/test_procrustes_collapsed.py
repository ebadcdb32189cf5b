"""Procrustes of a set collapsed to one point: ``s = 0`` held constant.

Whichever set collapses, the optimal scale is 0 and every aligned point is the target's
centroid. There ``s`` (a nuclear norm of the cross-covariance over the source's
variance) has a kink, and the implementation holds it constant (the stand-in of
``procrustes_align``): the gradient of ``s`` is the zero subgradient, PyTorch's
convention for a norm at 0, with respect to both sets.
"""

import pytest
import torch

from kornia_tpose.metrics.procrustes import procrustes_align


@pytest.mark.parametrize("collapsed", ["source", "target"])
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_a_collapsed_set_gives_zero_scale_with_a_zero_gradient(collapsed, dtype):
    g = torch.Generator().manual_seed(6)
    spread = torch.randn(2, 8, 3, generator=g, dtype=torch.float64).to(dtype)
    point = torch.tensor([[0.25, -0.5, 1.0], [0.0, 0.75, -2.0]], dtype=dtype)
    one = point[:, None].expand(2, 8, 3).clone()
    source, target = (one, spread) if collapsed == "source" else (spread, one)
    source.requires_grad_()
    target.requires_grad_()
    out = procrustes_align(source, target)
    assert out.scale.tolist() == [0.0, 0.0]
    centroid = target.detach().mean(1, keepdim=True).expand(2, 8, 3)
    torch.testing.assert_close(out.aligned.detach(), centroid)
    (grad_source, grad_target) = torch.autograd.grad(out.scale.sum(), (source, target),
                                                     allow_unused=True)
    for grad in (grad_source, grad_target):
        assert grad is None or float(grad.abs().max()) == 0.0
