"""Property tests of the weak-perspective camera against the formulas of the conventions.

``docs/conventions.rst``: ``x = s * Π(R X) + t`` in normalised coordinates (``-1`` and
``+1`` the image edges), OpenCV pixels ``u = (x + 1) W / 2 - 0.5``,
``v = (y + 1) H / 2 - 0.5``, screen vertices ``(u, v, (R X)_z)``, SPIN's camera vector
``s * (Π(R X) + t')`` (``t = s t'``) and the equivalent pinhole camera
(``fx = f``, ``fy = f H / W``, ``c = (W / 2 - 0.5, H / 2 - 0.5)``,
``T = (tx / s, ty / s, 2 f / (s W))``), which agrees with the weak-perspective one on
the plane ``(R X)_z = 0``. Every reference is evaluated with numpy in float64.

Tolerances: each output is a sum of at most four float products of magnitude at most
``m = (|s| |X|_inf + |t|_inf + 1) max(H, W)`` (pixels) and so carries a rounding of a
few ``eps m``; the tests allow ``16 eps m`` (``eps`` of the dtype). float32 results
are compared with the float64 evaluation of the same float32 inputs.
"""

from __future__ import annotations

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
    WeakPerspectiveCamera,
    normalized_to_pixels,
    pixels_to_normalized,
    weak_perspective_project,
)

Rotation = scipy_rotation.Rotation
SETTINGS = property_settings(60)
FLOATS = normal_floats(-3.0, 3.0)
SIZES = st.tuples(st.integers(1, 640), st.integers(1, 640))


@st.composite
def scenes(draw, dtype, rotated=None):
    """``(points (B, N, 3), scale (B,), translation (B, 2), rotation (B, 3, 3) or None)``."""
    batch, count = draw(st.integers(1, 4)), draw(st.integers(0, 7))
    points = draw(hnp.arrays(np.float64, (batch, count, 3), elements=FLOATS))
    scale = draw(hnp.arrays(np.float64, batch, elements=st.floats(1e-3, 10.0)))
    translation = draw(hnp.arrays(np.float64, (batch, 2), elements=FLOATS))
    rotated = draw(st.booleans()) if rotated is None else rotated
    rotation = None
    if rotated:
        quats = draw(hnp.arrays(np.float64, (batch, 4), elements=st.floats(-1.0, 1.0)))
        hypothesis.assume(np.all(np.linalg.norm(quats, axis=-1) > 1e-3))
        rotation = torch.from_numpy(Rotation.from_quat(quats).as_matrix()).to(dtype)
    return (torch.from_numpy(points).to(dtype), torch.from_numpy(scale).to(dtype),
            torch.from_numpy(translation).to(dtype), rotation)


def _np(x):
    return None if x is None else x.double().numpy()


def _reference_normalised(points, scale, translation, rotation):
    """``s * Π(R X) + t`` with numpy, point by point."""
    x, s, t, r = _np(points), _np(scale), _np(translation), _np(rotation)
    out = np.zeros(x.shape[:2] + (2,))
    for b in range(x.shape[0]):
        rot = np.eye(3) if r is None else r[b]
        for n in range(x.shape[1]):
            cam = rot @ x[b, n]
            out[b, n] = s[b] * cam[:2] + t[b]
    return out


def _tol(dtype, points, scale, translation, size=(1, 1)):
    m = (float(scale.abs().max()) * (float(points.abs().max()) if points.numel() else 0.0)
         + float(translation.abs().max()) + 1.0) * max(size)
    return 16 * EPS[dtype] * m


@SETTINGS
@given(data=st.data(), dtype=st.sampled_from(DTYPES))
def test_projection_is_the_paper_formula(data, dtype):
    points, scale, translation, rotation = data.draw(scenes(dtype))
    ref = _reference_normalised(points, scale, translation, rotation)
    tol = _tol(dtype, points, scale, translation)
    got = weak_perspective_project(points, scale, translation, rotation)
    assert got.shape == (*points.shape[:2], 2) and got.dtype == dtype
    np.testing.assert_allclose(_np(got), ref, rtol=0, atol=tol)
    camera = WeakPerspectiveCamera(scale, translation, rotation)
    np.testing.assert_allclose(_np(camera.project(points)), ref, rtol=0, atol=tol)
    frame = np.einsum("bij,bnj->bni", np.eye(3)[None] if rotation is None else _np(rotation),
                      _np(points))
    np.testing.assert_allclose(_np(camera.camera_frame(points)), frame, rtol=0, atol=tol)


