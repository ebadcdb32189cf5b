import numpy as np
import pytest
import torch
from kornia.geometry.camera import PinholeCamera
from texture_meshes import write_obj
from texture_scenes import camera, smooth_images, two_spheres

from kornia_tpose.core.check import ShapeError
from kornia_tpose.geometry import WeakPerspectiveCamera
from kornia_tpose.texture import TextureMapper, UVAtlas, extract_texture_maps, texel_points


@pytest.fixture(scope="module")
def spheres():
    verts, faces, uv, uv_faces = two_spheres(8, 12)
    atlas = UVAtlas.from_arrays(uv, uv_faces, 32, faces=faces)
    return torch.from_numpy(verts), torch.from_numpy(faces), atlas, (uv, uv_faces)


def test_convention_align_corners_samples_pixel_centres(spheres, device, dtype):
    # an image whose value is the pixel's own column u (and row v): bilinear sampling of a
    # linear ramp returns the projected pixel coordinates exactly (align_corners=False:
    # pixel centres at integer OpenCV coordinates)
    verts, faces, atlas, _ = spheres
    size = (48, 64)
    v = verts.to(device, dtype)[None]
    cam = camera(0).to(device=device, dtype=dtype)
    rows, cols = torch.meshgrid(torch.arange(size[0]), torch.arange(size[1]), indexing="ij")
    img = torch.stack([cols, rows]).to(device, dtype)[None]
    maps = extract_texture_maps(img, v, faces.to(device), cam, atlas)
    flat, texel_faces, bary = atlas.texels()
    pix = cam.to_screen(texel_points(v, faces.to(device), texel_faces.to(device),
                                     bary.to(device, dtype)), size)[0, :, :2]
    inside = (pix[:, 0] >= 0) & (pix[:, 0] <= size[1] - 1) & (pix[:, 1] >= 0)
    inside &= pix[:, 1] <= size[0] - 1
    got = maps.texture[0].reshape(2, -1)[:, flat.to(device)].T
    assert inside.sum() > 100
    tol = 1e-4 if dtype == torch.float32 else 1e-10
    torch.testing.assert_close(got[inside], pix[inside], rtol=0, atol=tol)
    assert maps.texture.dtype == dtype and maps.visibility.dtype == dtype
    assert set(maps.visibility.unique().tolist()) <= {0.0, 1.0}


def test_texture_maps_shapes_and_invalid_texels_zero(spheres):
    verts, faces, atlas, _ = spheres
    imgs = smooth_images(3, (40, 40), torch.float64, "cpu")
    v = verts[None].repeat(3, 1, 1)
    maps = extract_texture_maps(imgs, v, faces, camera(1, batch=3), atlas)
    assert maps.texture.shape == (3, 3, 32, 32) and maps.visibility.shape == (3, 1, 32, 32)
    assert torch.all(maps.texture[:, :, ~atlas.valid] == 0)
    assert torch.all(maps.visibility[:, :, ~atlas.valid] == 0)
    assert maps.visibility.sum() > 0


def test_gradients_flow_to_vertices_and_camera_not_visibility(spheres):
    verts, faces, atlas, _ = spheres
    imgs = smooth_images(2, (40, 40), torch.float64, "cpu")
    v = verts[None].repeat(2, 1, 1).clone().requires_grad_(True)
    cam = camera(2, batch=2)
    scale = cam.scale.clone().requires_grad_(True)
    shift = cam.translation.clone().requires_grad_(True)
    cam = type(cam)(scale, shift, cam.rotation)
    maps = extract_texture_maps(imgs, v, faces, cam, atlas)
    assert not maps.visibility.requires_grad
    (maps.texture * maps.visibility).square().sum().backward()
    for g in (v.grad, scale.grad, shift.grad):
        assert torch.isfinite(g).all() and g.abs().sum() > 0


