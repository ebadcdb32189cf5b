"""Property-based tests of the public losses and metrics (hypothesis, issue 14).

Over random shapes (sometimes wrong), dtypes (sometimes not floating), NaN and
infinite values (sometimes where a mask leaves them out) and empty batches, every
call gives either a clear error (a ``ValueError`` or ``TypeError``, the library's
``ShapeError`` / ``ValueCheckError`` among them, whose message starts with the name
of an argument) or a finite result of the documented shape.
"""

from __future__ import annotations

import math

import pytest
import torch

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from kornia_tpose.geometry import WeakPerspectiveCamera  # noqa: E402
from kornia_tpose.losses import (  # noqa: E402
    joints3d_loss,
    keypoint_loss,
    shape_consistency_loss,
    texture_consistency_loss,
)
from kornia_tpose.metrics import mpjpe, pa_mpjpe  # noqa: E402

SETTINGS = settings(max_examples=50, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.too_slow])
FLOATS = [torch.float64, torch.float32, torch.float16, torch.bfloat16]
SPECIAL = [None, None, None, math.nan, math.inf, -math.inf]


@st.composite
def tensors(draw, shape, dtypes=FLOATS, low=-3.0, high=3.0, wrong_shape=True):
    """A tensor of about ``shape``: sometimes another shape, dtype or a non-finite entry."""
    shape = list(shape)
    if wrong_shape and shape and draw(st.integers(0, 9)) == 0:
        axis = draw(st.integers(0, len(shape) - 1))
        shape[axis] = draw(st.integers(0, 4))
    dtype = draw(st.sampled_from(list(dtypes) + ([torch.int64] if draw(st.integers(0, 14)) == 0
                                                 else [])))
    seed = draw(st.integers(0, 2**31 - 1))
    x = low + (high - low) * torch.rand(shape, generator=torch.Generator().manual_seed(seed),
                                        dtype=torch.float64)
    special = draw(st.sampled_from(SPECIAL))
    if special is not None and x.numel():
        x.view(-1)[draw(st.integers(0, x.numel() - 1))] = special
    return x.to(dtype) if dtype.is_floating_point else x.round().to(dtype)


def _check(call, names, shape):
    """A clear error naming an argument, or a finite result of ``shape``."""
    try:
        out = call()
    except (ValueError, TypeError) as err:
        message = str(err)
        hypothesis.event(f"error {type(err).__name__}: {message.split(':', 1)[0]}")
        assert any(message.startswith(n) for n in names), f"no argument named: {message!r}"
        assert ":" in message and "expected" in message, message
        return None
    assert isinstance(out, torch.Tensor) and tuple(out.shape) == tuple(shape), out.shape
    assert bool(torch.isfinite(out).all()), out
    hypothesis.event("finite result")
    return out


@st.composite
def groups(draw, batch):
    return torch.tensor(draw(st.lists(st.integers(0, 2), min_size=batch, max_size=batch)),
                        dtype=torch.int64)


@SETTINGS
@given(data=st.data(), batch=st.integers(0, 5), channels=st.integers(1, 3),
       size=st.integers(1, 5), reduction=st.sampled_from(["mean", "none"]),
       photometric=st.booleans(), penalty=st.sampled_from(["l1", "l2", "charbonnier"]))
def test_texture_consistency_loss(data, batch, channels, size, reduction, photometric,
                                  penalty):
    texture = data.draw(tensors((batch, channels, size, size)))
    visibility = data.draw(tensors((batch, 1, size, size), low=-0.2, high=1.2))
    if data.draw(st.booleans()):
        visibility = visibility.clamp(0, 1).round() if visibility.is_floating_point() \
            else visibility
    group = data.draw(groups(batch))
    names = ("texture", "visibility", "group", "texel_weight", "source", "target", "weight")

    def call():
        return texture_consistency_loss(texture, visibility, group, photometric=photometric,
                                        penalty=penalty, reduction=reduction)
    if reduction == "mean":
        shape = ()
    else:
        same = group[:, None] == group[None, :]
        shape = (int(torch.triu(same, 1).sum()),) if group.shape[0] == batch else ()
    _check(call, names, shape)


