import math
import re
import warnings

import pytest
import torch

from kornia_tpose.geometry.camera import WeakPerspectiveCamera
from kornia_tpose.geometry.rotations import axis_angle_to_rotmat
from kornia_tpose.render.renderer import Lighting, render_mesh
from kornia_tpose.training.data.dataset import PoseSample
from kornia_tpose.training.synthetic.benchmark import SyntheticConfig, make_synthetic_benchmark


def test_shapes_and_splits(tiny_benchmark, tiny_config):
    d = tiny_benchmark
    n = tiny_config.num_images
    assert n == 2 * 1 * 3 * 2 and len(d) == n
    assert d.images.shape == (n, 3, 32, 32) and d.masks.shape == (n, 32, 32)
    assert d.keypoints.shape == (n, 24, 2) and d.confidence.shape == (n, 24)
    assert d.pose.shape == (n, 24, 3) and d.betas.shape == (n, 10)
    assert d.textures.shape == (2, 3, 32, 32)
    assert d.images.min() >= 0 and d.images.max() <= 1
    assert d.indices("test").tolist() == torch.nonzero(d.subject == 1).flatten().tolist()
    assert len(d.indices("train")) + len(d.indices("test")) == n
    # a subject keeps one shape
    assert torch.equal(d.betas[d.subject == 0], d.betas[d.subject == 0][:1].expand(6, -1))


def test_cache_roundtrip_and_determinism(
    tiny_benchmark, tiny_config, synthetic_body_and_layout, tmp_path
):
    body, layout = synthetic_body_and_layout
    again = make_synthetic_benchmark(tiny_config, body, layout, cache_dir=tmp_path)
    assert len(list(tmp_path.glob("*.pt"))) == 1
    loaded = make_synthetic_benchmark(tiny_config, body, layout, cache_dir=tmp_path)
    for name in ("images", "keypoints", "pose", "joints3d", "masks"):
        assert torch.equal(getattr(again, name), getattr(tiny_benchmark, name)), name
        assert torch.equal(getattr(loaded, name), getattr(again, name)), name


def test_a_cache_of_another_generator_version_is_not_served(
    tiny_config, synthetic_body_and_layout, tmp_path, monkeypatch
):
    # the same configuration makes other data after a generator fix: the cache key
    # carries the generator's version, so a file made before is never read as current
    import kornia_tpose.training.synthetic.benchmark as benchmark

    body, layout = synthetic_body_and_layout
    make_synthetic_benchmark(tiny_config, body, layout, cache_dir=tmp_path)
    monkeypatch.setattr(benchmark, "GENERATOR_VERSION", benchmark.GENERATOR_VERSION - 1)
    make_synthetic_benchmark(tiny_config, body, layout, cache_dir=tmp_path)
    assert len(list(tmp_path.glob("*.pt"))) == 2


def test_ground_truth_is_consistent(tiny_benchmark, synthetic_body_and_layout):
    body, _ = synthetic_body_and_layout
    d = tiny_benchmark
    out = body(pose=d.pose, betas=d.betas)
    torch.testing.assert_close(out.joints, d.joints3d, atol=1e-5, rtol=0)
    cam = WeakPerspectiveCamera.from_vector(d.camera)
    # keypoint_noise = 0: keypoints are the projected joints
    visible = d.confidence > 0
    torch.testing.assert_close(cam.project(d.joints3d)[visible], d.keypoints[visible])
    # the pelvis projects inside the person mask
    px = cam.project_pixels(d.joints3d[:, :1], (32, 32))[:, 0].round().long()
    assert all(d.masks[i, px[i, 1], px[i, 0]] == 1 for i in range(len(d)))


def test_convention_views_and_extrinsics(tiny_benchmark):
    d = tiny_benchmark
    # X_cam(view k) = E_k[:3, :3] @ X_cam(view 0), about the pelvis
    assert torch.equal(d.extrinsics[:, :3, 3], torch.zeros(len(d), 3))
    assert torch.equal(d.extrinsics[:, 3], torch.tensor([0.0, 0, 0, 1]).expand(len(d), 4))
    v0, v1 = d.view == 0, d.view == 1
    rel0 = d.joints3d[v0] - d.joints3d[v0][:, :1]
    rel1 = d.joints3d[v1] - d.joints3d[v1][:, :1]
    rot = d.extrinsics[v1][:, :3, :3]
    torch.testing.assert_close(rel1, rel0 @ rot.transpose(1, 2), atol=1e-5, rtol=0)
    torch.testing.assert_close(rot[0], axis_angle_to_rotmat(torch.tensor([0.0, math.pi, 0.0])),
                               atol=1e-6, rtol=0)


def test_groups_and_samples(tiny_benchmark):
    d = tiny_benchmark
    clip = d.groups("clip")
    instant = d.groups("instant")
    # clip groups: one subject, clip and view, 3 frames each
    for g in clip.unique():
        sel = clip == g
        assert sel.sum() == 3 and d.view[sel].unique().numel() == 1
    # instant groups: the 2 views of one frame
    for g in instant.unique():
        sel = instant == g
        assert sel.sum() == 2 and d.frame[sel].unique().numel() == 1
    samples = d.samples(d.indices("test"), grouping="instant", labels="3d")
    assert all(isinstance(s, PoseSample) for s in samples) and len(samples) == 6
    assert samples[0].pose.shape == (24, 3, 3) and samples[0].mask.shape == (32, 32)
    assert d.samples(labels="none")[0].keypoints is None
    with pytest.raises(ValueError, match="grouping"):
        d.groups("person")


