import re

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from kornia_tpose.core.check import ShapeError, ValueCheckError
from kornia_tpose.geometry import (
    axis_angle_to_rotmat,
    convert_rot6d_layout,
    rot6d_to_rotmat,
    rotmat_to_axis_angle,
    rotmat_to_rot6d,
)

LAYOUTS = ["interleaved", "columns"]


def random_axis_angle(n: int, generator: torch.Generator, max_angle: float = 3.0) -> torch.Tensor:
    axis = torch.randn(n, 3, generator=generator, dtype=torch.float64)
    axis = axis / axis.norm(dim=-1, keepdim=True)
    angle = torch.rand(n, 1, generator=generator, dtype=torch.float64) * max_angle
    return axis * angle


def tol(dtype: torch.dtype) -> float:
    return 1e-5 if dtype == torch.float32 else 1e-12


def test_axis_angle_to_rotmat_matches_scipy(generator, device, dtype):
    aa = random_axis_angle(64, generator)
    expected = torch.from_numpy(Rotation.from_rotvec(aa.numpy()).as_matrix())
    got = axis_angle_to_rotmat(aa.to(device, dtype))
    assert got.dtype == dtype and got.device.type == device.type
    torch.testing.assert_close(got.cpu().double(), expected, atol=tol(dtype), rtol=0)
    # a contiguous result, for any leading shape (downstream batched products need one)
    assert got.is_contiguous() and axis_angle_to_rotmat(aa.view(8, 8, 3)).is_contiguous()


def test_axis_angle_to_rotmat_small_angles_match_scipy(device, dtype):
    # Down to 1e-8 rad, where sin(t) / t and (1 - cos t) / t^2 must not lose digits.
    aa = torch.tensor(
        [[1e-8, 0, 0], [0, -5e-5, 2e-5], [9.9e-5, 0, 0], [1.01e-4, 0, 0], [0, 0, 3e-4]],
        dtype=torch.float64,
    )
    expected = torch.from_numpy(Rotation.from_rotvec(aa.numpy()).as_matrix())
    got = axis_angle_to_rotmat(aa.to(device, dtype)).cpu().double()
    torch.testing.assert_close(got, expected, atol=tol(dtype) * 0.1, rtol=0)


@pytest.mark.parametrize("dtype", [torch.float16, torch.bfloat16])
def test_axis_angle_to_rotmat_half_precision_large_angles_match_scipy(dtype):
    # |r|^2 overflowed float16 from 256 rad: every entry was NaN
    r = torch.tensor([[300.0, 0.0, 0.0], [0.0, -200.0, 190.0], [0.3, 0.2, -0.1]])
    r = r.to(dtype)
    out = axis_angle_to_rotmat(r)
    assert out.dtype == dtype and bool(torch.isfinite(out).all())
    expected = Rotation.from_rotvec(r.double().numpy()).as_matrix()
    np.testing.assert_allclose(out.double().numpy(), expected, atol=8e-3)


def test_rotmat_to_axis_angle_matches_scipy(generator, device, dtype):
    aa = random_axis_angle(64, generator)
    rotmat = torch.from_numpy(Rotation.from_rotvec(aa.numpy()).as_matrix())
    got = rotmat_to_axis_angle(rotmat.to(device, dtype)).cpu().double()
    expected = torch.from_numpy(Rotation.from_matrix(rotmat.numpy()).as_rotvec())
    torch.testing.assert_close(got, expected, atol=10 * tol(dtype), rtol=0)


def test_rotmat_to_axis_angle_refuses_matrices_that_are_no_rotation():
    # the zero matrix came back as [0, 0, pi]
    for bad in (torch.zeros(1, 3, 3), 2 * torch.eye(3)[None], -torch.eye(3)[None]):
        with pytest.raises(ValueCheckError, match="^rotmat: expected rotation matrices"):
            rotmat_to_axis_angle(bad)


def test_rotmat_to_axis_angle_near_pi_matches_scipy(device):
    aa = torch.tensor([[np.pi - 1e-6, 0, 0], [0, np.pi - 1e-3, 0], [1.0, 1.0, 1.0]])
    aa = aa.double()
    aa[2] = aa[2] / aa[2].norm() * (np.pi - 1e-4)
    rotmat = torch.from_numpy(Rotation.from_rotvec(aa.numpy()).as_matrix())
    got = rotmat_to_axis_angle(rotmat.to(device)).cpu()
    # Compare as rotations: near pi the axis sign is ambiguous only at exactly pi.
    back = Rotation.from_rotvec(got.numpy()).as_matrix()
    np.testing.assert_allclose(back, rotmat.numpy(), atol=1e-9)


