"""Degenerate and mistyped inputs of the texture maps, the visibility and the UV atlas:
weak-perspective scales that float32 cannot resolve, images of no channel, options of
the wrong type, float or non-finite UV layouts, faces out of range in front_facing."""

import math
import tempfile

import numpy as np
import pytest
import torch
from texture_meshes import uv_sphere

from kornia_tpose.body.synthetic import synthetic_smpl, write_synthetic_model
from kornia_tpose.core.check import ShapeError, ValueCheckError, value_checks
from kornia_tpose.geometry import WeakPerspectiveCamera
from kornia_tpose.texture import TextureMapper, UVAtlas, extract_texture_maps, front_facing
from kornia_tpose.texture.mapper import MIN_SPAN_SPACINGS


@pytest.fixture(scope="module")
def readme():
    """The README's two frames (float64), with a 32 x 32 atlas and 64 x 64 images."""
    body = synthetic_smpl(dtype=torch.float64)
    obj = write_synthetic_model(tempfile.mkdtemp()).obj
    mapper = TextureMapper.from_obj(obj, resolution=32)  # the mapper takes any dtype
    pose = torch.zeros(2, 24, 3, dtype=torch.float64)
    pose[:, 0, 0] = math.pi
    pose[1, 1, 0] = 0.3
    vertices = body(pose=pose).vertices
    ys, xs = torch.meshgrid(torch.linspace(0, 1, 64), torch.linspace(0, 1, 64), indexing="ij")
    images = torch.stack([xs, ys, xs * ys])[None].repeat(2, 1, 1, 1).double()
    return mapper, images, vertices, UVAtlas.from_obj(obj, 32)


def _camera(scale, dtype=torch.float64):
    return WeakPerspectiveCamera.from_vector(
        torch.tensor([[scale, 0.0, 0.0], [scale, 0.02, 0.0]], dtype=dtype))


# ---- weak-perspective scales the dtype cannot resolve ---------------------------------


def test_visibility_does_not_depend_on_the_scale_in_float64(readme):
    # Occlusion under an orthographic projection does not depend on the scale: float64
    # resolves the mesh down to s = 1e-8 and gives the same visibility as at s = 0.9.
    mapper, images, vertices, _ = readme
    reference = mapper(images, vertices, _camera(0.9)).visibility
    assert reference.sum() > 600  # both frames see texels
    for scale in (1e-3, 1e-6, 1e-8):
        assert torch.equal(mapper(images, vertices, _camera(scale)).visibility, reference)


@pytest.mark.parametrize("scale", [1e-6, 1e-8])
def test_unresolved_float32_scales_are_refused(readme, scale):
    # The reproducer: float32 gave 38 visible texels at 1e-6 and all 948 at 1e-8 (414
    # at 0.9); the mesh spans a few float32 spacings of its screen coordinates.
    mapper, images, vertices, atlas = readme
    args = (images.float(), vertices.float(), _camera(scale, torch.float32))
    message = (r"^camera\.scale: expected a weak-perspective scale at which float32 resolves "
               r"the projected mesh, got .* at index 0: the mesh spans .* pixels of the 64x64 "
               r"image.*needs a scale of at least about")
    with pytest.raises(ValueCheckError, match=message):
        mapper(*args)
    with pytest.raises(ValueCheckError, match=message):
        extract_texture_maps(*args[:2], mapper.faces, args[2], atlas)
    with value_checks(False):  # off: the caller asked for speed, the noise comes back
        assert mapper(*args).visibility.shape == (2, 1, 32, 32)


def test_half_precision_inputs_are_checked_in_float32(readme):
    mapper, images, vertices, _ = readme
    with pytest.raises(ValueCheckError, match=r"^camera\.scale: .* float32 resolves"):
        mapper(images.half(), vertices.half(), _camera(1e-4, torch.float16))


def test_ordinary_float32_scales_pass_and_match_float64(readme):
    mapper, images, vertices, _ = readme
    want = mapper(images, vertices, _camera(0.9)).visibility
    got = mapper(images.float(), vertices.float(), _camera(0.9, torch.float32))
    assert (got.visibility.double() != want).sum() <= 2  # rounding on a texel or two


def test_refusal_follows_the_span_in_float32_spacings():
    # The criterion, recomputed with numpy: a view is refused exactly when the projected
    # mesh's larger side spans fewer than MIN_SPAN_SPACINGS spacings (np.spacing) of the
    # largest magnitude of its float32 screen coordinates.
    v, f, uv, uf = uv_sphere(6, 8, 0.5)
    atlas = UVAtlas.from_arrays(uv, uf, 16, faces=f)
    faces = torch.from_numpy(f.astype(np.int64))
    verts = torch.from_numpy(v).float()[None]
    images = torch.rand(1, 3, 40, 40, generator=torch.Generator().manual_seed(0))
    outcomes = set()
    for scale in np.geomspace(0.05, 1e-5, 25):
        cam = WeakPerspectiveCamera(torch.tensor([scale], dtype=torch.float32),
                                    torch.tensor([[0.3, -0.2]]))
        xy = cam.to_screen(verts, (40, 40))[0, :, :2].numpy()  # float32
        span = (xy.max(0) - xy.min(0)).max()
        spacing = np.spacing(np.abs(xy).max())
        refused = float(span) < MIN_SPAN_SPACINGS * float(spacing)
        try:
            extract_texture_maps(images, verts, faces, cam, atlas)
            outcome = False
        except ValueCheckError as err:
            assert str(err).startswith("camera.scale: expected a weak-perspective scale")
            outcome = True
        assert outcome == refused, scale
        outcomes.add(outcome)
    assert outcomes == {True, False}  # both sides of the boundary were tried


