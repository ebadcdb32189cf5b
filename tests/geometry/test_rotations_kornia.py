"""axis_angle_to_rotmat against kornia's axis_angle_to_rotation_matrix: values, and the
gradient at the zero rotation (finite and exact in both; the docstring says so)."""

import kornia.geometry.conversions as kgc
import pytest
import torch

from kornia_tpose.geometry import axis_angle_to_rotmat


def _skew(v: torch.Tensor) -> torch.Tensor:
    x, y, z = v.tolist()
    return torch.tensor([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]], dtype=v.dtype)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_values_equal_kornia(dtype):
    g = torch.Generator().manual_seed(0)
    aa = torch.randn(64, 3, generator=g, dtype=dtype) * 2
    aa[:4] = 0.0
    aa[4] = 1e-12
    tol = 1e-6 if dtype == torch.float32 else 1e-13
    torch.testing.assert_close(axis_angle_to_rotmat(aa), kgc.axis_angle_to_rotation_matrix(aa),
                               atol=tol, rtol=0)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_gradient_at_zero_is_finite_and_exact_in_both(dtype):
    # dR/dr_k at r = 0 is the cross-product matrix [e_k]_x: the gradient of <W, R(r)>
    # is (<W, [e_x]_x>, <W, [e_y]_x>, <W, [e_z]_x>)
    weights = torch.randn(3, 3, generator=torch.Generator().manual_seed(1), dtype=dtype)
    expected = torch.stack([(_skew(e) * weights).sum() for e in torch.eye(3, dtype=dtype)])
    for convert in (axis_angle_to_rotmat, kgc.axis_angle_to_rotation_matrix):
        aa = torch.zeros(1, 3, dtype=dtype, requires_grad=True)
        (grad,) = torch.autograd.grad((convert(aa)[0] * weights).sum(), aa)
        assert bool(grad.isfinite().all()), convert.__name__
        torch.testing.assert_close(grad[0], expected, atol=1e-6, rtol=0)
