"""Validation MPJPE / PA-MPJPE of TexturePoseModule: each sample on its own joints.

SPIN-style ``(J, 4)`` ground truth carries a confidence per joint; a joint with
confidence 0 is missing in that sample only. The scores must be the mean over the
samples of each one's error on its own joints, whatever the validation batch size,
checked against a NumPy loop written here (root centring, Umeyama alignment).
"""

import numpy as np
import pytest
import torch

pl = pytest.importorskip("pytorch_lightning")

from kornia_tpose.geometry.rotations import (  # noqa: E402
    axis_angle_to_rotmat,
    rot6d_to_rotmat,
    rotmat_to_rot6d,
)
from kornia_tpose.losses.composite import LossWeights  # noqa: E402
from kornia_tpose.models.regressor import RegressorOutput  # noqa: E402
from kornia_tpose.training.data.dataset import (  # noqa: E402
    PoseSample,
    SampleListDataset,
    collate_samples,
)
from kornia_tpose.training.lightning.module import (  # noqa: E402
    TexturePoseConfig,
    TexturePoseModule,
)
from tests.metrics.test_metric_arguments import _umeyama_np as _umeyama  # noqa: E402

COUNT = 7


class _IndexedOracle(torch.nn.Module):
    """Answers the parameters of the sample whose index the image's first pixel holds."""

    def __init__(self, rot6d, betas, camera):
        super().__init__()
        self.rot6d, self.betas, self.camera = rot6d, betas, camera
        self.dummy = torch.nn.Parameter(torch.zeros(()))

    def forward(self, images):
        index = (images[:, 0, 0, 0] * 100).round().long()
        rot6d = self.rot6d[index] + 0 * self.dummy
        return RegressorOutput(rot6d=rot6d, rotmats=rot6d_to_rotmat(rot6d),
                               betas=self.betas[index], camera=self.camera[index],
                               iterations=[])


def _scene(body):
    g = torch.Generator().manual_seed(11)
    truth = axis_angle_to_rotmat(0.3 * torch.randn(COUNT, 24, 3, generator=g))
    guess = axis_angle_to_rotmat(0.3 * torch.randn(COUNT, 24, 3, generator=g))
    betas = 0.5 * torch.randn(COUNT, 10, generator=g)
    gt = body(pose=rotmat_to_rot6d(truth), betas=betas, pose_type="rot6d").joints
    gt = gt + torch.tensor([0.2, -0.1, 3.0])  # the camera frame: the root centring matters
    confidence = torch.ones(COUNT, 24)
    confidence[2, 5] = 0.0  # each of these samples lacks its own joints
    confidence[4, [7, 10, 20]] = 0.0
    confidence[6, 1:12] = 0.0
    confidence[5] = 0.0  # no joint at all: not scored
    gt[confidence == 0] = 50.0  # whatever stands there must not count
    samples = []
    for i in range(COUNT):
        image = torch.zeros(3, 8, 8)
        image[0, 0, 0] = i / 100
        samples.append(PoseSample(image, group=i,
                                  joints3d=torch.cat([gt[i], confidence[i, :, None]], -1)))
    camera = torch.tensor([[1.0, 0.0, 0.0]]).expand(COUNT, 3)
    module = TexturePoseModule(
        _IndexedOracle(rotmat_to_rot6d(guess), betas, camera), body,
        config=TexturePoseConfig(weights=LossWeights(keypoints=1.0), joints_root=0))
    pred = body(pose=rotmat_to_rot6d(guess), betas=betas, pose_type="rot6d").joints
    return module, samples, pred.detach().double().numpy(), gt.double().numpy(), \
        confidence.numpy() > 0


def _reference(pred, gt, valid):
    errors, aligned = [], []
    for p, g, v in zip(pred, gt, valid, strict=True):
        if not v.any():
            continue
        pc, gc = p - p[0], g - g[0]
        errors.append(1000 * np.linalg.norm(pc[v] - gc[v], axis=-1).mean())
        aligned.append(1000 * np.linalg.norm(_umeyama(p[v], g[v]) - g[v], axis=-1).mean())
    return float(np.mean(errors)), float(np.mean(aligned))


def test_validation_scores_each_sample_on_its_own_joints_whatever_the_batch_size(
        synthetic_body_and_layout):
    body, _ = synthetic_body_and_layout
    module, samples, pred, gt, valid = _scene(body)
    want_mpjpe, want_pa = _reference(pred, gt, valid)
    # the joints every sample has would give another (wrong) number: the test can tell
    common = valid[valid.any(1)].all(0)
    assert abs(_reference(pred, gt, valid & common)[0] - want_mpjpe) > 1.0
    trainer = pl.Trainer(accelerator="cpu", logger=False, enable_progress_bar=False,
                         enable_model_summary=False)
    for batch_size in (1, 2, 3, COUNT):
        loader = torch.utils.data.DataLoader(SampleListDataset(samples), batch_size=batch_size,
                                             collate_fn=collate_samples)
        got = trainer.validate(module, loader, verbose=False)[0]
        assert got["val/mpjpe"] == pytest.approx(want_mpjpe, rel=1e-5), batch_size
        assert got["val/pa_mpjpe"] == pytest.approx(want_pa, rel=1e-4), batch_size


def test_validation_refuses_a_sample_without_its_root_joint(synthetic_body_and_layout):
    body, _ = synthetic_body_and_layout
    module, samples, *_ = _scene(body)
    samples[3].joints3d[0, 3] = 0.0  # the pelvis, which MPJPE centres on, is missing
    batch = collate_samples(samples)
    module.log = lambda *args, **kwargs: None
    with pytest.raises(ValueError, match=r"^batch\.joints3d: samples \[3\] .*confidence 0 at "
                                         r"the root joint\(s\) 0 \(config\.joints_root\)"):
        module.validation_step(batch, 0)


def test_validation_logs_the_mean_over_all_samples_with_joints(synthetic_body_and_layout):
    # (J, 3) joints, some samples without any: the logged scores are the NumPy means
    # over the samples that have them, whatever the batches; each validation run
    # starts afresh; a run without 3D joints logs nothing
    body, _ = synthetic_body_and_layout
    module, samples, pred, gt, _ = _scene(body)
    plain = [PoseSample(s.image, group=s.group,
                        joints3d=None if i in (1, 4) else s.joints3d[:, :3].clone())
             for i, s in enumerate(samples)]
    gt = np.stack([s.joints3d[:, :3].double().numpy() for s in samples])
    everyone = np.ones(gt.shape[:2], bool)
    trainer = pl.Trainer(accelerator="cpu", logger=False, enable_progress_bar=False,
                         enable_model_summary=False)
    for chosen, batch_size in (([0, 1, 2, 3, 4, 5, 6], 3), ([0, 1, 2, 3, 4, 5, 6], 2),
                               ([3, 4, 5], 1), ([1, 2, 3, 4, 6], 4)):
        scored = [i for i in chosen if i not in (1, 4)]
        want_mpjpe, want_pa = _reference(pred[scored], gt[scored], everyone[scored])
        loader = torch.utils.data.DataLoader([plain[i] for i in chosen],
                                             batch_size=batch_size, collate_fn=collate_samples)
        got = trainer.validate(module, loader, verbose=False)[0]
        assert got["val/mpjpe"] == pytest.approx(want_mpjpe, rel=1e-5), chosen
        assert got["val/pa_mpjpe"] == pytest.approx(want_pa, rel=1e-4), chosen
    loader = torch.utils.data.DataLoader([plain[1], plain[4]], batch_size=1,
                                         collate_fn=collate_samples)
    assert trainer.validate(module, loader, verbose=False) == [{}]