def test_views_with_no_texel_in_the_image_are_not_refused():
    # Nothing is looked up for a mesh outside the image, so its scale does not matter.
    v, f, uv, uf = uv_sphere(6, 8, 0.5)
    atlas = UVAtlas.from_arrays(uv, uf, 16, faces=f)
    cam = WeakPerspectiveCamera(torch.tensor([1e-7]), torch.tensor([[5.0, 5.0]]))
    maps = extract_texture_maps(torch.rand(1, 3, 8, 8), torch.from_numpy(v).float()[None],
                                torch.from_numpy(f.astype(np.int64)), cam, atlas)
    assert maps.visibility.sum() == 0


# ---- images of no channel -------------------------------------------------------------


def test_images_of_no_channel_give_empty_texture_maps(readme):
    mapper, images, vertices, _ = readme
    camera = _camera(0.9)
    empty = images[:, :0].clone().requires_grad_(True)
    maps = mapper(empty, vertices, camera)
    assert maps.texture.shape == (2, 0, 32, 32)
    assert torch.equal(maps.visibility, mapper(images, vertices, camera).visibility)
    assert mapper.sample(empty, vertices, camera).shape == (2, 0, 32, 32)
    maps.texture.sum().backward()
    assert empty.grad.shape == empty.shape


# ---- options --------------------------------------------------------------------------


@pytest.mark.parametrize("option, value, message", [
    ("min_cos_angle", "0.5", r"^min_cos_angle: expected None or a float in \[-1, 1\], got '0.5'"),
    ("min_cos_angle", True, r"^min_cos_angle: expected None or a float in \[-1, 1\], got True"),
    ("min_cos_angle", math.nan, r"^min_cos_angle: expected None or a float in \[-1, 1\]"),
    ("min_cos_angle", 1.5, r"^min_cos_angle: expected None or a float in \[-1, 1\], got 1.5"),
    ("depth_tolerance", "0", r"^depth_tolerance: expected a float >= 0 \(finite\), got '0'"),
    ("depth_tolerance", math.inf, r"^depth_tolerance: expected a float >= 0 \(finite\), got inf"),
    ("depth_tolerance", True, r"^depth_tolerance: expected a float >= 0 \(finite\), got True"),
    ("erode", 1.0, r"^erode: expected an int >= 0 \(pixels\), got 1.0"),
])
def test_bad_options_are_refused_when_built(option, value, message):
    v, f, uv, uf = uv_sphere(6, 8, 0.5)
    atlas = UVAtlas.from_arrays(uv, uf, 16, faces=f)
    faces = torch.from_numpy(f.astype(np.int64))
    with pytest.raises(ValueError, match=message):
        TextureMapper(faces, atlas, **{option: value})
    cam = WeakPerspectiveCamera(torch.ones(1, dtype=torch.float64),
                                torch.zeros(1, 2, dtype=torch.float64))
    with pytest.raises(ValueError, match=message):
        extract_texture_maps(torch.rand(1, 3, 8, 8, dtype=torch.float64),
                             torch.from_numpy(v)[None], faces, cam, atlas, **{option: value})


def test_numpy_option_values_are_accepted():
    v, f, uv, uf = uv_sphere(6, 8, 0.5)
    atlas = UVAtlas.from_arrays(uv, uf, 16, faces=f)
    faces = torch.from_numpy(f.astype(np.int64))
    mapper = TextureMapper(faces, atlas, min_cos_angle=np.float64(0.2),
                           depth_tolerance=np.float64(1e-4))
    plain = TextureMapper(faces, atlas, min_cos_angle=0.2)
    cam = WeakPerspectiveCamera(torch.ones(1, dtype=torch.float64),
                                torch.zeros(1, 2, dtype=torch.float64))
    images = torch.rand(1, 3, 16, 16, dtype=torch.float64)
    verts = torch.from_numpy(v)[None]
    assert torch.equal(mapper(images, verts, cam).visibility,
                       plain(images, verts, cam).visibility)


# ---- the UV atlas ---------------------------------------------------------------------

UV = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])


