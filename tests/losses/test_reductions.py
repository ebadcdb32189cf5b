"""One ``reduction`` for every loss: ``"none"`` of the losses that lacked it, against loops.

Each ``"none"`` is checked against a slow numpy loop written here (no library code),
and the documented mean of the ``"none"`` values against the ``"mean"`` value. The
shared helper :func:`~kornia_tpose.losses.reduction.reduce_loss` is checked against
loops too, and the options (``reduction``, ``eps``, ``sharpness``) are keyword-only.
"""

import itertools

import numpy as np
import pytest
import torch

import kornia_tpose.losses as losses
from kornia_tpose.geometry.camera import WeakPerspectiveCamera
from kornia_tpose.losses import (
    CameraScaleLoss,
    KeypointLoss,
    LSGANDiscriminatorLoss,
    LSGANGeneratorLoss,
    ShapeConsistencyLoss,
    ShapePriorLoss,
    SMPLParameterLoss,
    TextureConsistencyLoss,
    VertexLoss,
    camera_scale_loss,
    fit_gain_bias,
    lsgan_discriminator_loss,
    lsgan_generator_loss,
    pairwise_penalty,
    reduce_loss,
    shape_consistency_loss,
    shape_prior_loss,
    smpl_parameter_loss,
    vertex_loss,
)

PENALTIES = ["l1", "l2", "charbonnier"]
EPS = 0.3


def _rho(x, penalty):
    """The penalties, written out in numpy."""
    if penalty == "l1":
        return np.abs(x)
    if penalty == "l2":
        return x * x
    return np.sqrt(x * x + EPS * EPS) - EPS


def _pairs(group, mode):
    """The pairs (i, j), i < j, of frames of one group, by a loop: "all" ordered by i then
    j, "consecutive" (each frame and the next one of its group) by group id then i."""
    group = list(group)
    if mode == "all":
        return [(i, j) for i, j in itertools.combinations(range(len(group)), 2)
                if group[i] == group[j]]
    out = []
    for i in range(len(group)):
        nxt = [j for j in range(i + 1, len(group)) if group[j] == group[i]]
        if nxt:
            out.append((group[i], i, nxt[0]))
    return [(i, j) for _, i, j in sorted(out)]


def _generator(seed):
    return torch.Generator().manual_seed(seed)


@pytest.mark.parametrize("penalty", PENALTIES)
@pytest.mark.parametrize("mode", ["all", "consecutive"])
def test_shape_consistency_none_is_per_pair_and_its_mean_the_mean(penalty, mode):
    g = _generator(0)
    group = torch.tensor([3, 1, 3, 3, 1, 7, 3])
    betas = torch.randn(7, 10, generator=g, dtype=torch.float64)
    per_pair = shape_consistency_loss(betas, group, pairs=mode, penalty=penalty, eps=EPS,
                                      reduction="none")
    b = betas.numpy()
    expected = [_rho(b[i] - b[j], penalty).mean() for i, j in _pairs(group.tolist(), mode)]
    assert per_pair.shape == (len(expected),)
    np.testing.assert_allclose(per_pair.numpy(), expected, rtol=1e-12, atol=1e-15)
    mean = shape_consistency_loss(betas, group, pairs=mode, penalty=penalty, eps=EPS)
    torch.testing.assert_close(per_pair.mean(), mean, rtol=1e-12, atol=0)
    module = ShapeConsistencyLoss(pairs=mode, penalty=penalty, eps=EPS, reduction="none")
    torch.testing.assert_close(module(betas, group), per_pair, rtol=0, atol=0)
    torch.testing.assert_close(
        pairwise_penalty(betas, group, pairs=mode, penalty=penalty, eps=EPS, reduction="none"),
        per_pair, rtol=0, atol=0)


def test_shape_consistency_none_without_pairs_is_empty_and_reaches_only_its_pair():
    empty = shape_consistency_loss(torch.rand(3, 10), torch.tensor([0, 1, 2]), reduction="none")
    assert empty.shape == (0,)
    betas = torch.rand(4, 10, dtype=torch.float64, requires_grad=True)
    shape_consistency_loss(betas, torch.tensor([0, 1, 0, 1]), reduction="none")[1].backward()
    assert betas.grad[[0, 2]].abs().max() == 0 and betas.grad[[1, 3]].abs().min() > 0


def _labelled_samples(seed, b=6):
    mask = torch.rand(b, generator=_generator(seed)) > 0.4
    mask[0], mask[1] = True, False
    return mask


