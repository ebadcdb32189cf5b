import pytest
import torch

from kornia_tpose.body.joints import (
    H36M17_JOINT_NAMES,
    H36M17_ROOT,
    LSP14_JOINT_NAMES,
    LSP14_ROOT,
    SMPL_JOINT_NAMES,
    SMPL_ROOT,
)
from kornia_tpose.core.check import ShapeError, ValueCheckError, value_checks
from kornia_tpose.geometry import axis_angle_to_rotmat
from kornia_tpose.losses import (
    Joints3dLoss,
    SMPLParameterLoss,
    VertexLoss,
    apply_penalty,
    joints3d_loss,
    smpl_parameter_loss,
    vertex_loss,
)
from kornia_tpose.training.lightning.module import TexturePoseConfig


def _rand(*shape, seed=0, dtype=torch.float64):
    return torch.randn(*shape, generator=torch.Generator().manual_seed(seed), dtype=dtype)


def _rotations(*shape, seed=0):
    """Random rotation labels ``(*shape, 3, 3)`` (targets must be rotations)."""
    return axis_angle_to_rotmat(_rand(*shape, 3, seed=seed))


@pytest.mark.parametrize("penalty", ["l1", "l2", "charbonnier"])
def test_smpl_parameter_loss_matches_loop_over_labelled(penalty, dtype, device):
    pr, gr = _rand(4, 24, 3, 3, seed=1), _rotations(4, 24, seed=2)
    pb, gb = _rand(4, 10, seed=3), _rand(4, 10, seed=4)
    mask = torch.tensor([True, False, True, False])
    gr[1] = float("nan")  # unlabelled samples may hold anything
    gb[3] = float("inf")
    args = [x.to(dtype=dtype, device=device) for x in (pr, gr, pb, gb)]
    loss = smpl_parameter_loss(*args, mask.to(device), betas_weight=0.5, penalty=penalty, eps=0.1)
    pose = torch.stack([apply_penalty(pr[b] - gr[b], penalty, 0.1).mean() for b in (0, 2)])
    betas = torch.stack([apply_penalty(pb[b] - gb[b], penalty, 0.1).mean() for b in (0, 2)])
    expected = pose.mean() + 0.5 * betas.mean()
    torch.testing.assert_close(loss.cpu().double(), expected, rtol=1e-5, atol=1e-6)


def test_unlabelled_targets_never_reach_value_or_gradient():
    pred = _rand(3, 6, 3, seed=5).requires_grad_()
    gt = _rand(3, 6, 3, seed=6)
    gt[1] = float("nan")
    mask = torch.tensor([1, 0, 1])
    loss = vertex_loss(pred, gt, mask)
    loss.backward()
    assert torch.isfinite(loss) and bool(torch.isfinite(pred.grad).all())
    assert bool((pred.grad[1] == 0).all())
    torch.testing.assert_close(loss, (pred[[0, 2]] - gt[[0, 2]]).abs().mean())


@pytest.mark.parametrize("fn", ["smpl", "joints3d", "vertices"])
def test_no_labelled_sample_is_zero_with_zero_gradient(fn):
    pred = _rand(2, 24, 3, 3, seed=7).requires_grad_()
    mask = torch.tensor([False, False])
    if fn == "smpl":
        betas = _rand(2, 10, seed=8).requires_grad_()
        loss = smpl_parameter_loss(pred, pred.detach() + 1, betas, betas.detach() + 1, mask)
    elif fn == "joints3d":
        loss = joints3d_loss(pred[:, :, 0], pred[:, :, 0].detach() + 1, mask)
    else:
        loss = vertex_loss(pred[:, :, 0], pred[:, :, 0].detach() + 1, mask)
    loss.backward()
    assert float(loss.detach()) == 0.0 and bool((pred.grad == 0).all())


