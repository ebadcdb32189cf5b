"""Joint errors with per-joint ``confidence``: each sample scored on its own joints.

A joint is scored where its confidence is > 0; a sample without a scored joint is not
scored. Checked against a NumPy loop (per sample: root centring, the scored joints of
the subset, Umeyama's similarity of test_metric_arguments or the least-squares scale,
the mean distance), on random masks with all-zero samples.
"""

import numpy as np
import pytest
import torch

from kornia_tpose.core.check import ShapeError, ValueCheckError
from kornia_tpose.metrics import MPJPE, NMPJPE, PAMPJPE, mpjpe, n_mpjpe, pa_mpjpe
from tests.metrics.test_metric_arguments import _umeyama_np as _umeyama

FUNCTIONS = {"none": mpjpe, "procrustes": pa_mpjpe, "scale": n_mpjpe}
CLASSES = {"none": MPJPE, "procrustes": PAMPJPE, "scale": NMPJPE}
J = 12


def _reference(pred, target, confidence, alignment, root, joints):
    """Per-sample errors (mm), NaN for the samples with no scored joint: a NumPy loop."""
    out = []
    subset = list(range(pred.shape[1])) if joints is None else list(joints)
    roots = [] if root is None else ([root] if isinstance(root, int) else list(root))
    for p, t, c in zip(pred, target, confidence, strict=True):
        if roots:
            p = p - np.mean([p[r] for r in roots], axis=0)
            t = t - np.mean([t[r] for r in roots], axis=0)
        keep = [j for j in subset if c[j] > 0]
        if not keep:
            out.append(np.nan)
            continue
        x, y = p[keep], t[keep]
        if alignment == "procrustes":
            x = _umeyama(x, y)
        elif alignment == "scale":
            x = (x * y).sum() / (x * x).sum() * x
        out.append(1000 * np.mean([np.linalg.norm(x[k] - y[k]) for k in range(len(keep))]))
    return np.array(out)


def _scene(seed, batch=9, roots=(0,)):
    """Joints in a camera frame and a random mask: some samples without any joint,
    the others with at least 5 scored joints, their root joints among them."""
    g = torch.Generator().manual_seed(seed)
    target = torch.randn(batch, J, 3, generator=g, dtype=torch.float64) * 0.3
    target = target + torch.tensor([0.2, -0.1, 3.0], dtype=torch.float64)
    noise = torch.randn(batch, J, 3, generator=g, dtype=torch.float64)
    pred = 1.3 * target + 0.05 * noise + torch.tensor([0.5, 0.0, 0.1], dtype=torch.float64)
    confidence = torch.rand(batch, J, generator=g, dtype=torch.float64)
    confidence[confidence < 0.35] = 0.0
    confidence[:, list(roots)] = 0.7
    confidence[:, 5:10] = 1.0  # enough joints for an alignment
    confidence[[i for i in (1, 4) if i < batch]] = 0.0  # no joint at all: not scored
    target[confidence == 0] = 50.0  # what stands there must not count
    return pred, target, confidence


CASES = [
    pytest.param("none", 0, None, id="mpjpe-root0"),
    pytest.param("none", (2, 3), [0, 2, 3, 5, 6, 7, 8, 9, 11], id="mpjpe-hips-subset"),
    pytest.param("none", None, None, id="mpjpe-no-root"),
    pytest.param("procrustes", None, None, id="pa"),
    pytest.param("procrustes", 0, [5, 1, 6, 7, 8, 9, 0], id="pa-root-subset"),
    pytest.param("scale", 0, None, id="n-mpjpe"),
    pytest.param("scale", (2, 3), [5, 6, 7, 8, 9, 10], id="n-mpjpe-hips-subset"),
]


def _roots(root):
    return () if root is None else ((root,) if isinstance(root, int) else tuple(root))


