import math

import pytest
import torch
from scipy.spatial.transform import Rotation

from kornia_tpose.core.check import ShapeError
from kornia_tpose.metrics import (
    MPJPE,
    NMPJPE,
    PAMPJPE,
    JointError,
    center_on_root,
    mpjpe,
    n_mpjpe,
    pa_mpjpe,
)


def _pair(seed, batch=4, joints=17, dtype=torch.float64):
    g = torch.Generator().manual_seed(seed)
    return (
        torch.randn(batch, joints, 3, generator=g, dtype=dtype) * 0.3,
        torch.randn(batch, joints, 3, generator=g, dtype=dtype) * 0.3,
    )


def test_mpjpe_matches_loop(dtype, device):
    pred, gt = (x.to(dtype=dtype, device=device) for x in _pair(0))
    per_sample = mpjpe(pred, gt, reduction="none")
    for b in range(4):
        expected = 1000 * sum(
            math.sqrt(sum((float(pred[b, j, d]) - float(gt[b, j, d])) ** 2 for d in range(3)))
            for j in range(17)
        ) / 17
        assert abs(float(per_sample[b]) - expected) < 1e-3
    torch.testing.assert_close(mpjpe(pred, gt), per_sample.mean())


def test_convention_millimetres_from_metres():
    gt = torch.zeros(1, 3, 3)
    pred = gt.clone()
    pred[..., 0] = 0.05  # 5 cm everywhere
    torch.testing.assert_close(float(mpjpe(pred, gt)), 50.0)


def test_convention_root_then_subset():
    pred, gt = _pair(1)
    subset = [3, 1, 0, 5]
    root = (2, 3)
    expected = mpjpe(center_on_root(pred, root)[:, subset], center_on_root(gt, root)[:, subset])
    torch.testing.assert_close(mpjpe(pred, gt, root=root, joints=subset), expected)
    # a global translation disappears once root-centred
    torch.testing.assert_close(
        mpjpe(pred + torch.tensor([1.0, 2.0, 3.0], dtype=torch.float64), pred, root=0),
        torch.tensor(0.0, dtype=torch.float64),
    )


def test_convention_lsp14_evaluation_subset_one_liner():
    from kornia_tpose.body.joints import H36M_TO_LSP14, h36m_to_lsp14

    pred, gt = _pair(5)  # 17 Human3.6M joints
    # Protocol 2 style: the reconstruction error on the 14 LSP joints
    torch.testing.assert_close(
        pa_mpjpe(pred, gt, joints=H36M_TO_LSP14), pa_mpjpe(h36m_to_lsp14(pred), h36m_to_lsp14(gt))
    )
    # MPJPE on the 14 joints after centring on the H36M pelvis (joint 0)
    torch.testing.assert_close(
        mpjpe(pred, gt, root=0, joints=H36M_TO_LSP14),
        mpjpe(h36m_to_lsp14(pred - pred[:, :1]), h36m_to_lsp14(gt - gt[:, :1])),
    )


def test_pa_mpjpe_invariances_and_bounds():
    pred, gt = _pair(2)
    rot = torch.from_numpy(Rotation.random(4, random_state=0).as_matrix())
    moved = 2.5 * pred @ rot.transpose(1, 2) + torch.randn(4, 1, 3, dtype=torch.float64)
    torch.testing.assert_close(pa_mpjpe(moved, gt), pa_mpjpe(pred, gt))
    assert float(pa_mpjpe(pred, gt)) <= float(n_mpjpe(pred, gt, root=0)) + 1e-9
    assert float(n_mpjpe(pred, gt, root=0)) <= float(mpjpe(pred, gt, root=0)) + 1e-9
    torch.testing.assert_close(n_mpjpe(3.0 * gt, gt), torch.tensor(0.0, dtype=torch.float64))


def test_n_mpjpe_optimal_scale_is_a_minimum():
    pred, gt = _pair(3, batch=1)
    base = float(n_mpjpe(pred, gt))
    s = float((pred * gt).sum() / (pred * pred).sum())
    # the least-squares scale minimises the squared error; MPJPE at s is the value
    torch.testing.assert_close(base, float(mpjpe(s * pred, gt)))


def test_accumulating_classes_equal_the_functional_mean():
    batches = [_pair(10 + k, batch=k + 1) for k in range(3)]
    for cls, fn in ((MPJPE, mpjpe), (PAMPJPE, pa_mpjpe), (NMPJPE, n_mpjpe)):
        metric = cls(root=0, joints=[0, 2, 4, 6, 8])
        for pred, gt in batches:
            metric.update(pred, gt)
        pred = torch.cat([b[0] for b in batches])
        gt = torch.cat([b[1] for b in batches])
        torch.testing.assert_close(
            metric.compute(), fn(pred, gt, root=0, joints=[0, 2, 4, 6, 8]).double()
        )
        metric.reset()
        with pytest.raises(ValueError, match="compute: expected at least one sample"):
            metric.compute()
    assert JointError("procrustes").alignment == "procrustes"
    with pytest.raises(ValueError, match="alignment"):
        JointError("rigid")


@pytest.mark.parametrize("fn", [mpjpe, pa_mpjpe, n_mpjpe])
def test_gradcheck(fn):
    pred, gt = _pair(4, batch=2, joints=6)
    pred.requires_grad_()
    assert torch.autograd.gradcheck(lambda p: fn(p, gt), (pred,))


def test_bad_input():
    with pytest.raises(ShapeError, match="target"):
        mpjpe(torch.zeros(2, 17, 3), torch.zeros(2, 14, 3))
    with pytest.raises(ShapeError, match="pred"):
        pa_mpjpe(torch.zeros(2, 17, 2), torch.zeros(2, 17, 2))
    with pytest.raises(ValueError, match="root"):
        mpjpe(torch.zeros(2, 17, 3), torch.zeros(2, 17, 3), root=20)
    with pytest.raises(ValueError, match="reduction"):
        mpjpe(torch.zeros(2, 17, 3), torch.zeros(2, 17, 3), reduction="sum")


def _centre_loop(points, root):
    """Centre every joint on the mean of the root joints, one sample at a time."""
    out = points.clone()
    for b in range(points.shape[0]):
        centre = sum(points[b, r] for r in root) / len(root)
        for j in range(points.shape[1]):
            out[b, j] = points[b, j] - centre
    return out


@pytest.mark.parametrize("root", [(2, 3), (0, 5, 7)])
def test_multi_joint_roots_centre_on_the_mean_of_all_of_them(root):
    from kornia_tpose.losses import joints3d_loss
    from kornia_tpose.metrics.mpjpe import center_on_root

    g = torch.Generator().manual_seed(4)
    pred = torch.randn(3, 14, 3, generator=g, dtype=torch.float64)
    target = torch.randn(3, 14, 3, generator=g, dtype=torch.float64)
    torch.testing.assert_close(center_on_root(pred, root), _centre_loop(pred, root))
    p, t = _centre_loop(pred, root), _centre_loop(target, root)
    expected = 1000 * (p - t).norm(dim=-1).mean()  # millimetres from metres
    torch.testing.assert_close(mpjpe(pred, target, root=root), expected)
    torch.testing.assert_close(joints3d_loss(pred, target, root=root), (p - t).abs().mean())
    # centring on the first root joint alone gives another value
    first = mpjpe(pred, target, root=root[0])
    assert abs(float(first) - float(expected)) > 1e-3