def test_convention_joints3d_pelvis_alignment():
    gt = _rand(2, 14, 3, seed=9)
    shifted = gt + torch.tensor([0.3, -0.2, 5.0], dtype=torch.float64)
    assert float(joints3d_loss(shifted, gt)) < 1e-12
    assert float(joints3d_loss(shifted, gt, root=(2, 3))) < 1e-12
    assert float(joints3d_loss(shifted, gt, root=None)) > 0.1
    # LSP-14 joints, aligned on the mid-hip (2, 3): moving one hip moves the pelvis by
    # half of it
    moved = gt.clone()
    moved[:, 2, 0] += 0.2
    expected = (13 * 0.1 + 0.1) / (14 * 3)  # x of 13 joints off by 0.1, hip 2 by +0.1
    torch.testing.assert_close(float(joints3d_loss(moved, gt, root=LSP14_ROOT)), expected)


def test_convention_joints3d_default_root_is_the_smpl24_pelvis():
    """The default root is joint 0, the pelvis of SMPL-24 (the body's joints, which the
    training passes), as the training's validation MPJPE (``joints_root=0``)."""
    gt = _rand(2, 24, 3, seed=4)
    moved = gt.clone()
    moved[:, 0, 0] += 0.2  # the pelvis: every other joint is 0.2 off in x after centring
    expected = 23 * 0.2 / (24 * 3)
    torch.testing.assert_close(float(joints3d_loss(moved, gt)), expected)
    torch.testing.assert_close(float(Joints3dLoss()(moved, gt)), expected)
    assert SMPL_JOINT_NAMES[SMPL_ROOT] == "pelvis" and H36M17_JOINT_NAMES[H36M17_ROOT] == "pelvis"
    assert [LSP14_JOINT_NAMES[i] for i in LSP14_ROOT] == ["right_hip", "left_hip"]
    assert TexturePoseConfig().joints_root == SMPL_ROOT


def test_joints3d_confidence_and_spin_layout():
    pred, gt = _rand(3, 5, 3, seed=10), _rand(3, 5, 3, seed=11)
    conf = torch.rand(3, 5, dtype=torch.float64)
    mask = torch.tensor([True, True, False])
    loss = joints3d_loss(pred, gt, mask, conf, root=None, penalty="l2")
    num = sum(float(conf[b, j]) * float(((pred[b, j] - gt[b, j]) ** 2).sum())
              for b in (0, 1) for j in range(5))
    den = 3 * sum(float(conf[b, j]) for b in (0, 1) for j in range(5))
    torch.testing.assert_close(float(loss), num / den)
    stacked = torch.cat([gt, conf[..., None]], dim=-1)
    torch.testing.assert_close(joints3d_loss(pred, stacked, mask, root=None, penalty="l2"), loss)
    with pytest.raises(ValueError, match="confidence"):
        joints3d_loss(pred, stacked, mask, conf)


def test_gradcheck():
    pr = _rand(3, 4, 3, 3, seed=12).requires_grad_()
    pb = _rand(3, 5, seed=13).requires_grad_()
    gr, gb = _rotations(3, 4, seed=14), _rand(3, 5, seed=15)
    mask = torch.tensor([True, False, True])
    assert torch.autograd.gradcheck(
        lambda r, b: smpl_parameter_loss(r, gr, b, gb, mask, penalty="charbonnier", eps=0.1),
        (pr, pb),
    )
    pj = _rand(3, 6, 3, seed=16).requires_grad_()
    gj = _rand(3, 6, 3, seed=17)
    conf = torch.rand(3, 6, dtype=torch.float64)
    assert torch.autograd.gradcheck(lambda j: joints3d_loss(j, gj, mask, conf), (pj,))
    assert torch.autograd.gradcheck(lambda v: vertex_loss(v, gj, mask, penalty="l2"), (pj,))