@SETTINGS
@given(data=st.data(), dtype=st.sampled_from(DTYPES), size=SIZES)
def test_pixels_and_screen_vertices_follow_opencv(data, dtype, size):
    points, scale, translation, rotation = data.draw(scenes(dtype))
    height, width = size
    xy = _reference_normalised(points, scale, translation, rotation)
    u = (xy[..., 0] + 1) * width / 2 - 0.5
    v = (xy[..., 1] + 1) * height / 2 - 0.5
    rot = np.broadcast_to(np.eye(3), (points.shape[0], 3, 3)) if rotation is None \
        else _np(rotation)
    depth = np.einsum("bj,bnj->bn", rot[:, 2], _np(points))  # (R X)_z
    tol = _tol(dtype, points, scale, translation, size)
    camera = WeakPerspectiveCamera(scale, translation, rotation)
    pixels = camera.project_pixels(points, image_size=size)
    np.testing.assert_allclose(_np(pixels), np.stack([u, v], -1), rtol=0, atol=tol)
    screen = camera.to_screen(points, size)
    assert screen.shape == (*points.shape[:2], 3) and screen.dtype == dtype
    np.testing.assert_allclose(_np(screen), np.stack([u, v, depth], -1), rtol=0, atol=tol)


@SETTINGS
@given(data=st.data(), dtype=st.sampled_from(DTYPES), size=SIZES)
def test_normalised_and_pixel_coordinates(data, dtype, size):
    height, width = size
    shape = data.draw(st.sampled_from([(5, 2), (2, 3, 2), (2,)]))
    xy = torch.from_numpy(data.draw(hnp.arrays(np.float64, shape, elements=FLOATS))).to(dtype)
    x, y = _np(xy)[..., 0], _np(xy)[..., 1]
    ref = np.stack([(x + 1) * width / 2 - 0.5, (y + 1) * height / 2 - 0.5], -1)
    tol = 16 * EPS[dtype] * 4 * max(size)
    uv = normalized_to_pixels(xy, size)
    np.testing.assert_allclose(_np(uv), ref, rtol=0, atol=tol)
    back = pixels_to_normalized(uv, size)
    np.testing.assert_allclose(_np(back), _np(xy), rtol=0, atol=tol)
    u, v = _np(uv)[..., 0], _np(uv)[..., 1]
    ref_back = np.stack([(u + 0.5) * 2 / width - 1, (v + 0.5) * 2 / height - 1], -1)
    np.testing.assert_allclose(_np(back), ref_back, rtol=0, atol=tol)
    # the edges and the first pixel's centre, as the conventions state them
    corners = torch.tensor([[-1.0, -1.0], [1.0, 1.0]], dtype=dtype)
    np.testing.assert_allclose(_np(normalized_to_pixels(corners, size)),
                               [[-0.5, -0.5], [width - 0.5, height - 0.5]], rtol=0, atol=tol)
    np.testing.assert_allclose(_np(pixels_to_normalized(torch.zeros(1, 2, dtype=dtype), size)),
                               [[-1 + 1 / width, -1 + 1 / height]], rtol=0, atol=tol)