@pytest.mark.parametrize("penalty", PENALTIES)
def test_vertex_loss_none_is_each_labelled_sample_and_its_mean_over_them_the_mean(penalty):
    g = _generator(1)
    pred = torch.randn(6, 9, 3, generator=g, dtype=torch.float64)
    gt = torch.randn(6, 9, 3, generator=g, dtype=torch.float64)
    mask = _labelled_samples(1)
    gt[~mask] = float("nan")  # unlabelled: never read
    per_sample = vertex_loss(pred, gt, mask, penalty=penalty, eps=EPS, reduction="none")
    p, t = pred.numpy(), gt.numpy()
    expected = [_rho(p[b] - t[b], penalty).mean() if mask[b] else 0.0 for b in range(6)]
    assert per_sample.shape == (6,)
    np.testing.assert_allclose(per_sample.numpy(), expected, rtol=1e-12, atol=0)
    mean = vertex_loss(pred, gt, mask, penalty=penalty, eps=EPS)
    torch.testing.assert_close(per_sample[mask].mean(), mean, rtol=1e-12, atol=0)
    module = VertexLoss(penalty=penalty, eps=EPS, reduction="none")
    torch.testing.assert_close(module(pred, gt, mask), per_sample, rtol=0, atol=0)


@pytest.mark.parametrize("penalty", PENALTIES)
def test_smpl_parameter_loss_none_is_each_labelled_sample(penalty):
    g = _generator(2)
    b, j, k, weight = 6, 5, 4, 0.7
    pred_rot = torch.randn(b, j, 3, 3, generator=g, dtype=torch.float64)
    q, _ = torch.linalg.qr(torch.randn(b, j, 3, 3, generator=g, dtype=torch.float64))
    gt_rot = q * torch.linalg.det(q)[..., None, None]  # rotations (det +1)
    pred_betas = torch.randn(b, k, generator=g, dtype=torch.float64)
    gt_betas = torch.randn(b, k, generator=g, dtype=torch.float64)
    mask = _labelled_samples(2)
    gt_betas[~mask] = float("nan")
    args = (pred_rot, gt_rot, pred_betas, gt_betas, mask)
    per_sample = smpl_parameter_loss(*args, betas_weight=weight, penalty=penalty, eps=EPS,
                                     reduction="none")
    pr, gr, pb, gb = (x.numpy() for x in args[:4])
    expected = [_rho(pr[i] - gr[i], penalty).mean() + weight * _rho(pb[i] - gb[i], penalty).mean()
                if mask[i] else 0.0 for i in range(b)]
    assert per_sample.shape == (b,)
    np.testing.assert_allclose(per_sample.numpy(), expected, rtol=1e-12, atol=0)
    mean = smpl_parameter_loss(*args, betas_weight=weight, penalty=penalty, eps=EPS)
    torch.testing.assert_close(per_sample[mask].mean(), mean, rtol=1e-12, atol=0)
    module = SMPLParameterLoss(betas_weight=weight, penalty=penalty, eps=EPS, reduction="none")
    torch.testing.assert_close(module(*args), per_sample, rtol=0, atol=0)


def test_supervised_none_without_a_labelled_sample_is_zero_with_a_zero_gradient():
    pred = torch.rand(3, 4, 3, dtype=torch.float64, requires_grad=True)
    none = torch.zeros(3, dtype=torch.bool)
    out = vertex_loss(pred, torch.full((3, 4, 3), float("nan"), dtype=torch.float64), none,
                      reduction="none")
    out.sum().backward()
    assert out.tolist() == [0.0, 0.0, 0.0] and pred.grad.abs().max() == 0


def test_shape_prior_and_camera_scale_none_are_per_sample():
    g = _generator(3)
    betas = torch.randn(5, 10, generator=g, dtype=torch.float64)
    per_sample = shape_prior_loss(betas, reduction="none")
    expected = [float(np.sum(row * row)) for row in betas.numpy()]
    np.testing.assert_allclose(per_sample.numpy(), expected, rtol=1e-13, atol=0)
    torch.testing.assert_close(per_sample.mean(), shape_prior_loss(betas), rtol=1e-13, atol=0)
    torch.testing.assert_close(ShapePriorLoss(reduction="none")(betas), per_sample)
    assert shape_prior_loss(betas[:0], reduction="none").shape == (0,)

    scale = torch.randn(5, generator=g, dtype=torch.float64)
    per_sample = camera_scale_loss(scale, sharpness=3.0, reduction="none")
    expected = [float(np.exp(-3.0 * s) ** 2) for s in scale.tolist()]
    np.testing.assert_allclose(per_sample.numpy(), expected, rtol=1e-13, atol=0)
    torch.testing.assert_close(per_sample.mean(), camera_scale_loss(scale, sharpness=3.0),
                               rtol=1e-13, atol=0)
    module = CameraScaleLoss(sharpness=3.0, reduction="none")
    torch.testing.assert_close(module(scale), per_sample)
    assert camera_scale_loss(scale[:0], reduction="none").shape == (0,)