def test_float_uv_faces_are_refused_not_truncated():
    # The reproducer: [[0.2, 1.7, 2.9]] became [[0, 1, 2]], a valid atlas of 10 texels.
    with pytest.raises(TypeError, match=r"^uv_faces: expected integer indices \(an integer "
                       r"dtype\), got an array of float64"):
        UVAtlas.from_arrays(UV, np.array([[0.2, 1.7, 2.9]]), 4, cache=False)
    with pytest.raises(TypeError, match=r"^uv_faces: expected integer indices"):
        UVAtlas.from_arrays(UV, torch.tensor([[0.0, 1.0, 2.0]]), 4, cache=False)
    with pytest.raises(TypeError, match=r"^faces: expected integer indices .* float64"):
        UVAtlas.from_arrays(UV, np.array([[0, 1, 2]]), 4, faces=np.array([[0.0, 1.0, 2.0]]),
                            cache=False)


def test_integer_faces_of_any_integer_dtype_are_accepted():
    want = UVAtlas.from_arrays(UV, np.array([[0, 1, 2]]), 4, cache=False)
    for faces in (np.array([[0, 1, 2]], dtype=np.int32), np.array([[0, 1, 2]], dtype=np.uint8),
                  torch.tensor([[0, 1, 2]], dtype=torch.int32), [[0, 1, 2]]):
        got = UVAtlas.from_arrays(UV, faces, 4, cache=False)
        assert torch.equal(got.face_index, want.face_index) and got.digest == want.digest


@pytest.mark.parametrize("value", [math.nan, math.inf])
def test_non_finite_uv_is_refused(value):
    # The reproducer: a NaN coordinate gave an atlas without its face, and no error.
    uv = UV.copy()
    uv[1, 1] = value
    with pytest.raises(ValueCheckError, match=r"^uv: expected finite values, got 1 NaN or "
                       r"infinite value\(s\) of 6 \(the first at index \(1, 1\)\)"):
        UVAtlas.from_arrays(uv, np.array([[0, 1, 2]]), 4, cache=False)


@pytest.mark.parametrize("resolution", [True, False, 0, -3, 4.0, "4", np.float64(4.0)])
def test_bad_resolutions_are_refused_naming_resolution(resolution):
    with pytest.raises(ValueError, match=r"^resolution: expected a positive int, got"):
        UVAtlas.from_arrays(UV, np.array([[0, 1, 2]]), resolution, cache=False)


def test_numpy_integer_resolutions_are_accepted():
    want = UVAtlas.from_arrays(UV, np.array([[0, 1, 2]]), 4, cache=False)
    for resolution in (np.int64(4), np.int32(4)):
        got = UVAtlas.from_arrays(UV, np.array([[0, 1, 2]]), resolution, cache=False)
        assert type(got.resolution) is int and got.resolution == 4
        assert torch.equal(got.face_index, want.face_index)
        assert torch.equal(got.bary, want.bary)


# ---- front_facing ---------------------------------------------------------------------


def test_front_facing_matches_a_loop():
    g = torch.Generator().manual_seed(3)
    screen = torch.rand(2, 6, 3, generator=g, dtype=torch.float64) * 10
    faces = torch.randint(0, 6, (9, 3), generator=g)
    got = front_facing(screen, faces)
    for b in range(2):
        for k, (i, j, m) in enumerate(faces.tolist()):
            (u0, v0), (u1, v1), (u2, v2) = (screen[b, n, :2].tolist() for n in (i, j, m))
            assert bool(got[b, k]) == ((u1 - u0) * (v2 - v0) - (v1 - v0) * (u2 - u0) < 0)
    assert torch.equal(front_facing(screen[..., :2], faces), got)


def test_front_facing_refuses_bad_arguments():
    screen = torch.rand(1, 3, 2)
    with pytest.raises(ValueError, match=r"^faces: expected vertex indices in \[0, 2\] \(of 3 "
                       r"vertices\), got values in \[0, 5\]"):
        front_facing(screen, torch.tensor([[0, 1, 5]]))
    with pytest.raises(ValueError, match=r"^faces: expected vertex indices in \[0, 2\]"):
        front_facing(screen, torch.tensor([[0, -1, 2]]))
    with pytest.raises(TypeError, match=r"^faces: expected dtype torch.int64, got torch.float32"):
        front_facing(screen, torch.tensor([[0.0, 1.0, 2.0]]))
    with pytest.raises(ShapeError, match=r"^faces: expected shape \(F, 3\), got \(1, 4\)"):
        front_facing(screen, torch.tensor([[0, 1, 2, 0]]))
    with pytest.raises(ShapeError, match=r"^screen_vertices: expected shape \(B, N, 2\+\) "
                       r"\(pixel coordinates u, v, \.\.\.\), got \(3, 2\)"):
        front_facing(torch.rand(3, 2), torch.tensor([[0, 1, 2]]))
    with pytest.raises(ShapeError, match=r"^screen_vertices: expected shape \(B, N, 2\+\)"):
        front_facing(torch.rand(1, 3, 1), torch.tensor([[0, 1, 2]]))
    with pytest.raises(TypeError, match=r"^screen_vertices: expected a floating-point tensor"):
        front_facing(torch.ones(1, 3, 2, dtype=torch.int64), torch.tensor([[0, 1, 2]]))
    with pytest.raises(TypeError, match=r"^screen_vertices: expected a torch.Tensor, got list"):
        front_facing([[[0.0, 0.0]]], torch.tensor([[0, 0, 0]]))