def test_gradcheck_texture_wrt_vertices_and_camera():
    uv = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    uv_faces = np.array([[0, 1, 2], [0, 2, 3]])
    faces = torch.tensor([[0, 1, 2], [0, 2, 3]])
    atlas = UVAtlas.from_arrays(uv, uv_faces, 6, faces=faces.numpy(), cache=False)
    verts = torch.tensor([[[-0.43, 0.41, 0.0], [0.47, 0.39, 0.1], [0.44, -0.46, 0.0],
                           [-0.41, -0.43, -0.1]]], dtype=torch.float64, requires_grad=True)
    imgs = smooth_images(1, (16, 16), torch.float64, "cpu")
    cam = camera(0)

    def texture(vertices, scale, shift):
        c = type(cam)(scale, shift, None)
        return extract_texture_maps(imgs, vertices, faces, c, atlas).texture

    scale = torch.tensor([0.93], dtype=torch.float64, requires_grad=True)
    shift = torch.tensor([[0.013, -0.021]], dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(texture, (verts, scale, shift), eps=1e-7, atol=1e-6)


def test_options_cosine_erosion_and_person_mask(spheres):
    verts, faces, atlas, _ = spheres
    size = (64, 64)
    imgs = smooth_images(1, size, torch.float64, "cpu")
    v, cam = verts[None], camera(4)
    base = extract_texture_maps(imgs, v, faces, cam, atlas).visibility
    grazing = extract_texture_maps(imgs, v, faces, cam, atlas, min_cos_angle=0.5).visibility
    eroded = extract_texture_maps(imgs, v, faces, cam, atlas, erode=2).visibility
    assert 0 < grazing.sum() < base.sum() and 0 < eroded.sum() < base.sum()
    assert torch.all(grazing <= base) and torch.all(eroded <= base)
    full = torch.ones(1, 1, *size)
    none = extract_texture_maps(imgs, v, faces, cam, atlas, person_mask=0 * full).visibility
    same = extract_texture_maps(imgs, v, faces, cam, atlas, person_mask=full).visibility
    assert none.sum() == 0
    torch.testing.assert_close(same, base)
    # a mask of the left half keeps exactly the texels whose nearest pixel is there
    half = full.clone()
    half[..., size[1] // 2:] = 0
    left = extract_texture_maps(imgs, v, faces, cam, atlas, person_mask=half).visibility
    flat, texel_faces, bary = atlas.texels()
    u = cam.to_screen(texel_points(v, faces, texel_faces, bary), size)[0, :, 0]
    keep = torch.floor(u + 0.5) < size[1] // 2
    torch.testing.assert_close(left.reshape(-1)[flat], base.reshape(-1)[flat] * keep)
    # a (B, H, W) mask (PoseBatch.mask's layout) and a bool one mean the same
    for other in (half[:, 0], half[:, 0] > 0.5):
        again = extract_texture_maps(imgs, v, faces, cam, atlas, person_mask=other).visibility
        assert torch.equal(again, left)


def test_frames_without_a_person_mask_are_not_masked(spheres):
    # collate_samples fills a frame without a mask with zeros (has_mask False): given
    # as it is, that frame lost every texel, silently leaving texture consistency
    verts, faces, atlas, _ = spheres
    size = (64, 64)
    imgs = smooth_images(3, size, torch.float64, "cpu")
    v = verts[None].expand(3, -1, -1)
    cam = WeakPerspectiveCamera.from_vector(camera(4).to_vector().expand(3, -1))
    base = extract_texture_maps(imgs, v, faces, cam, atlas).visibility
    half = torch.ones(3, size[0], size[1], dtype=torch.float64)
    half[..., size[1] // 2:] = 0
    masks = half.clone()
    masks[1] = 0  # frame 1 has no mask
    present = torch.tensor([True, False, True])
    got = extract_texture_maps(imgs, v, faces, cam, atlas, person_mask=masks,
                               person_mask_present=present).visibility
    masked = extract_texture_maps(imgs, v, faces, cam, atlas, person_mask=half).visibility
    assert torch.equal(got[1], base[1]) and base[1].sum() > 0
    assert torch.equal(got[[0, 2]], masked[[0, 2]]) and masked[0].sum() < base[0].sum()
    mapper = TextureMapper(faces, atlas)
    assert torch.equal(mapper(imgs, v, cam, masks, person_mask_present=present).visibility, got)
    # the masks of absent frames are not read: NaN there is fine
    masks[1] = float("nan")
    assert torch.equal(extract_texture_maps(imgs, v, faces, cam, atlas, person_mask=masks,
                                            person_mask_present=present).visibility, got)
    with pytest.raises(TypeError, match="person_mask_present: expected a bool tensor"):
        extract_texture_maps(imgs, v, faces, cam, atlas, person_mask=half,
                             person_mask_present=torch.ones(3))
    with pytest.raises(ShapeError, match="person_mask_present"):
        extract_texture_maps(imgs, v, faces, cam, atlas, person_mask=half,
                             person_mask_present=present[:2])
    with pytest.raises(ValueError, match="person_mask_present: given without person_mask"):
        extract_texture_maps(imgs, v, faces, cam, atlas, person_mask_present=present)


@pytest.mark.parametrize("value", [float("nan"), -1.0, 255.0])
def test_person_mask_values_outside_zero_one_are_refused(spheres, value):
    # NaN, negative and 0/255 masks each gave a visibility of 0 everywhere, silently
    verts, faces, atlas, _ = spheres
    imgs = smooth_images(1, (32, 32), torch.float64, "cpu")
    mask = torch.ones(1, 1, 32, 32, dtype=torch.float64)
    mask[..., :4] = value
    with pytest.raises(ValueError, match=r"person_mask: expected (finite )?values"):
        extract_texture_maps(imgs, verts[None], faces, camera(4), atlas, person_mask=mask)
    # 0/255 as uint8 too; a soft mask in [0, 1] counts where it is above 0.5
    if value == 255.0:
        with pytest.raises(ValueError, match=r"person_mask: expected values in \[0.0, 1.0\]"):
            extract_texture_maps(imgs, verts[None], faces, camera(4), atlas,
                                 person_mask=(mask * 0 + 255).to(torch.uint8))
    soft = torch.full((1, 1, 32, 32), 0.6, dtype=torch.float64)
    assert torch.equal(
        extract_texture_maps(imgs, verts[None], faces, camera(4), atlas,
                             person_mask=soft).visibility,
        extract_texture_maps(imgs, verts[None], faces, camera(4), atlas).visibility)


def test_pinhole_camera_close_to_weak_perspective_at_long_focal(spheres):
    verts, faces, atlas, _ = spheres
    size = (48, 48)
    imgs = smooth_images(1, size, torch.float64, "cpu")
    cam = camera(5)
    pinhole = cam.to_pinhole(1e5, size)
    assert isinstance(pinhole, PinholeCamera)
    a = extract_texture_maps(imgs, verts[None], faces, cam, atlas)
    b = extract_texture_maps(imgs, verts[None], faces, pinhole, atlas)
    torch.testing.assert_close(b.texture, a.texture, rtol=0, atol=1e-3)
    assert (a.visibility != b.visibility).float().mean() < 0.01


def test_mapper_module_equals_function_and_from_obj(spheres, tmp_path):
    verts, faces, atlas, (uv, uv_faces) = spheres
    imgs = smooth_images(2, (40, 40), torch.float64, "cpu")
    v, cam = verts[None].repeat(2, 1, 1), camera(6, batch=2)
    want = extract_texture_maps(imgs, v, faces, cam, atlas, min_cos_angle=0.1, erode=1)
    mapper = TextureMapper(faces, atlas, min_cos_angle=0.1, erode=1)
    got = mapper(imgs, v, cam)
    torch.testing.assert_close(got.texture, want.texture)
    torch.testing.assert_close(got.visibility, want.visibility)
    path = write_obj(tmp_path / "s.obj", verts.numpy(), uv, faces.numpy(), uv_faces)
    from_obj = TextureMapper.from_obj(path, 32, min_cos_angle=0.1, erode=1)(imgs, v, cam)
    torch.testing.assert_close(from_obj.texture, want.texture)


def test_bad_inputs(spheres):
    verts, faces, atlas, _ = spheres
    imgs = smooth_images(2, (40, 40), torch.float64, "cpu")
    v, cam = verts[None].repeat(2, 1, 1), camera(6, batch=2)
    with pytest.raises(ShapeError, match="images"):
        extract_texture_maps(imgs[0], v, faces, cam, atlas)
    with pytest.raises(ShapeError, match="vertices"):
        extract_texture_maps(imgs, v[:1], faces, cam, atlas)
    with pytest.raises(ShapeError, match="camera"):
        extract_texture_maps(imgs, v, faces, camera(6, batch=3), atlas)
    with pytest.raises(ShapeError, match="faces: expected"):
        extract_texture_maps(imgs, v, faces[:-1], cam, atlas)
    with pytest.raises(TypeError, match="vertices"):
        extract_texture_maps(imgs, v.float(), faces, cam, atlas)
    with pytest.raises(TypeError, match="camera"):
        extract_texture_maps(imgs, v, faces, cam.to_vector(), atlas)
    with pytest.raises(TypeError, match="atlas"):
        extract_texture_maps(imgs, v, faces, cam, None)
    with pytest.raises(ShapeError, match="person_mask"):
        extract_texture_maps(imgs, v, faces, cam, atlas, person_mask=torch.ones(2, 1, 4, 4))
    with pytest.raises(ValueError, match="erode"):
        extract_texture_maps(imgs, v, faces, cam, atlas, erode=-1)
    with pytest.raises(ValueError, match="min_cos_angle"):
        extract_texture_maps(imgs, v, faces, cam, atlas, min_cos_angle=2.0)
    with pytest.raises(ValueError, match="faces: expected vertex indices"):
        extract_texture_maps(imgs, v, faces + 1000, cam, atlas)


@pytest.mark.parametrize("with_faces", [False, True])
def test_a_mapper_refuses_float_faces_by_name(spheres, with_faces):
    # the reproducer: float faces [[0.9, 1.9, 2.9]] were truncated to [[0, 1, 2]]
    _, faces, _, (uv, uv_faces) = spheres
    atlas = UVAtlas.from_arrays(uv, uv_faces, 32, faces=faces if with_faces else None)
    for bad in (faces + 0.9, faces.double(), faces.numpy() + 0.9, faces.bool()):
        with pytest.raises(TypeError, match=r"^faces: expected integer indices \(an integer "
                           r"dtype\), got (a tensor of torch.|an array of )(float|bool)"):
            TextureMapper(bad, atlas)
    # integer indices of another integer dtype are still taken, as int64
    mapper = TextureMapper(faces.int(), atlas)
    assert mapper.faces.dtype == torch.int64 and torch.equal(mapper.faces, faces)


def test_a_mapper_refuses_an_atlas_that_is_no_atlas(spheres):
    # the reproducer: AttributeError: 'str' object has no attribute 'check_faces'
    _, faces, _, _ = spheres
    for bad, shown in (("atlas", "str"), (None, "NoneType")):
        with pytest.raises(TypeError, match=rf"^atlas: expected a UVAtlas, got {shown}$"):
            TextureMapper(faces, bad)


def test_a_mapper_given_the_vertices_of_another_mesh_names_the_vertices(spheres):
    """The mapper's faces were checked when it was built: too few vertices are the error."""
    verts, faces, atlas, _ = spheres
    imgs = smooth_images(2, (40, 40), torch.float64, "cpu")
    mapper = TextureMapper(faces, atlas)
    needed = int(faces.max()) + 1
    other = verts[None, : needed // 2].repeat(2, 1, 1)
    message = (rf"^vertices: expected the mapper's mesh, at least {needed} vertices \(its "
               rf"faces index up to {needed - 1}\), got shape \(2, {needed // 2}, 3\)")
    with pytest.raises(ValueError, match=message):
        mapper(imgs, other, camera(6, batch=2))
    with pytest.raises(ValueError, match=message):
        mapper.sample(imgs, other, camera(6, batch=2))
    # the function is given its faces: they may be the wrong ones, named as before
    with pytest.raises(ValueError, match=r"^faces: expected vertex indices"):
        extract_texture_maps(imgs, other, faces, camera(6, batch=2), atlas)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_texel_points_equal_barycentric_loop(dtype):
    rng = np.random.default_rng(0)
    verts = rng.normal(size=(2, 7, 3))
    faces = np.array([[0, 1, 2], [2, 3, 4], [4, 5, 6], [6, 0, 3]])
    texel_faces = rng.integers(0, 4, size=11)
    bary = rng.dirichlet(np.ones(3), size=11)
    expected = np.zeros((2, 11, 3))
    for b in range(2):
        for m in range(11):
            for k in range(3):
                expected[b, m] += bary[m, k] * verts[b, faces[texel_faces[m], k]]
    out = texel_points(torch.from_numpy(verts).to(dtype), torch.from_numpy(faces),
                       torch.from_numpy(texel_faces), torch.from_numpy(bary).to(dtype))
    assert out.dtype == dtype and out.shape == (2, 11, 3)
    torch.testing.assert_close(out, torch.from_numpy(expected).to(dtype))


@pytest.mark.parametrize("min_cos_angle", [0.3, 0.7])
def test_min_cos_angle_agrees_between_camera_kinds(spheres, min_cos_angle):
    # at a long focal length the pinhole's view directions are the weak-perspective's,
    # so the grazing texels it leaves out must be the same ones (the facing cosine's
    # sign and direction pinned for both kinds)
    verts, faces, atlas, _ = spheres
    size = (48, 48)
    imgs = smooth_images(1, size, torch.float64, "cpu")
    cam = camera(5)
    pinhole = cam.to_pinhole(1e5, size)
    kinds = {}
    for name, c in (("weak", cam), ("pinhole", pinhole)):
        base = extract_texture_maps(imgs, verts[None], faces, c, atlas).visibility
        kept = extract_texture_maps(imgs, verts[None], faces, c, atlas,
                                    min_cos_angle=min_cos_angle).visibility
        assert 0.2 * base.sum() < kept.sum() < base.sum(), name
        kinds[name] = kept
    assert (kinds["weak"] != kinds["pinhole"]).float().mean() < 0.01