@SETTINGS
@given(data=st.data(), dtype=st.sampled_from(DTYPES))
def test_camera_vectors_in_both_conventions(data, dtype):
    points, scale, translation, rotation = data.draw(scenes(dtype))
    cam = torch.cat([scale[:, None], translation], 1)
    paper = WeakPerspectiveCamera.from_vector(cam, rotation)
    assert torch.equal(paper.scale, scale) and torch.equal(paper.translation, translation)
    assert torch.equal(paper.to_vector(), cam)
    spin = WeakPerspectiveCamera.from_vector(cam, rotation, convention="spin")
    # SPIN: x = s * (Π(R X) + t'), with t' the vector's translation
    s, t_prime = _np(scale), _np(translation)
    rot = np.broadcast_to(np.eye(3), (points.shape[0], 3, 3)) if rotation is None \
        else _np(rotation)
    ref = s[:, None, None] * (np.einsum("bij,bnj->bni", rot, _np(points))[..., :2]
                              + t_prime[:, None])
    tol = _tol(dtype, points, scale, translation * scale[:, None])
    np.testing.assert_allclose(_np(spin.project(points)), ref, rtol=0, atol=tol)
    np.testing.assert_allclose(_np(spin.translation), s[:, None] * t_prime, rtol=0, atol=tol)
    # t = s t' and back: t' = t / s, two roundings relative to |t'| (and, where s t' is
    # subnormal, an absolute one of the smallest subnormal over s <= 1e3 of them, below
    # the smallest normal number)
    np.testing.assert_allclose(_np(spin.to_vector("spin")), _np(cam), rtol=4 * EPS[dtype],
                               atol=float(torch.finfo(dtype).tiny))


@SETTINGS
@given(data=st.data(), dtype=st.sampled_from(DTYPES), size=SIZES,
       focal=st.floats(10.0, 1e4))
def test_pinhole_equivalent_agrees_on_the_plane_through_the_origin(data, dtype, size, focal):
    points, scale, translation, rotation = data.draw(scenes(dtype))
    height, width = size
    camera = WeakPerspectiveCamera(scale, translation, rotation)
    pinhole = camera.to_pinhole(focal, size)
    s, t = _np(scale), _np(translation)
    k = _np(pinhole.intrinsics)
    e = _np(pinhole.extrinsics)
    # the documented parameters
    tol = 16 * EPS[dtype] * (focal + max(size))
    np.testing.assert_allclose(k[:, 0, 0], focal, rtol=4 * EPS[dtype], atol=0)
    np.testing.assert_allclose(k[:, 1, 1], focal * height / width, rtol=4 * EPS[dtype], atol=0)
    np.testing.assert_allclose(k[:, 0, 2], width / 2 - 0.5, rtol=0, atol=tol)
    np.testing.assert_allclose(k[:, 1, 2], height / 2 - 0.5, rtol=0, atol=tol)
    rot = np.broadcast_to(np.eye(3), (points.shape[0], 3, 3)) if rotation is None \
        else _np(rotation)
    np.testing.assert_array_equal(e[:, :3, :3], rot)
    tz = 2 * focal / (s * width)
    np.testing.assert_allclose(e[:, :3, 3], np.stack([t[:, 0] / s, t[:, 1] / s, tz], -1),
                               rtol=4 * EPS[dtype], atol=0)
    # points moved onto the plane (R X)_z = 0: X - (r3 . X) r3 with r3 the third row of R
    x = _np(points)
    r3 = rot[:, 2]
    on_plane = x - np.einsum("bn,bj->bnj", np.einsum("bj,bnj->bn", r3, x), r3)
    cam_frame = np.einsum("bij,bnj->bni", rot, on_plane) + e[:, None, :3, 3]
    u = k[:, None, 0, 0] * cam_frame[..., 0] / cam_frame[..., 2] + k[:, None, 0, 2]
    v = k[:, None, 1, 1] * cam_frame[..., 1] / cam_frame[..., 2] + k[:, None, 1, 2]
    plane_points = torch.from_numpy(on_plane).to(dtype)
    weak = _np(camera.project_pixels(plane_points, size))
    np.testing.assert_allclose(weak, np.stack([u, v], -1), rtol=0,
                               atol=_tol(dtype, plane_points, scale, translation, size))
    back = WeakPerspectiveCamera.from_pinhole(pinhole)
    np.testing.assert_allclose(_np(back.scale), s, rtol=16 * EPS[dtype], atol=0)
    np.testing.assert_allclose(_np(back.translation), t, rtol=0,
                               atol=16 * EPS[dtype] * (np.abs(t).max() + 1))
