"""Perspective views the dtype cannot resolve are refused, as weak-perspective ones are.

Occlusion along the rays of a pinhole camera does not depend on its focal length: the
visibility of a mesh that stays in the image is the same at every focal length. In
float32 a tiny focal length collapses the projected mesh onto the principal point, and a
mesh far away has depths that float32 no longer tells apart; either view is refused
(:data:`~kornia_tpose.texture.mapper.MIN_SPAN_SPACINGS`) rather than answered with noise.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
from kornia.geometry.camera import PinholeCamera
from texture_scenes import two_spheres

from kornia_tpose.core.check import ValueCheckError
from kornia_tpose.geometry import PinholeAdapter, axis_angle_to_rotmat
from kornia_tpose.texture import UVAtlas, extract_texture_maps
from kornia_tpose.texture.mapper import MIN_SPAN_SPACINGS

SIZE = (64, 64)
VERTS, FACES, UV, UV_FACES = two_spheres(6, 8)
ATLAS = UVAtlas.from_arrays(UV, UV_FACES, 24, faces=FACES)
ROTATION = axis_angle_to_rotmat(torch.tensor([[0.3, 0.5, 0.1]], dtype=torch.float64))[0]


def _pinhole(focal: float, depth: float, dtype: torch.dtype) -> PinholeCamera:
    """Principal point at the image centre, the spheres ``depth`` in front."""
    k = torch.eye(4, dtype=torch.float64)
    k[0, 0] = k[1, 1] = focal
    k[0, 2], k[1, 2] = (SIZE[1] - 1) / 2, (SIZE[0] - 1) / 2
    e = torch.eye(4, dtype=torch.float64)
    e[:3, :3], e[2, 3] = ROTATION, depth
    height, width = (torch.tensor([float(s)], dtype=dtype) for s in SIZE)
    return PinholeCamera(k[None].to(dtype), e[None].to(dtype), height, width)


def _visibility(focal: float, depth: float, dtype: torch.dtype) -> torch.Tensor:
    verts = torch.from_numpy(VERTS).to(dtype)[None]
    images = torch.zeros(1, 1, *SIZE, dtype=dtype)
    maps = extract_texture_maps(images, verts, torch.from_numpy(FACES),
                                _pinhole(focal, depth, dtype), ATLAS)
    return maps.visibility.reshape(-1)


def _outcome(focal: float, depth: float) -> str | None:
    """The start of the error a float32 view gives, or ``None`` where it is answered."""
    try:
        _visibility(focal, depth, torch.float32)
    except ValueCheckError as err:
        return str(err)
    return None


def _spans_in_spacings(values: np.ndarray) -> float:
    """The larger side of the box of ``values`` ``(N, C)`` in spacings of its magnitude."""
    span = (values.max(0) - values.min(0)).max()
    return float(span) / float(np.spacing(np.abs(values).max()))


def test_a_focal_length_is_refused_exactly_where_float32_cannot_resolve_the_mesh():
    # The criterion recomputed with numpy on the float32 screen coordinates.
    verts = torch.from_numpy(VERTS).float()[None]
    outcomes = set()
    for focal in np.geomspace(40.0, 1e-4, 25):
        camera = PinholeAdapter(_pinhole(float(focal), 3.0, torch.float32))
        uv = camera.to_screen(verts, SIZE)[0, :, :2].numpy()
        refused = _spans_in_spacings(uv) < MIN_SPAN_SPACINGS
        error = _outcome(float(focal), 3.0)
        assert (error is not None) == refused, focal
        if error is not None:
            assert error.startswith("camera.intrinsics: expected focal lengths at which "
                                    "float32 resolves the projected mesh"), error
        outcomes.add(refused)
    assert outcomes == {True, False}  # both sides of the boundary were tried


def test_a_depth_is_refused_exactly_where_float32_cannot_resolve_the_mesh_depths():
    # The focal length grows with the depth: the mesh keeps its size in the image, and
    # only its depths, whose differences shrink against their magnitude, can collapse.
    # The criterion: the mesh's bounding-box diagonal (the depth tolerance is a fraction
    # of it) against MIN_SPAN_SPACINGS spacings of its largest float32 depth.
    verts = torch.from_numpy(VERTS).float()[None]
    box = verts[0].numpy()
    diagonal = float(np.linalg.norm(box.max(0) - box.min(0)))
    outcomes = set()
    for depth in np.geomspace(3.0, 3e4, 17):
        focal = 40.0 * float(depth) / 3.0
        camera = PinholeAdapter(_pinhole(focal, float(depth), torch.float32))
        screen = camera.to_screen(verts, SIZE)[0].numpy()
        assert _spans_in_spacings(screen[:, :2]) >= MIN_SPAN_SPACINGS
        spacing = float(np.spacing(np.abs(screen[:, 2]).max()))
        refused = diagonal < MIN_SPAN_SPACINGS * spacing
        error = _outcome(focal, float(depth))
        assert (error is not None) == refused, depth
        if error is not None:
            assert error.startswith("camera.extrinsics: expected the mesh at a depth that "
                                    "float32 resolves"), error
        outcomes.add(refused)
    assert outcomes == {True, False}


def test_float64_resolves_what_float32_refuses_and_ordinary_focal_lengths_are_exact():
    reference = _visibility(40.0, 3.0, torch.float64)
    assert 0.2 < reference.mean() < 0.8
    for focal in (1e-2, 1e-4, 1e-6):
        with pytest.raises(ValueCheckError, match=r"^camera\.intrinsics: .* fx = "):
            _visibility(focal, 3.0, torch.float32)
        # the same rays: the visibility does not follow the focal length
        assert torch.equal(_visibility(focal, 3.0, torch.float64), reference), focal
    for focal in (20.0, 40.0, 60.0):  # ordinary focal lengths: float32 gives float64's
        ours = _visibility(focal, 3.0, torch.float32)
        assert torch.equal(ours.double(), _visibility(focal, 3.0, torch.float64)), focal
    assert torch.equal(_visibility(20.0, 3.0, torch.float32).double(), reference)


def test_a_flat_mesh_facing_the_camera_is_not_refused():
    """A mesh whose depths are all one (no depth span at all) is resolved at an ordinary
    depth: it is the mesh's size that must span the depths' spacings."""
    quad = torch.tensor([[[-1.0, -1.0, 0.0], [1.0, -1.0, 0.0], [1.0, 1.0, 0.0],
                          [-1.0, 1.0, 0.0]]])
    faces = torch.tensor([[0, 1, 2], [0, 2, 3]])
    uv = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    atlas = UVAtlas.from_arrays(uv, faces.numpy(), 8, faces=faces.numpy())
    k = torch.tensor([[[20.0, 0, 31.5, 0], [0, 20, 31.5, 0], [0, 0, 1, 0], [0, 0, 0, 1]]])
    e = torch.eye(4)[None].clone()
    e[0, 2, 3] = 3.0
    camera = PinholeCamera(k, e, torch.tensor([64.0]), torch.tensor([64.0]))
    maps = extract_texture_maps(torch.zeros(1, 1, *SIZE), quad, faces, camera, atlas)
    _, texel_faces, _ = atlas.texels()
    assert maps.visibility.sum() == texel_faces.numel() > 0  # all seen, none hidden