def test_convention_benchmark_rendering_uv_origin():
    # a square facing the camera covering the image, UV = identity map
    verts = torch.tensor([[[-1.0, -1.0, 0.0], [1.0, -1.0, 0.0], [1.0, 1.0, 0.0],
                           [-1.0, 1.0, 0.0]]])
    # camera frame y is down: vertex 0 (y = -1) is at the top of the image
    faces = torch.tensor([[0, 3, 1], [1, 3, 2]])
    uv = torch.tensor([[0.0, 1.0], [1.0, 1.0], [1.0, 0.0], [0.0, 0.0]])
    texture = torch.zeros(1, 3, 8, 8)
    texture[:, 0, :4] = 1.0  # top half of the texture image (v > 0.5) is red
    cam = WeakPerspectiveCamera.from_vector(torch.tensor([[1.0, 0.0, 0.0]]))
    # the benchmark's shading: flat, one light direction per image
    lighting = Lighting(0.45, 0.55, torch.tensor([[0.0, 0.0, -1.0]]), flat=True)
    out = render_mesh(verts, faces, cam, (16, 16), texture=texture, uv=uv, uv_faces=faces,
                      lighting=lighting)
    image, mask = out.image, out.mask
    assert mask.all()
    assert (image[0, 0, :7] > 0.99).all() and (image[0, 0, 9:] < 0.01).all()
    assert (image[0, 1:] < 0.01).all()


@pytest.mark.parametrize("field, value, expected", [
    ("background", "sky", "background: expected one of"),
    # an (H, W) pair crashed deep in torch (expand() got a tuple), a float likewise and
    # a negative side overflowed an allocation
    ("image_size", (32, 48), r"image_size: expected an int >= 8 \(the side of the square"),
    ("image_size", 32.0, "image_size: expected an int >= 8"),
    ("image_size", -4, "image_size: expected an int >= 8"),
    ("views", 0, "views: expected an int >= 1"),
    ("frames_per_clip", True, "frames_per_clip: expected an int >= 1"),
    ("texture_resolution", 1, "texture_resolution: expected an int >= 2"),
    ("occluders", 1.5, r"occluders: expected a number in \[0, 1\]"),
    ("keypoint_dropout", -0.1, r"keypoint_dropout: expected a number in \[0, 1\]"),
    ("ambient", float("nan"), "ambient: expected"),
    ("lighting_change", 1.0, r"lighting_change: expected a number in \[0, 1\)"),
    ("keypoint_noise", -1.0, "keypoint_noise: expected a finite number >= 0"),
    ("beta_std", float("inf"), "beta_std: expected a finite number >= 0"),
    ("seed", -1, "seed: expected an int >= 0"),
])
def test_bad_config_values_are_named(field, value, expected):
    with pytest.raises(ValueError, match=expected):
        SyntheticConfig(**{field: value})


def test_bad_config(synthetic_body_and_layout):
    body, layout = synthetic_body_and_layout
    with pytest.raises(ValueError, match="train_subjects, test_subjects: expected at least"):
        SyntheticConfig(train_subjects=0, test_subjects=0)
    with pytest.raises(TypeError, match="config: expected a SyntheticConfig, got dict"):
        make_synthetic_benchmark({"image_size": 32}, body, layout, use_cache=False)
    # the edge values are accepted: no test subjects, a constant light, no occluders
    SyntheticConfig(test_subjects=0, lighting_change=0.0, occluders=0.0, ambient=1.0)


@pytest.mark.parametrize("damage", ["truncated", "not a benchmark"])
def test_an_unreadable_cache_file_is_named_and_generated_again(
    tiny_benchmark, tiny_config, synthetic_body_and_layout, tmp_path, damage
):
    # a truncated cache file (a killed run, a full disk) made every later run fail with
    # the zip reader's RuntimeError, never naming the file, never rebuilding it
    body, layout = synthetic_body_and_layout
    make_synthetic_benchmark(tiny_config, body, layout, cache_dir=tmp_path)
    (path,) = tmp_path.glob("*.pt")
    if damage == "truncated":
        path.write_bytes(path.read_bytes()[:1000])
    else:
        torch.save({"images": torch.zeros(1)}, path)
    with pytest.warns(UserWarning, match=rf"synthetic benchmark cache: cannot use "
                      rf"{re.escape(str(path))} .*generating the benchmark again"):
        rebuilt = make_synthetic_benchmark(tiny_config, body, layout, cache_dir=tmp_path)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the file is good again
        loaded = make_synthetic_benchmark(tiny_config, body, layout, cache_dir=tmp_path)
    for name in ("images", "keypoints", "pose", "joints3d", "masks"):
        assert torch.equal(getattr(rebuilt, name), getattr(tiny_benchmark, name)), name
        assert torch.equal(getattr(loaded, name), getattr(tiny_benchmark, name)), name
    assert sorted(p.name for p in tmp_path.iterdir()) == [path.name]  # no temporary left


def test_the_cache_is_written_through_a_temporary_file_of_its_own(
    tiny_config, synthetic_body_and_layout, tmp_path
):
    # the cache was written through the fixed name <key>.tmp: a second process filling
    # the same entry at once wrote into the same file, and one renamed the other's
    # half-written bytes into place. Another process's temporary file, here still being
    # written, must be neither written to nor moved.
    body, layout = synthetic_body_and_layout
    make_synthetic_benchmark(tiny_config, body, layout, cache_dir=tmp_path)
    (path,) = tmp_path.glob("*.pt")
    path.unlink()
    other = path.with_suffix(".tmp")
    other.write_bytes(b"another process's half-written cache")
    make_synthetic_benchmark(tiny_config, body, layout, cache_dir=tmp_path)
    assert other.read_bytes() == b"another process's half-written cache"
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([path.name, other.name])
    assert torch.load(path, weights_only=True)["images"].shape[0] == tiny_config.num_images
