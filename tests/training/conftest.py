"""Fixtures of the training tests: the synthetic body, its UV layout, a tiny benchmark."""

import pytest

from kornia_tpose.body.synthetic import synthetic_smpl, write_synthetic_model
from kornia_tpose.texture import load_uv_obj
from kornia_tpose.training.synthetic.benchmark import SyntheticConfig, make_synthetic_benchmark

TINY = SyntheticConfig(
    train_subjects=1, test_subjects=1, clips_per_subject=1, frames_per_clip=3, views=2,
    image_size=32, texture_resolution=32, keypoint_noise=0.0, seed=7,
)


@pytest.fixture(scope="session")
def tiny_config():
    return TINY


@pytest.fixture(scope="session")
def synthetic_paths(tmp_path_factory):
    return write_synthetic_model(tmp_path_factory.mktemp("synthetic_model"))


@pytest.fixture(scope="session")
def synthetic_body_and_layout(synthetic_paths):
    return synthetic_smpl(), load_uv_obj(synthetic_paths.obj)


@pytest.fixture(scope="session")
def tiny_benchmark(synthetic_body_and_layout, tmp_path_factory):
    body, layout = synthetic_body_and_layout
    cache = tmp_path_factory.mktemp("synthetic_cache")
    return make_synthetic_benchmark(TINY, body, layout, cache_dir=cache)


@pytest.fixture
def data(tiny_benchmark, tmp_path):
    """A data folder of three test images of the tiny benchmark (with their 3D joints)."""
    from kornia_tpose.training.data.folder import write_folder

    d = tiny_benchmark
    idx = d.indices("test")[:3]
    return write_folder(tmp_path / "data", d.images[idx], d.keypoints[idx], d.confidence[idx],
                        d.groups()[idx], d.frame[idx], d.joints3d[idx])