def test_modules_forward_options():
    pj, gj = _rand(2, 6, 3, seed=18), _rand(2, 6, 3, seed=19)
    torch.testing.assert_close(Joints3dLoss(root=0, penalty="l2")(pj, gj),
                               joints3d_loss(pj, gj, root=0, penalty="l2"))
    torch.testing.assert_close(VertexLoss(penalty="l2")(pj, gj), vertex_loss(pj, gj, penalty="l2"))
    pr, gr = _rand(2, 3, 3, 3, seed=20), _rotations(2, 3, seed=21)
    pb, gb = _rand(2, 4, seed=22), _rand(2, 4, seed=23)
    torch.testing.assert_close(SMPLParameterLoss(betas_weight=0.1)(pr, gr, pb, gb),
                               smpl_parameter_loss(pr, gr, pb, gb, betas_weight=0.1))


def test_bad_input():
    pj = torch.randn(2, 6, 3)
    with pytest.raises(ShapeError, match="gt_joints"):
        joints3d_loss(pj, torch.randn(2, 5, 3))
    with pytest.raises(ShapeError, match="mask"):
        joints3d_loss(pj, pj, torch.ones(3, dtype=torch.bool))
    with pytest.raises(ShapeError, match="confidence"):
        joints3d_loss(pj, pj, None, torch.ones(2, 5))
    with pytest.raises(ValueError, match="root"):
        joints3d_loss(pj, pj, root=(2, 30))
    with pytest.raises(ShapeError, match="gt_betas"):
        smpl_parameter_loss(torch.randn(2, 3, 3, 3), _rotations(2, 3).float(),
                            torch.randn(2, 10), torch.randn(2, 9))
    with pytest.raises(ShapeError, match="gt_vertices"):
        vertex_loss(pj, torch.randn(2, 7, 3))


@pytest.mark.parametrize("sample", [1, 2])
def test_labelled_values_must_be_finite_and_unlabelled_ones_are_never_read(sample):
    # the reproducer: a NaN label of a labelled sample gave a NaN loss, without an error
    rot, betas = _rotations(3, 4, seed=30), _rand(3, 5, seed=31)
    verts = _rand(3, 6, 3, seed=32)
    mask = torch.tensor([True, False, True])  # sample 1 is unlabelled
    bad_rot, bad_betas, bad_verts = rot.clone(), betas.clone(), verts.clone()
    bad_rot[sample, 1, 0, 0] = float("nan")
    bad_betas[sample, 3] = float("inf")
    bad_verts[sample, 5, 2] = float("nan")
    calls = {
        "gt_rotmats": lambda: smpl_parameter_loss(rot, bad_rot, betas, betas, mask),
        "pred_rotmats": lambda: smpl_parameter_loss(bad_rot, rot, betas, betas, mask),
        "gt_betas": lambda: smpl_parameter_loss(rot, rot, betas, bad_betas, mask),
        "pred_betas": lambda: smpl_parameter_loss(rot, rot, bad_betas, betas, mask),
        "gt_vertices": lambda: vertex_loss(verts, bad_verts, mask),
        "pred_vertices": lambda: vertex_loss(bad_verts, verts, mask),
    }
    for name, call in calls.items():
        if sample == 1:
            assert torch.isfinite(call())
        else:
            with pytest.raises(ValueCheckError, match=rf"^{name}: expected finite values on "
                               r"the labelled samples \(mask\), got 1 NaN or infinite"):
                call()
    with value_checks(False):  # switched off: the silent NaN comes back
        bad = verts.clone()
        bad[0, 0, 0] = float("nan")
        assert torch.isnan(vertex_loss(verts, bad, mask))


@pytest.mark.parametrize("matrix", [torch.zeros(3, 3), 2 * torch.eye(3),
                                    torch.diag(torch.tensor([1.0, 1.0, -1.0]))])
