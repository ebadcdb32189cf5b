"""Property tests of the rotation conversions against scipy's ``Rotation`` and numpy.

References: ``scipy.spatial.transform.Rotation`` (axis-angle <-> matrix), numpy's QR
(the Gram-Schmidt of the 6D representation), explicit numpy indexing (the two 6D
layouts of ``docs/conventions.rst``) and central finite differences of scipy's map
(the gradients). The library exposes no quaternion function (``rotmat_to_axis_angle``
goes through kornia's quaternions internally), so quaternions are exercised only
through the axis-angle round trips.

Tolerances are in units of the dtype's machine epsilon ``eps``: every matrix entry is
a sum of at most three terms of magnitude <= 1 (``cos t``, ``sin t / t r_k``,
``(1 - cos t) / t^2 r_k r_l``), each the result of a few correctly rounded
operations and of ``sin``/``cos`` (within an ulp), and the angle itself carries a
relative rounding ``eps``, which moves an entry by at most ``eps * t`` (every entry
is 1-Lipschitz in the angle). So ``|dR| <= (6 + t) eps``; the tests allow ``16 eps``
for ``t <= 2 pi``. float32 results are compared with the float64 reference of the
*same float32 inputs*, so input rounding is not counted.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

hypothesis = pytest.importorskip("hypothesis")
scipy_rotation = pytest.importorskip("scipy.spatial.transform")
from hypothesis import given  # noqa: E402
from hypothesis import strategies as st  # noqa: E402
from hypothesis.extra import numpy as hnp  # noqa: E402
from property_settings import DTYPES, EPS, normal_floats, property_settings  # noqa: E402

from kornia_tpose.geometry import (  # noqa: E402
    axis_angle_to_rotmat,
    convert_rot6d_layout,
    rot6d_to_rotmat,
    rotmat_to_axis_angle,
    rotmat_to_rot6d,
)

Rotation = scipy_rotation.Rotation
SETTINGS = property_settings(60)
PI = math.pi

# angles: exactly 0, tiny, generic, just below pi, exactly pi, beyond pi (up to 2 pi)
ANGLES = st.one_of(
    st.just(0.0),
    st.floats(1e-300, 1e-6),
    st.floats(1e-6, PI - 1e-3),
    st.floats(PI - 1e-3, PI),
    st.just(PI),
    st.floats(PI, 2 * PI),
)
UNIT_FLOATS = normal_floats(-1.0, 1.0)


@st.composite
def axis_angles(draw, max_angle=2 * PI):
    """``(M, 3)`` float64 axis-angle vectors of random unit axes and hard angles."""
    count = draw(st.integers(1, 6))
    rows = []
    for _ in range(count):
        axis = draw(hnp.arrays(np.float64, 3, elements=UNIT_FLOATS))
        hypothesis.assume(np.linalg.norm(axis) > 1e-3)
        angle = min(draw(ANGLES), max_angle)
        rows.append(axis / np.linalg.norm(axis) * angle)
    return np.stack(rows)


def _lead(data, rows):
    """A random leading shape for ``rows`` rotations: ``(M,)`` or ``(1, M)`` or ``(M, 1)``."""
    return data.draw(st.sampled_from([(rows,), (1, rows), (rows, 1)]))


@SETTINGS
@given(data=st.data(), dtype=st.sampled_from(DTYPES))
def test_axis_angle_to_rotmat_is_scipys_rotation(data, dtype):
    aa = data.draw(axis_angles())
    lead = _lead(data, aa.shape[0])
    inp = torch.from_numpy(aa).to(dtype).reshape(*lead, 3)
    got = axis_angle_to_rotmat(inp)
    assert got.shape == (*lead, 3, 3) and got.dtype == dtype
    ref = Rotation.from_rotvec(inp.double().reshape(-1, 3).numpy()).as_matrix()
    np.testing.assert_allclose(got.reshape(-1, 3, 3).double().numpy(), ref, rtol=0,
                               atol=16 * EPS[dtype])


@SETTINGS
@given(data=st.data(), dtype=st.sampled_from(DTYPES))
def test_rotmat_to_axis_angle_is_scipys_rotvec(data, dtype):
    """Same angle in ``[0, pi]`` and axis as scipy; at ``pi`` itself either sign of the axis."""
    aa = data.draw(axis_angles(max_angle=PI))
    rotmat = Rotation.from_rotvec(aa).as_matrix()
    inp = torch.from_numpy(rotmat).to(dtype)
    got = rotmat_to_axis_angle(inp).double().numpy()
    # the reference of the (rounded) input matrix; scipy orthogonalises it first
    ref = Rotation.from_matrix(inp.double().numpy()).as_rotvec()
    angle = np.linalg.norm(ref, axis=-1)
    # log is 1-Lipschitz away from pi; the matrix's own rounding (~eps) moves the angle
    # of an input close to pi across pi, where the axis flips: compare up to sign there
    tol = 64 * EPS[dtype]
    err = np.abs(got - ref).max(-1)
    flipped = np.abs(got + ref).max(-1)
    near_pi = angle > PI - 1e3 * EPS[dtype]
    assert np.all(np.where(near_pi, np.minimum(err, flipped), err) <= tol), (got, ref)
    assert np.all(np.linalg.norm(got, axis=-1) <= PI + tol)


@SETTINGS
@given(data=st.data(), dtype=st.sampled_from(DTYPES))
def test_axis_angle_round_trip_through_the_matrix(data, dtype):
    aa = data.draw(axis_angles())
    inp = torch.from_numpy(aa).to(dtype)
    back = axis_angle_to_rotmat(rotmat_to_axis_angle(axis_angle_to_rotmat(inp)))
    ref = Rotation.from_rotvec(inp.double().numpy()).as_matrix()
    np.testing.assert_allclose(back.double().numpy(), ref, rtol=0, atol=64 * EPS[dtype])


def _random_rotmats(data, rows):
    quats = data.draw(hnp.arrays(np.float64, (rows, 4), elements=UNIT_FLOATS))
    hypothesis.assume(np.all(np.linalg.norm(quats, axis=-1) > 1e-3))
    return Rotation.from_quat(quats).as_matrix()  # scipy: scalar-last (x, y, z, w)


@SETTINGS
@given(data=st.data(), rows=st.integers(1, 5), dtype=st.sampled_from(DTYPES))
def test_rotmat_to_rot6d_holds_the_documented_entries(data, rows, dtype):
    rotmat = torch.from_numpy(_random_rotmats(data, rows)).to(dtype)
    r = rotmat.numpy()
    interleaved = np.stack([r[:, 0, 0], r[:, 0, 1], r[:, 1, 0], r[:, 1, 1], r[:, 2, 0],
                            r[:, 2, 1]], -1)
    columns = np.concatenate([r[:, :, 0], r[:, :, 1]], -1)  # first column, then second
    np.testing.assert_array_equal(rotmat_to_rot6d(rotmat).numpy(), interleaved)
    np.testing.assert_array_equal(rotmat_to_rot6d(rotmat, "interleaved").numpy(), interleaved)
    np.testing.assert_array_equal(rotmat_to_rot6d(rotmat, "columns").numpy(), columns)
    for source, target, ref in [("interleaved", "columns", columns),
                                ("columns", "interleaved", interleaved)]:
        six = torch.from_numpy(interleaved if source == "interleaved" else columns)
        np.testing.assert_array_equal(convert_rot6d_layout(six, source, target).numpy(), ref)


@SETTINGS
@given(data=st.data(), rows=st.integers(1, 5), layout=st.sampled_from(["interleaved", "columns"]),
       dtype=st.sampled_from(DTYPES))
def test_rot6d_round_trip_is_the_identity(data, rows, layout, dtype):
    rotmat = torch.from_numpy(_random_rotmats(data, rows)).to(dtype)
    back = rot6d_to_rotmat(rotmat_to_rot6d(rotmat, layout), layout)
    # Gram-Schmidt of orthonormal columns: a few roundings per entry
    np.testing.assert_allclose(back.numpy(), rotmat.numpy(), rtol=0, atol=16 * EPS[dtype])


@SETTINGS
@given(data=st.data(), rows=st.integers(1, 5), layout=st.sampled_from(["interleaved", "columns"]),
       dtype=st.sampled_from(DTYPES), scale=st.floats(1e-3, 1e3))
def test_rot6d_to_rotmat_is_a_qr_factorisation(data, rows, layout, dtype, scale):
    """Gram-Schmidt of ``(a1, a2)`` is the Q of their QR with a positive diagonal of R."""
    vectors = data.draw(hnp.arrays(np.float64, (rows, 2, 3), elements=UNIT_FLOATS)) * scale
    a1, a2 = vectors[:, 0], vectors[:, 1]
    n1, n2 = np.linalg.norm(a1, axis=-1), np.linalg.norm(a2, axis=-1)
    hypothesis.assume(np.all(n1 > 1e-2 * scale) and np.all(n2 > 1e-2 * scale))
    sine = np.linalg.norm(np.cross(a1, a2), axis=-1) / (n1 * n2)
    hypothesis.assume(np.all(sine > 1e-2))
    if layout == "interleaved":
        six = np.stack([a1, a2], -1).reshape(rows, 6)  # (R00, R01, R10, R11, R20, R21)
    else:
        six = np.concatenate([a1, a2], -1)
    inp = torch.from_numpy(six).to(dtype)
    got = rot6d_to_rotmat(inp, layout).double().numpy()
    ref = []
    for a, b in zip(inp.double().numpy()[:, [0, 2, 4]] if layout == "interleaved"
                    else inp.double().numpy()[:, :3],
                    inp.double().numpy()[:, [1, 3, 5]] if layout == "interleaved"
                    else inp.double().numpy()[:, 3:]):
        q, r = np.linalg.qr(np.stack([a, b], 1))
        q = q * np.sign(np.diag(r))  # the Q whose R has a positive diagonal
        ref.append(np.stack([q[:, 0], q[:, 1], np.cross(q[:, 0], q[:, 1])], 1))
    ref = np.stack(ref)
    # Gram-Schmidt's second column loses accuracy as 1 / sin(a1, a2)
    tol = 32 * EPS[dtype] / sine.min()
    np.testing.assert_allclose(got, ref, rtol=0, atol=tol)
    np.testing.assert_allclose(np.linalg.det(got), 1.0, rtol=0, atol=tol)


@SETTINGS
@given(data=st.data())
def test_axis_angle_to_rotmat_gradient_is_scipys_derivative(data):
    """The Jacobian at any angle (0, near 0, near pi, pi) is the finite difference of scipy.

    Central differences with ``h = 1e-5``: truncation ``h^2 / 6 |R'''| <= 2e-11`` and
    rounding ``eps / h ~ 2e-11`` (the third derivative of Rodrigues' entries is bounded
    by a small constant); the test allows ``1e-9``.
    """
    aa = data.draw(axis_angles())[0]
    x = torch.tensor(aa, dtype=torch.float64)
    jac = torch.autograd.functional.jacobian(axis_angle_to_rotmat, x).numpy()  # (3, 3, 3)
    assert np.isfinite(jac).all()
    h = 1e-5
    ref = np.stack([(Rotation.from_rotvec(aa + h * e).as_matrix()
                     - Rotation.from_rotvec(aa - h * e).as_matrix()) / (2 * h)
                    for e in np.eye(3)], -1)
    np.testing.assert_allclose(jac, ref, rtol=0, atol=1e-9)


@SETTINGS
@given(data=st.data())
def test_rotmat_to_axis_angle_gradient_inverts_rodrigues(data):
    """``d log(exp(r)) / dr = I`` for ``|r| < pi``, finite at ``0`` and at ``pi``.

    Near ``pi`` the log map's derivative grows like ``1 / (pi - |r|)`` (the inverse of
    ``sin(t / 2)``-type factors), which amplifies the rounding of the matrix: the
    tolerance is ``64 eps (1 + 1 / (pi - |r|))``.
    """
    aa = data.draw(axis_angles(max_angle=PI))[0]
    x = torch.tensor(aa, dtype=torch.float64)
    jac = torch.autograd.functional.jacobian(
        lambda r: rotmat_to_axis_angle(axis_angle_to_rotmat(r)), x).numpy()
    assert np.isfinite(jac).all()
    angle = float(np.linalg.norm(aa))
    hypothesis.assume(angle < PI - 1e-6)  # at pi the log map jumps (r and -r)
    tol = 64 * EPS[torch.float64] * (1 + 1 / (PI - angle))
    np.testing.assert_allclose(jac, np.eye(3), rtol=0, atol=tol)


@SETTINGS
@given(data=st.data(), layout=st.sampled_from(["interleaved", "columns"]))
def test_rot6d_to_rotmat_gradient_is_finite_and_matches_finite_differences(data, layout):
    vectors = data.draw(hnp.arrays(np.float64, 6, elements=UNIT_FLOATS))
    a1, a2 = (vectors[[0, 2, 4]], vectors[[1, 3, 5]]) if layout == "interleaved" \
        else (vectors[:3], vectors[3:])
    n1, n2 = np.linalg.norm(a1), np.linalg.norm(a2)
    hypothesis.assume(n1 > 0.1 and n2 > 0.1 and np.linalg.norm(np.cross(a1, a2)) > 0.1 * n1 * n2)
    x = torch.tensor(vectors)
    jac = torch.autograd.functional.jacobian(lambda v: rot6d_to_rotmat(v, layout), x).numpy()
    assert np.isfinite(jac).all()

    def gram_schmidt(v):
        b1, b2 = (v[[0, 2, 4]], v[[1, 3, 5]]) if layout == "interleaved" else (v[:3], v[3:])
        q, r = np.linalg.qr(np.stack([b1, b2], 1))
        q = q * np.sign(np.diag(r))
        return np.stack([q[:, 0], q[:, 1], np.cross(q[:, 0], q[:, 1])], 1)

    # A step relative to the vectors' size: the map is scale-invariant, so the relative
    # truncation is (h / |a|)^2 / 6 times derivatives that grow at most like 1 / sin^3
    # (<= 1e3): ~2e-10 with h / |a| = 1e-6; rounding adds eps |a| / h ~ 2e-10. Both are
    # relative to the Jacobian's scale 1 / |a| (up to 10): the test allows 1e-8 of it.
    h = 1e-6 * min(n1, n2)
    ref = np.stack([(gram_schmidt(vectors + h * e) - gram_schmidt(vectors - h * e)) / (2 * h)
                    for e in np.eye(6)], -1)
    np.testing.assert_allclose(jac, ref, rtol=0, atol=1e-8 * max(1.0, np.abs(ref).max()))