@pytest.mark.parametrize(("alignment", "root", "joints"), CASES)
def test_each_sample_on_its_own_scored_joints_matches_a_numpy_loop(alignment, root, joints):
    pred, target, confidence = _scene(3, roots=_roots(root))
    want = _reference(pred.numpy(), target.numpy(), confidence.numpy(), alignment, root,
                      joints)
    assert np.isnan(want).sum() == 2  # the all-zero samples
    fn = FUNCTIONS[alignment]
    got = fn(pred, target, root=root, joints=joints, confidence=confidence, reduction="none")
    assert got.shape == (9,)
    np.testing.assert_allclose(got.numpy(), want, rtol=1e-9, atol=1e-9)  # NaN where NaN
    mean = fn(pred, target, root=root, joints=joints, confidence=confidence)
    assert float(mean) == pytest.approx(float(np.nanmean(want)), rel=1e-10)
    # scoring every joint (the common ones, or all of them) would give another number
    every = fn(pred, target, root=root, joints=joints)
    assert abs(float(every) - float(np.nanmean(want))) > 1.0


@pytest.mark.parametrize(("alignment", "root", "joints"), CASES)
def test_accumulated_over_unequal_batches_equals_the_one_shot_value(alignment, root, joints):
    pred, target, confidence = _scene(5, batch=11, roots=_roots(root))
    want = _reference(pred.numpy(), target.numpy(), confidence.numpy(), alignment, root,
                      joints)
    one_shot = CLASSES[alignment](root=root, joints=joints)
    one_shot.update(pred, target, confidence)  # positionally
    metric = CLASSES[alignment](root=root, joints=joints)
    start = 0
    for size in (3, 1, 2, 5):  # the batch [1] (sample 1) has no scored joint
        stop = start + size
        metric.update(pred[start:stop], target[start:stop], confidence=confidence[start:stop])
        start = stop
    assert int(metric.count) == int(one_shot.count) == int(np.isfinite(want).sum()) == 9
    assert float(metric.compute()) == pytest.approx(float(one_shot.compute()), rel=1e-12)
    assert float(metric.compute()) == pytest.approx(float(np.nanmean(want)), rel=1e-10)
    functional = FUNCTIONS[alignment](pred, target, root=root, joints=joints,
                                      confidence=confidence)
    assert float(one_shot.compute()) == pytest.approx(float(functional), rel=1e-12)


def test_a_batch_without_a_scored_sample_adds_nothing_and_forward_gives_nan():
    pred, target, confidence = _scene(6)
    metric = PAMPJPE(root=0)
    metric.update(pred[:1], target[:1], confidence=confidence[:1])
    before = float(metric.compute())
    value = metric(pred[1:2], target[1:2], confidence=confidence[1:2])  # sample 1: none
    assert torch.isnan(value)
    assert int(metric.count) == 1 and float(metric.compute()) == before
    with pytest.raises(ValueError, match="^MPJPE.compute: expected at least one sample"):
        m = MPJPE()
        m.update(pred[1:2], target[1:2], confidence[1:2])
        m.compute()


@pytest.mark.parametrize("alignment", ["none", "procrustes", "scale"])
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("ones", [
    pytest.param(lambda b: torch.ones(b, J), id="float"),
    pytest.param(lambda b: torch.ones(b, J, dtype=torch.bool), id="bool"),
    pytest.param(lambda b: torch.full((b, J), 3, dtype=torch.int64), id="int"),
])
def test_confidence_of_ones_gives_the_unmasked_result_bit_for_bit(alignment, dtype, ones):
    pred, target, _ = _scene(8)
    pred, target = pred.to(dtype), target.to(dtype)
    fn = FUNCTIONS[alignment]
    for root, joints in ((None, None), (0, None), ((2, 3), [0, 4, 4, 7, 9])):
        kwargs = {"root": root, "joints": joints}
        for reduction in ("none", "mean"):
            plain = fn(pred, target, reduction=reduction, **kwargs)
            masked = fn(pred, target, reduction=reduction, confidence=ones(9), **kwargs)
            assert torch.equal(masked, plain), (root, joints, reduction)
        plain_metric, masked_metric = (CLASSES[alignment](**kwargs) for _ in range(2))
        plain_metric.update(pred, target)
        masked_metric.update(pred, target, ones(9))
        assert torch.equal(masked_metric.compute(), plain_metric.compute())


def test_confidence_is_a_mask_not_a_weight_and_unscored_targets_may_be_nan():
    pred, target, confidence = _scene(9)
    scaled = torch.where(confidence > 0, 0.01 + 5 * confidence, 0.0)
    nan_target = torch.where((confidence > 0)[..., None], target, torch.nan)
    for fn in FUNCTIONS.values():
        want = fn(pred, target, root=0, confidence=confidence, reduction="none")
        got = fn(pred, nan_target, root=0, confidence=scaled, reduction="none")
        torch.testing.assert_close(got, want, equal_nan=True, rtol=0, atol=0)


