"""Tensors on the meta device (shape inference, deferred initialisation such as
Lightning's ``init_module(empty_init=True)``) have no values: the value checks pass
them, so cameras, body models, keypoints and metrics run; what depends on values
(the pairs of a group) says so by name."""

import pytest
import torch

from kornia_tpose.body.synthetic import synthetic_smpl
from kornia_tpose.core.check import check_finite, check_range, check_rotation
from kornia_tpose.geometry import WeakPerspectiveCamera
from kornia_tpose.losses import keypoint_loss, shape_consistency_loss, texture_consistency_loss
from kornia_tpose.metrics import mpjpe, pa_mpjpe


def meta(*shape, dtype=torch.float32):
    return torch.zeros(*shape, device="meta", dtype=dtype)


def test_value_checks_pass_meta_tensors_and_still_check_real_ones():
    check_finite(meta(3), "x")
    check_range(meta(3), "x", 0.0, 1.0)
    check_rotation(meta(2, 3, 3), "x")
    with pytest.raises(ValueError, match="x: expected finite values"):
        check_finite(torch.tensor([float("nan")]), "x")


def test_cameras_bodies_keypoints_and_metrics_run_on_meta():
    camera = WeakPerspectiveCamera(meta(2), meta(2, 2))
    assert camera.project(meta(2, 5, 3)).shape == (2, 5, 2)
    moved = WeakPerspectiveCamera(torch.ones(2), torch.zeros(2, 2)).to("meta")
    assert moved.device.type == "meta"
    out = synthetic_smpl().to("meta")(pose=meta(2, 24, 3))
    assert out.vertices.shape == (2, 5312, 3) and out.vertices.is_meta
    assert keypoint_loss(meta(2, 5, 3), meta(2, 5, 2), meta(2, 5), camera=camera).is_meta
    assert mpjpe(meta(2, 5, 3), meta(2, 5, 3)).is_meta
    assert pa_mpjpe(meta(2, 5, 3), meta(2, 5, 3)).is_meta


def test_group_pairs_need_values():
    group = torch.zeros(2, dtype=torch.long, device="meta")
    match = ("^group: expected group ids with values \\(the pairs depend on them\\), got a "
             "tensor on the meta device$")
    with pytest.raises(ValueError, match=match):
        shape_consistency_loss(meta(2, 10), group)
    with pytest.raises(ValueError, match=match):
        texture_consistency_loss(meta(2, 3, 8, 8), meta(2, 1, 8, 8), group)


def test_value_checks_step_aside_under_vmap_only():
    import torch.func

    from kornia_tpose.core.check import value_checks_enabled

    seen = []

    def probe(x):
        seen.append(value_checks_enabled())
        return x.sum()

    torch.func.vmap(probe)(torch.zeros(2, 3))
    torch.func.grad(probe)(torch.zeros(3))
    torch.func.vmap(torch.func.grad(probe))(torch.zeros(2, 3))
    assert seen == [False, True, False] and value_checks_enabled()
    # and outside a transform a bad value is still refused
    with pytest.raises(ValueError, match="x: expected finite values"):
        check_finite(torch.tensor([float("nan")]), "x")
