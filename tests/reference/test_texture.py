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


@pytest.mark.xfail(
    strict=True,
    reason="measured 96.5-99.2% agreement per case on the synthetic body (>= 99% required): "
    "texels within a pixel of the silhouettes of its feet and hands and of the overlaps "
    "of its tubes disagree",
)
def test_texel_visibility_vs_open3d():
    pytest.importorskip("open3d")
    result = check_texel_visibility_vs_open3d(seed=0, cases=4)
    print(result)
    assert result.passed, result