def test_ground_truth_rotations_of_labelled_samples_must_be_rotations(matrix):
    # a zero matrix (a missing label stored as zeros) was a target like any other
    rot, betas = _rotations(3, 4, seed=33), _rand(3, 5, seed=34)
    labels = rot.clone()
    labels[2, 3] = matrix.double()
    with pytest.raises(ValueCheckError, match=r"^gt_rotmats: expected rotation matrices .* "
                       r"\(matrix at index \(2, 3\)\)"):
        smpl_parameter_loss(rot, labels, betas, betas)
    mask = torch.tensor([True, True, False])  # the same label, unlabelled: never read
    assert float(smpl_parameter_loss(rot, labels, betas, betas, mask)) == 0.0


@pytest.mark.parametrize("mask, shown", [
    (torch.tensor([1.0, 0.5, 0.0]), "0.5"), (torch.tensor([2, 0, 1]), "2"),
    (torch.tensor([1.0, float("nan"), 0.0]), "nan"), (torch.tensor([-1, 0, 1]), "-1"),
])
def test_masks_are_bool_or_zero_one(mask, shown):
    # a mask of 0.5 or 2 (a weight?) was silently read as "labelled"
    rot, betas = _rotations(3, 4, seed=35), _rand(3, 5, seed=36)
    verts, joints = _rand(3, 6, 3, seed=37), _rand(3, 6, 3, seed=38)
    for call in (lambda: smpl_parameter_loss(rot, rot, betas, betas, mask),
                 lambda: vertex_loss(verts, verts, mask),
                 lambda: joints3d_loss(joints, joints, mask)):
        with pytest.raises(ValueCheckError, match=rf"^mask: expected bool or 0/1 values "
                           rf"\(labelled or not\), got 1 other value\(s\) \(the first, {shown},"):
            call()
    with pytest.raises(TypeError, match=r"^mask: expected a bool"):
        vertex_loss(verts, verts, torch.ones(3, dtype=torch.complex64))
    # 0/1 floats and ints are masks
    expected = vertex_loss(verts, verts + 1, torch.tensor([True, False, True]))
    for same in (torch.tensor([1.0, 0.0, 1.0]), torch.tensor([1, 0, 1])):
        torch.testing.assert_close(vertex_loss(verts, verts + 1, same), expected)


def test_every_tensor_is_checked_for_the_device_of_the_prediction():
    # the reproducer: gt_betas (and joints3d_loss's confidence) on another device crashed
    # inside torch ("Tensor on device meta is not on the expected device cpu!"), and a
    # mask on another device named the prediction ("prediction: expected ... meta")
    rot, betas = _rotations(2, 3, seed=40), _rand(2, 4, seed=41)
    joints, verts = _rand(2, 5, 3, seed=42), _rand(2, 6, 3, seed=43)
    meta = torch.ones(2, dtype=torch.bool, device="meta")
    calls = {
        ("gt_betas", "pred_rotmats"): lambda: smpl_parameter_loss(rot, rot, betas,
                                                                  betas.to("meta")),
        ("mask", "pred_rotmats"): lambda: smpl_parameter_loss(rot, rot, betas, betas, meta),
        ("confidence", "pred_joints"): lambda: joints3d_loss(
            joints, joints, None, torch.ones(2, 5, dtype=joints.dtype, device="meta")),
        ("mask", "pred_joints"): lambda: joints3d_loss(joints, joints, meta),
        ("mask", "pred_vertices"): lambda: vertex_loss(verts, verts, meta),
        ("gt_vertices", "pred_vertices"): lambda: vertex_loss(verts, verts.to("meta")),
    }
    for (name, reference), call in calls.items():
        with pytest.raises(ValueError, match=rf"^{name}: expected a tensor on cpu \(the device "
                           rf"of {reference}\), got one on meta$"):
            call()
    # the modules pass them on alike
    with pytest.raises(ValueError, match=r"^gt_betas: expected a tensor on cpu"):
        SMPLParameterLoss()(rot, rot, betas, betas.to("meta"))
    with pytest.raises(ValueError, match=r"^confidence: expected a tensor on cpu"):
        Joints3dLoss()(joints, joints, None, torch.ones(2, 5, dtype=joints.dtype,
                                                         device="meta"))