def test_a_single_scored_joint_and_the_gradient():
    pred, target, confidence = _scene(10, batch=3)
    confidence = torch.zeros_like(confidence)
    confidence[0, 3] = 1.0  # one joint: PA-MPJPE aligns it onto its target, error 0
    confidence[2, 2:9] = 1.0
    got = pa_mpjpe(pred, target, confidence=confidence, reduction="none")
    assert float(got[0]) < 1e-9 and torch.isnan(got[1])
    single = 1000 * float((pred[0, 3] - target[0, 3]).norm())
    assert float(mpjpe(pred, target, confidence=confidence, reduction="none")[0]) == \
        pytest.approx(single, rel=1e-12)
    leaf = pred.clone().requires_grad_()
    for fn in FUNCTIONS.values():
        grad, = torch.autograd.grad(fn(leaf, target, confidence=confidence), leaf)
        assert torch.isfinite(grad).all()
        assert bool((grad[confidence == 0] == 0).all())  # unscored joints have no say
        assert bool((grad[2, 2:9] != 0).any())


def test_bad_confidence_is_refused_naming_it():
    pred, target, confidence = _scene(11, batch=3)
    with pytest.raises(ShapeError, match=r"^confidence: expected shape \(B=3, J=12\), got "
                                         r"\(3, 11\)"):
        mpjpe(pred, target, confidence=confidence[:, :11])
    with pytest.raises(ShapeError, match=r"^confidence: expected shape"):
        MPJPE().update(pred, target, confidence[..., None])
    with pytest.raises(TypeError, match="^confidence: expected a torch.Tensor, got list"):
        pa_mpjpe(pred, target, confidence=confidence.tolist())
    with pytest.raises(TypeError, match="^confidence: expected a real tensor"):
        n_mpjpe(pred, target, confidence=confidence.to(torch.complex128))
    with pytest.raises(ValueCheckError, match=r"^confidence: expected values in \[0.0, inf\]"):
        mpjpe(pred, target, confidence=confidence - 0.5)
    bad = confidence.clone()
    bad[0, 0] = torch.nan
    with pytest.raises(ValueCheckError, match="^confidence: expected finite values"):
        mpjpe(pred, target, confidence=bad)
    with pytest.raises(ValueError, match=r"^confidence: expected a tensor on cpu .*got one "
                                         r"on meta"):
        mpjpe(pred, target, confidence=confidence.to("meta"))
    with pytest.raises(ValueCheckError, match="^target: expected finite values where the "
                                              "confidence is positive"):
        mpjpe(pred, torch.where(confidence[..., None] > 0, torch.nan, target),
              confidence=confidence)
    with pytest.raises(ValueError, match="^confidence: expected at least one sample with a "
                                         "scored joint"):
        mpjpe(pred, target, confidence=torch.zeros_like(confidence))
    # reduction="none" keeps every sample: NaN where none is scored
    assert torch.isnan(mpjpe(pred, target, confidence=torch.zeros_like(confidence),
                             reduction="none")).all()


@pytest.mark.parametrize(("root", "bad"), [(0, [0]), ((2, 3), [3]), ((2, 3), [2, 3])])
def test_a_scored_sample_without_its_root_joint_is_an_error(root, bad):
    pred, target, confidence = _scene(12, batch=4, roots=_roots(root))
    confidence[2, bad] = 0.0
    for fn in FUNCTIONS.values():
        with pytest.raises(ValueError, match=r"^confidence: samples \[2\] have confidence 0 "
                                             r"at the root joint\(s\)"):
            fn(pred, target, root=root, confidence=confidence)
        with pytest.raises(ValueError, match=r"^confidence: samples \[2\]"):
            CLASSES["none"](root=root).update(pred, target, confidence=confidence)
    # a sample with no scored joint at all is not scored, its root no matter
    confidence[2] = 0.0
    assert torch.isnan(mpjpe(pred, target, root=root, confidence=confidence,
                             reduction="none")[2])
