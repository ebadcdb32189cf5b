"""Two-process validation through Lightning (gloo), run by ``test_ddp.py``.

``python tests/training/ddp_validation_run.py OUT`` validates an oracle regressor (it
answers, for each image, the parameters of :func:`scene`) with
``Trainer(strategy="ddp", accelerator="cpu", devices=2)`` on validation sets split
by hand between the two processes (:data:`SHARES`: the batches of each process), as a
``DistributedSampler`` over the validation set splits them, and writes the metrics
each process got from ``trainer.validate`` to ``OUT/val_rank<r>.json``:
``{share: {"val/mpjpe": ..., "val/pa_mpjpe": ...}}``.
"""

import json
import sys
from pathlib import Path

import pytorch_lightning as pl
import torch

from kornia_tpose.body.synthetic import synthetic_smpl
from kornia_tpose.geometry.rotations import axis_angle_to_rotmat, rot6d_to_rotmat, rotmat_to_rot6d
from kornia_tpose.losses.composite import LossWeights
from kornia_tpose.models.regressor import RegressorOutput
from kornia_tpose.training.data.dataset import PoseSample, collate_samples
from kornia_tpose.training.lightning.module import TexturePoseConfig, TexturePoseModule

COUNT = 6
WITHOUT_JOINTS = (3, 4)  # samples that carry no 3D joints
#: per share, the batches (sample indices) of process 0 and of process 1: as many
#: batches on each; "empty": process 1's share has no 3D joints at all; "uneven": 3
#: samples scored on process 0, 1 on process 1
SHARES = {"empty": ([[0, 1], [2]], [[3], [4]]),
          "uneven": ([[0, 1], [2]], [[5], [3]])}


def scene(body):
    """The samples, and the oracle's ``(rot6d, betas)``: sample ``i``'s estimate.

    Sample ``i``'s image holds ``i / 100`` in its first pixel; its 3D joints (but for
    :data:`WITHOUT_JOINTS`) are the body's for another pose and shape, in a camera frame.
    """
    g = torch.Generator().manual_seed(21)
    truth = axis_angle_to_rotmat(0.3 * torch.randn(COUNT, 24, 3, generator=g))
    guess = axis_angle_to_rotmat(0.3 * torch.randn(COUNT, 24, 3, generator=g))
    betas = 0.5 * torch.randn(COUNT, 10, generator=g)
    with torch.no_grad():
        gt = body(pose=truth, betas=betas, pose_type="rotmat").joints
    gt = gt + torch.tensor([0.2, -0.1, 3.0])
    samples = []
    for i in range(COUNT):
        image = torch.zeros(3, 8, 8)
        image[0, 0, 0] = i / 100
        samples.append(PoseSample(image, group=i,
                                  joints3d=None if i in WITHOUT_JOINTS else gt[i]))
    return samples, rotmat_to_rot6d(guess), betas


class _IndexedOracle(torch.nn.Module):
    """Answers the parameters of the sample whose index the image's first pixel holds."""

    def __init__(self, rot6d, betas):
        super().__init__()
        self.rot6d, self.betas = rot6d, betas
        self.dummy = torch.nn.Parameter(torch.zeros(()))

    def forward(self, images):
        index = (images[:, 0, 0, 0] * 100).round().long()
        rot6d = self.rot6d[index] + 0 * self.dummy
        camera = torch.tensor([[1.0, 0.0, 0.0]]).expand(len(index), 3)
        return RegressorOutput(rot6d=rot6d, rotmats=rot6d_to_rotmat(rot6d),
                               betas=self.betas[index], camera=camera, iterations=[])


class _Shares(pl.LightningDataModule):
    def __init__(self, samples, share):
        super().__init__()
        self.samples, self.share = samples, share

    def val_dataloader(self):
        batches = SHARES[self.share][self.trainer.global_rank]
        return torch.utils.data.DataLoader(self.samples, batch_sampler=batches,
                                           collate_fn=collate_samples)


def main(out: Path) -> None:
    torch.set_num_threads(1)
    body = synthetic_smpl()
    samples, rot6d, betas = scene(body)
    module = TexturePoseModule(_IndexedOracle(rot6d, betas), body,
                               config=TexturePoseConfig(weights=LossWeights(keypoints=1.0)))
    trainer = pl.Trainer(strategy="ddp", accelerator="cpu", devices=2, logger=False,
                         enable_progress_bar=False, enable_model_summary=False,
                         use_distributed_sampler=False, default_root_dir=str(out))
    report = {share: trainer.validate(module, datamodule=_Shares(samples, share),
                                      verbose=False)[0] for share in SHARES}
    (out / f"val_rank{trainer.global_rank}.json").write_text(json.dumps(report))


if __name__ == "__main__":
    main(Path(sys.argv[1]))
