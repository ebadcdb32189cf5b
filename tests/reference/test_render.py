import numpy as np
import pytest
import torch

from kornia_tpose.reference.registry import registered_checks

pytest.importorskip("open3d")

from kornia_tpose.reference.render import (  # noqa: E402
    check_rasterizer_vs_open3d,
    open3d_face_image,
    random_raster_case,
)
from kornia_tpose.render import rasterize  # noqa: E402


def test_rasterizer_matches_open3d():
    result = check_rasterizer_vs_open3d(seed=0, cases=8)
    print(f"{result.name}: {result.agreement:.4g} ({result.metric}), {result.detail}")
    assert result.cases == 8
    assert result.passed, result


def test_open3d_oracle_sees_a_half_pixel_shift():
    # The comparison is not vacuous: our rasterization of the image shifted by half a
    # pixel disagrees with open3d's unshifted face image on many pixels.
    case = random_raster_case(np.random.default_rng(1), body=False, pinhole=False)
    ref, _, _ = open3d_face_image(case)
    screen = case["camera"].to_screen(case["vertices"], case["image_size"])
    shifted = rasterize(screen + torch.tensor([0.5, 0.0, 0.0], dtype=screen.dtype),
                        case["faces"], case["image_size"]).pix_to_face[0].numpy()
    either = (shifted >= 0) | (ref >= 0)
    assert ((shifted == ref) & either).sum() / either.sum() < 0.95


def test_render_check_is_registered():
    assert registered_checks()["rasterizer_vs_open3d"].func is check_rasterizer_vs_open3d