@SETTINGS
@given(data=st.data(), batch=st.integers(0, 5), k=st.integers(1, 6),
       pairs=st.sampled_from(["all", "consecutive"]))
def test_shape_consistency_loss(data, batch, k, pairs):
    betas = data.draw(tensors((batch, k)))
    group = data.draw(groups(batch))
    _check(lambda: shape_consistency_loss(betas, group, pairs=pairs), ("betas", "group"), ())


@SETTINGS
@given(data=st.data(), batch=st.integers(0, 4), k=st.integers(1, 6),
       with_camera=st.booleans(), spin_style=st.booleans(),
       penalty=st.sampled_from(["l1", "l2", "charbonnier"]))
def test_keypoint_loss(data, batch, k, with_camera, spin_style, penalty):
    dtype = data.draw(st.sampled_from(FLOATS))
    points = data.draw(tensors((batch, k, 3 if with_camera else 2), dtypes=[dtype]))
    keypoints = data.draw(tensors((batch, k, 3 if spin_style else 2), dtypes=[dtype]))
    confidence = None if spin_style else data.draw(tensors((batch, k), dtypes=[dtype],
                                                           low=-0.1, high=1.0))
    camera = None
    if with_camera:
        scale = data.draw(st.floats(-0.5, 2.0) | st.sampled_from([math.nan, math.inf]))
        try:
            camera = WeakPerspectiveCamera.from_vector(
                torch.tensor([[scale, 0.1, -0.1]] * batch, dtype=torch.float64).to(dtype)
                if batch else torch.zeros(0, 3, dtype=dtype))
        except ValueError as err:
            assert str(err).startswith("cam"), err
            return
    names = ("points", "keypoints", "confidence", "camera", "cam")
    _check(lambda: keypoint_loss(points, keypoints, confidence, camera=camera,
                                 penalty=penalty), names, ())


@SETTINGS
@given(data=st.data(), batch=st.integers(0, 4), joints=st.integers(0, 7),
       root=st.sampled_from([None, 0, (0, 1)]), with_confidence=st.booleans(),
       with_mask=st.booleans())
def test_joints3d_loss(data, batch, joints, root, with_confidence, with_mask):
    dtype = data.draw(st.sampled_from(FLOATS))
    pred = data.draw(tensors((batch, joints, 3), dtypes=[dtype]))
    gt = data.draw(tensors((batch, joints, 3), dtypes=[dtype]))
    confidence = data.draw(tensors((batch, joints), dtypes=[dtype], low=-0.1, high=1.0)) \
        if with_confidence else None
    mask = torch.tensor(data.draw(st.lists(st.booleans(), min_size=batch, max_size=batch)),
                        dtype=torch.bool) if with_mask else None
    names = ("pred_joints", "gt_joints", "confidence", "mask", "root")
    _check(lambda: joints3d_loss(pred, gt, mask, confidence=confidence, root=root), names, ())


@SETTINGS
@given(data=st.data(), batch=st.integers(0, 4), joints=st.integers(0, 7),
       metric=st.sampled_from([mpjpe, pa_mpjpe]), reduction=st.sampled_from(["mean", "none"]),
       subset=st.sampled_from([None, [], [0], [0, 2], [1, 5]]),
       root=st.sampled_from([None, 0]), collapse=st.booleans())
def test_mpjpe_and_pa_mpjpe(data, batch, joints, metric, reduction, subset, root, collapse):
    dtype = data.draw(st.sampled_from(FLOATS))
    pred = data.draw(tensors((batch, joints, 3), dtypes=[dtype]))
    target = data.draw(tensors((batch, joints, 3), dtypes=[dtype]))
    if collapse and target.is_floating_point():
        target = torch.zeros_like(target) + 0.5  # a collapsed target
    pred = pred.requires_grad_(True) if pred.is_floating_point() else pred
    shape = () if reduction == "mean" else (batch,)
    out = _check(lambda: metric(pred, target, root=root, joints=subset, reduction=reduction),
                 ("pred", "target", "joints", "root"), shape)
    if out is not None and out.numel() and out.requires_grad:
        out.sum().backward()
        assert bool(torch.isfinite(pred.grad).all())
