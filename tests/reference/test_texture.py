import pytest

pytest.importorskip("cv2")

from kornia_tpose.reference.texture import (  # noqa: E402
    check_texel_visibility_vs_open3d,
    check_texture_sampling_vs_cv2_remap,
)


def test_texture_sampling_vs_cv2_remap():
    result = check_texture_sampling_vs_cv2_remap(seed=0, cases=2)
    print(result)
    assert result.passed, result


def test_texel_visibility_vs_open3d():
    pytest.importorskip("open3d")
    result = check_texel_visibility_vs_open3d(seed=0, cases=4)
    print(result)
    assert result.passed, result