@pytest.mark.parametrize("sizes", [(4, 6), (3, 3), (0, 2), (2, 0)])
def test_lsgan_discriminator_none_is_per_scored_sample_real_first(sizes):
    g = _generator(4)
    real = torch.randn(sizes[0], 25, generator=g, dtype=torch.float64)
    fake = torch.randn(sizes[1], 25, generator=g, dtype=torch.float64)
    per_sample = lsgan_discriminator_loss(real, fake, reduction="none")
    expected = ([float(np.sum((r - 1.0) ** 2)) for r in real.numpy()]
                + [float(np.sum(f**2)) for f in fake.numpy()])
    assert per_sample.shape == (sum(sizes),)
    np.testing.assert_allclose(per_sample.numpy(), expected, rtol=1e-13, atol=0)
    # the mean: the real part's plain mean plus the fake part's (an empty part adds 0)
    parts = [np.mean(x) if len(x) else 0.0
             for x in (expected[:sizes[0]], expected[sizes[0]:])]
    np.testing.assert_allclose(float(lsgan_discriminator_loss(real, fake)), sum(parts),
                               rtol=1e-13, atol=0)
    torch.testing.assert_close(LSGANDiscriminatorLoss(reduction="none")(real, fake), per_sample)


def test_the_module_repr_shows_the_new_reductions():
    for module in (ShapeConsistencyLoss(reduction="none"), VertexLoss(reduction="none"),
                   SMPLParameterLoss(reduction="none"), ShapePriorLoss(reduction="none"),
                   CameraScaleLoss(reduction="none"), LSGANDiscriminatorLoss(reduction="none")):
        assert "reduction='none'" in repr(module), repr(module)


_SUM = r"^reduction: expected one of \['mean', 'none'\], got 'sum'"


@pytest.mark.parametrize("call", [
    lambda r: shape_consistency_loss(torch.zeros(2, 3), torch.tensor([0, 0]), reduction=r),
    lambda r: ShapeConsistencyLoss(reduction=r),
    lambda r: pairwise_penalty(torch.zeros(2, 3), torch.tensor([0, 0]), reduction=r),
    lambda r: vertex_loss(torch.zeros(1, 2, 3), torch.zeros(1, 2, 3), reduction=r),
    lambda r: VertexLoss(reduction=r),
    lambda r: smpl_parameter_loss(torch.eye(3).expand(1, 2, 3, 3), torch.eye(3).expand(1, 2, 3, 3),
                                  torch.zeros(1, 4), torch.zeros(1, 4), reduction=r),
    lambda r: SMPLParameterLoss(reduction=r),
    lambda r: shape_prior_loss(torch.zeros(1, 3), reduction=r),
    lambda r: ShapePriorLoss(reduction=r),
    lambda r: camera_scale_loss(torch.ones(2), reduction=r),
    lambda r: CameraScaleLoss(reduction=r),
    lambda r: lsgan_discriminator_loss(torch.zeros(1, 3), torch.zeros(1, 3), reduction=r),
    lambda r: LSGANDiscriminatorLoss(reduction=r),
    lambda r: reduce_loss(torch.zeros(2), r),
])
def test_an_unknown_reduction_is_refused_by_name(call):
    with pytest.raises(ValueError, match=_SUM):
        call("sum")


# ---- the shared helper ----------------------------------------------------------------

def test_reduce_loss_with_tensor_weights_is_the_pooled_and_the_per_row_weighted_mean():
    g = _generator(5)
    terms = torch.rand(5, 3, 4, generator=g, dtype=torch.float64)
    weight = torch.rand(5, 3, 4, generator=g, dtype=torch.float64)
    weight[2] = 0.0  # a row without weight
    numerator = weight * terms
    n, w = numerator.numpy(), weight.numpy()
    rows = [float(n[b].sum() / w[b].sum()) if w[b].sum() > 0 else 0.0 for b in range(5)]
    np.testing.assert_allclose(reduce_loss(numerator, "none", weight=weight).numpy(), rows,
                               rtol=1e-13, atol=0)
    np.testing.assert_allclose(float(reduce_loss(numerator, "mean", weight=weight)),
                               n.sum() / w.sum(), rtol=1e-13, atol=0)
    # broadcast weights: one per row
    row_weight = torch.rand(5, 1, 1, generator=g, dtype=torch.float64)
    np.testing.assert_allclose(float(reduce_loss(terms, "mean", weight=row_weight)),
                               terms.numpy().sum() / (row_weight.numpy().sum() * 12), rtol=1e-13)


