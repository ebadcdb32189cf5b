"""TexturePoseLoss forwards every optional field to its term: each one changes the term
to the value a loop written here from the definition gives (not the term's function)."""

import pytest
import torch

from kornia_tpose.losses import LossInputs, TexturePoseLoss


def _joints3d_loop(pred, gt, labelled, confidence, root):
    """``sum c |X_pred - X_gt|`` over labelled samples, joints and coordinates, after centring
    each set on the mean of its root joints, divided by ``3 sum c`` (c = 1 when None)."""
    total, weight = 0.0, 0.0
    for b in range(pred.shape[0]):
        if labelled is not None and not bool(labelled[b]):
            continue
        p_root = [sum(float(pred[b, r, d]) for r in root) / len(root) for d in range(3)]
        g_root = [sum(float(gt[b, r, d]) for r in root) / len(root) for d in range(3)]
        for j in range(pred.shape[1]):
            c = 1.0 if confidence is None else float(confidence[b, j])
            for d in range(3):
                diff = (float(pred[b, j, d]) - p_root[d]) - (float(gt[b, j, d]) - g_root[d])
                total += c * abs(diff)
                weight += c
    return total / weight


@pytest.mark.parametrize("with_mask", [False, True])
@pytest.mark.parametrize("with_confidence", [False, True])
def test_joints3d_confidence_and_mask_reach_the_term(with_mask, with_confidence):
    g = torch.Generator().manual_seed(3)
    pred = torch.randn(4, 14, 3, generator=g, dtype=torch.float64)
    gt = torch.randn(4, 14, 3, generator=g, dtype=torch.float64)
    confidence = torch.rand(4, 14, generator=g, dtype=torch.float64)
    confidence[:, :4] = 0.0  # missing joints (the root 0 among them: still centred on)
    mask = torch.tensor([True, False, True, True])
    inputs = LossInputs(pred_joints3d=pred, gt_joints3d=gt,
                        joints3d_confidence=confidence if with_confidence else None,
                        joints3d_mask=mask if with_mask else None)
    term = float(TexturePoseLoss({"joints3d": 1.0})(inputs).terms["joints3d"])
    # the composite's default root: joint 0, the pelvis of the SMPL-24 order
    expected = _joints3d_loop(pred, gt, mask if with_mask else None,
                              confidence if with_confidence else None, root=(0,))
    assert term == pytest.approx(expected, rel=1e-10)
    if with_mask or with_confidence:  # the field makes a difference on these inputs
        plain = _joints3d_loop(pred, gt, None, None, root=(0,))
        assert abs(expected - plain) > 1e-3


def test_joints3d_spin_layout_confidence_reaches_the_term():
    """``(B, J, 4)`` ground truth: the last column is the confidence."""
    g = torch.Generator().manual_seed(4)
    pred = torch.randn(3, 14, 3, generator=g, dtype=torch.float64)
    gt = torch.randn(3, 14, 3, generator=g, dtype=torch.float64)
    confidence = (torch.rand(3, 14, generator=g, dtype=torch.float64) > 0.4).to(torch.float64)
    spin = torch.cat([gt, confidence[..., None]], -1)
    term = float(TexturePoseLoss({"joints3d": 1.0})(
        LossInputs(pred_joints3d=pred, gt_joints3d=spin)).terms["joints3d"])
    assert term == pytest.approx(_joints3d_loop(pred, gt, None, confidence, (0,)), rel=1e-10)