def test_axis_angle_round_trip_any_batch_shape(generator, device):
    aa = random_axis_angle(24, generator).reshape(2, 3, 4, 3).to(device)
    torch.testing.assert_close(rotmat_to_axis_angle(axis_angle_to_rotmat(aa)), aa)


def test_rotmat_is_orthonormal_right_handed(generator, device, dtype):
    r = axis_angle_to_rotmat(random_axis_angle(32, generator).to(device, dtype))
    eye = torch.eye(3, dtype=dtype, device=device).expand_as(r)
    torch.testing.assert_close(r @ r.transpose(-1, -2), eye, atol=10 * tol(dtype), rtol=0)
    det = torch.linalg.det(r)
    torch.testing.assert_close(det, torch.ones_like(det), atol=10 * tol(dtype), rtol=0)


def test_convention_axis_angle_right_handed():
    # A rotation of +90 degrees about z takes the x axis to the y axis.
    r = axis_angle_to_rotmat(torch.tensor([0.0, 0.0, np.pi / 2], dtype=torch.float64))
    torch.testing.assert_close(
        r @ torch.tensor([1.0, 0.0, 0.0], dtype=torch.float64),
        torch.tensor([0.0, 1.0, 0.0], dtype=torch.float64),
    )


@pytest.mark.parametrize("layout", LAYOUTS)
def test_rot6d_round_trip(generator, device, dtype, layout):
    rotmat = axis_angle_to_rotmat(random_axis_angle(32, generator).to(device, dtype))
    rot6d = rotmat_to_rot6d(rotmat, layout=layout)
    assert rot6d.shape == (32, 6)
    torch.testing.assert_close(
        rot6d_to_rotmat(rot6d, layout=layout), rotmat, atol=10 * tol(dtype), rtol=0
    )


def test_convention_rot6d_interleaved_is_spin_layout():
    # SPIN: the first two columns of R, flattened row-major = R[..., :, :2].reshape(6).
    r = torch.arange(9, dtype=torch.float64).reshape(3, 3)
    expected = torch.tensor([r[0, 0], r[0, 1], r[1, 0], r[1, 1], r[2, 0], r[2, 1]])
    torch.testing.assert_close(rotmat_to_rot6d(r), expected)
    torch.testing.assert_close(rotmat_to_rot6d(r, layout="interleaved"), r[:, :2].reshape(6))


def test_convention_rot6d_columns_is_4dhumans_layout():
    # 4D-Humans: the first column, then the second.
    r = torch.arange(9, dtype=torch.float64).reshape(3, 3)
    expected = torch.tensor([r[0, 0], r[1, 0], r[2, 0], r[0, 1], r[1, 1], r[2, 1]])
    torch.testing.assert_close(rotmat_to_rot6d(r, layout="columns"), expected)


@pytest.mark.parametrize("layout", LAYOUTS)
def test_convention_rot6d_to_rotmat_reads_layout(generator, layout):
    # Scipy rotation; pack its two columns by hand in the layout, decode, compare.
    aa = random_axis_angle(16, generator)
    r = torch.from_numpy(Rotation.from_rotvec(aa.numpy()).as_matrix())
    c1, c2 = r[:, :, 0], r[:, :, 1]
    if layout == "interleaved":
        packed = torch.stack([c1[:, 0], c2[:, 0], c1[:, 1], c2[:, 1], c1[:, 2], c2[:, 2]], -1)
    else:
        packed = torch.cat([c1, c2], -1)
    torch.testing.assert_close(rot6d_to_rotmat(packed, layout=layout), r, atol=1e-12, rtol=0)


def test_rot6d_gram_schmidt_matches_loop_reference(generator, dtype):
    # An unnormalised, non-orthogonal 6D input decoded by an obvious per-sample loop.
    x = torch.randn(8, 6, generator=generator, dtype=torch.float64)
    got = rot6d_to_rotmat(x.to(dtype), layout="columns").double()
    for i in range(8):
        a1, a2 = x[i, :3].numpy(), x[i, 3:].numpy()
        b1 = a1 / np.linalg.norm(a1)
        u2 = a2 - np.dot(b1, a2) * b1
        b2 = u2 / np.linalg.norm(u2)
        b3 = np.cross(b1, b2)
        expected = torch.from_numpy(np.stack([b1, b2, b3], axis=1))
        torch.testing.assert_close(got[i], expected, atol=100 * tol(dtype), rtol=0)