def test_reduce_loss_without_any_weight_is_zero_with_a_zero_gradient():
    numerator = torch.rand(3, 4, dtype=torch.float64, requires_grad=True)
    for reduction in ("mean", "none"):
        out = reduce_loss(numerator * 0, reduction, weight=torch.zeros(3, 4, dtype=torch.float64))
        assert not out.abs().max() > 0 and torch.isfinite(out).all()
        (grad,) = torch.autograd.grad(out.sum(), numerator)
        assert grad.abs().max() == 0


def test_reduce_loss_with_a_number_or_none_as_weight():
    g = _generator(6)
    x = torch.rand(4, 5, generator=g, dtype=torch.float64)
    a = x.numpy()
    np.testing.assert_allclose(reduce_loss(x, "none", weight=2.0).numpy(),
                               [row.sum() / 10 for row in a], rtol=1e-13)
    np.testing.assert_allclose(float(reduce_loss(x, "mean", weight=2.0)), a.sum() / 40, rtol=1e-13)
    # None: each row weighs 1 and is the sum of its terms
    np.testing.assert_allclose(reduce_loss(x, "none").numpy(), [row.sum() for row in a],
                               rtol=1e-13)
    np.testing.assert_allclose(float(reduce_loss(x, "mean")), np.mean([row.sum() for row in a]),
                               rtol=1e-13)
    assert float(reduce_loss(x[:0], "mean")) == 0.0
    assert float(reduce_loss(x[:0], "mean", weight=1.0)) == 0.0
    assert reduce_loss(x[:0], "none", weight=1.0).shape == (0,)


def test_every_loss_module_uses_the_one_reduction_type():
    from kornia_tpose.losses import (
        adversarial,
        camera_scale,
        keypoints,
        pairs,
        reduction,
        shape_consistency,
        shape_prior,
        silhouette,
        supervised,
        texture_consistency,
    )
    for module in (adversarial, camera_scale, keypoints, pairs, shape_consistency, shape_prior,
                   silhouette, supervised, texture_consistency):
        assert module.Reduction is reduction.Reduction, module.__name__
    assert losses.Reduction is reduction.Reduction and losses.REDUCTIONS == ("mean", "none")


# ---- keyword-only options --------------------------------------------------------------

def test_options_are_keyword_only():
    scale = torch.ones(2)
    with pytest.raises(TypeError):
        camera_scale_loss(scale, 10.0)
    with pytest.raises(TypeError):
        CameraScaleLoss(10.0)
    with pytest.raises(TypeError):
        lsgan_generator_loss(torch.zeros(2, 3), "none")
    with pytest.raises(TypeError):
        lsgan_discriminator_loss(torch.zeros(2, 3), torch.zeros(2, 3), "none")
    with pytest.raises(TypeError):
        shape_prior_loss(torch.zeros(2, 3), "none")
    s = torch.rand(1, 3, 4)
    with pytest.raises(TypeError):
        fit_gain_bias(s, s, torch.ones(1, 1, 4), 1e-3)
    # a Module's forward takes the fields TexturePoseLoss passes positionally (a module
    # given to it in place of the default is called so): the camera, the texel weight
    camera = WeakPerspectiveCamera.from_vector(torch.tensor([[1.0, 0.0, 0.0]]))
    joints, keypoints = torch.zeros(1, 2, 3), torch.zeros(1, 2, 2)
    assert float(KeypointLoss()(joints, keypoints, None, camera)) == 0.0
    texture, visibility = torch.rand(2, 3, 4, 4), torch.ones(2, 1, 4, 4)
    group, weight = torch.tensor([0, 0]), torch.ones(2, 1, 4, 4)
    torch.testing.assert_close(
        TextureConsistencyLoss()(texture, visibility, group, weight),
        losses.texture_consistency_loss(texture, visibility, group, texel_weight=weight))
    torch.testing.assert_close(LSGANGeneratorLoss(reduction="none")(torch.zeros(2, 3)),
                               torch.full((2,), 3.0))