def test_convert_rot6d_layout(generator):
    r = axis_angle_to_rotmat(random_axis_angle(10, generator))
    inter, cols = rotmat_to_rot6d(r, "interleaved"), rotmat_to_rot6d(r, "columns")
    torch.testing.assert_close(convert_rot6d_layout(inter, "interleaved", "columns"), cols)
    torch.testing.assert_close(convert_rot6d_layout(cols, "columns", "interleaved"), inter)
    torch.testing.assert_close(convert_rot6d_layout(inter, "interleaved", "interleaved"), inter)
    # Non-orthonormal input is permuted exactly, not re-orthogonalised.
    x = torch.arange(6.0)
    torch.testing.assert_close(
        convert_rot6d_layout(x, "interleaved", "columns"), torch.tensor([0.0, 2, 4, 1, 3, 5])
    )


def test_gradcheck_float64(generator):
    aa = random_axis_angle(4, generator).requires_grad_()
    assert torch.autograd.gradcheck(axis_angle_to_rotmat, (aa,))
    r = axis_angle_to_rotmat(random_axis_angle(4, generator)).requires_grad_()
    assert torch.autograd.gradcheck(rotmat_to_axis_angle, (r,))
    for layout in LAYOUTS:
        x = torch.randn(4, 6, generator=generator, dtype=torch.float64, requires_grad=True)
        assert torch.autograd.gradcheck(lambda t, la=layout: rot6d_to_rotmat(t, la), (x,))
        assert torch.autograd.gradcheck(lambda t, la=layout: rotmat_to_rot6d(t, la), (r,))


def test_gradcheck_float64_small_angle():
    aa = torch.tensor([[1e-6, -2e-6, 5e-7]], dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(axis_angle_to_rotmat, (aa,))


def test_finite_gradient_at_identity(dtype):
    aa = torch.zeros(2, 3, dtype=dtype, requires_grad=True)
    axis_angle_to_rotmat(aa).sum().backward()
    assert torch.isfinite(aa.grad).all()
    # d R / d aa at zero is the skew matrix generator: dR[1,0]/d z = 1.
    aa = torch.zeros(3, dtype=torch.float64, requires_grad=True)
    (g,) = torch.autograd.grad(axis_angle_to_rotmat(aa)[1, 0], aa)
    torch.testing.assert_close(g, torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64))

    eye = torch.eye(3, dtype=dtype).repeat(2, 1, 1).requires_grad_()
    rotmat_to_axis_angle(eye).sum().backward()
    assert torch.isfinite(eye.grad).all()

    rot6d = rotmat_to_rot6d(torch.eye(3, dtype=dtype)).requires_grad_()
    rot6d_to_rotmat(rot6d).sum().backward()
    assert torch.isfinite(rot6d.grad).all()


@pytest.mark.parametrize(
    ("func", "arg", "name", "shape"),
    [
        (axis_angle_to_rotmat, torch.zeros(2, 4), "axis_angle", "(*, 3)"),
        (rotmat_to_axis_angle, torch.zeros(2, 3), "rotmat", "(*, 3, 3)"),
        (rot6d_to_rotmat, torch.zeros(2, 9), "rot6d", "(*, 6)"),
        (rotmat_to_rot6d, torch.zeros(3, 2), "rotmat", "(*, 3, 3)"),
    ],
)
def test_bad_shape_names_argument(func, arg, name, shape):
    with pytest.raises(ShapeError, match=re.escape(f"{name}: expected shape {shape}, got")):
        func(arg)


def test_bad_dtype_and_layout():
    with pytest.raises(TypeError, match="axis_angle: expected a floating-point tensor"):
        axis_angle_to_rotmat(torch.zeros(2, 3, dtype=torch.int64))
    with pytest.raises(TypeError, match="rotmat: expected a torch.Tensor"):
        rotmat_to_axis_angle(np.eye(3))
    with pytest.raises(ValueError, match="layout: expected one of"):
        rot6d_to_rotmat(torch.zeros(6), layout="rows")
    with pytest.raises(ValueError, match="target: expected one of"):
        convert_rot6d_layout(torch.zeros(6), "interleaved", "spin")
