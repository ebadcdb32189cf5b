"""Two-process data-parallel training through Lightning, run by ``test_ddp.py``.

``python tests/training/ddp_run.py OUT`` trains a keypoint regressor with the
adversarial prior (a discriminator with its own optimiser, trained on each process's
own real-pose draws) for two epochs with ``Trainer(strategy="ddp", accelerator="cpu",
devices=2)`` (Lightning starts the second process by running this script again),
saving checkpoints, and writes, per rank, the samples each training batch held and
the regressor's and the discriminator's final weights to ``OUT/rank<r>.json``. Then
both processes resume a fresh model from the checkpoint taken in the middle of the
second epoch (:data:`RESUME_FROM`) and write the same to ``OUT/resumed_rank<r>.json``.
"""

import json
import sys
from pathlib import Path

import pytorch_lightning as pl
import torch

from kornia_tpose.body.synthetic import synthetic_smpl
from kornia_tpose.losses.composite import LossWeights
from kornia_tpose.models import KeypointRegressor, PoseShapeDiscriminator
from kornia_tpose.training.data.dataset import PoseSample, SampleListDataset, collate_samples
from kornia_tpose.training.data.loader import ResumableDataLoader
from kornia_tpose.training.data.sampler import GroupBatchSampler
from kornia_tpose.training.lightning.module import TexturePoseConfig, TexturePoseModule
from kornia_tpose.training.prior.real_poses import RealPoseSampler
from kornia_tpose.training.synthetic.motion import random_poses

GROUPS, VIEWS, EPOCHS = 7, 3, 2  # 7 groups: one is left over each epoch on 2 ranks
# two optimiser steps per batch (the regressor's and the discriminator's): Lightning's
# step 8 is after 4 batches, i.e. 3 batches per epoch and rank, the first batch of the
# second epoch
CHECKPOINT_EVERY, RESUME_BATCHES = 2, 4  # batches
RESUME_FROM = f"step={2 * RESUME_BATCHES}.ckpt"


class _Record(pl.Callback):
    def __init__(self, out: Path, name: str) -> None:
        self.out, self.name, self.seen = out, name, []

    def on_train_batch_start(self, trainer, module, batch, batch_idx):
        if not self.seen:  # the module's random stream as the first step finds it
            self.stream = torch.rand(4, generator=module._generator.clone_state()).tolist()

    def on_train_batch_end(self, trainer, module, outputs, batch, batch_idx):
        self.seen.append({"epoch": trainer.current_epoch, "group": batch.group.tolist(),
                          "frame": batch.frame.tolist()})

    def on_train_end(self, trainer, module):
        weights = torch.cat([p.detach().flatten() for p in module.regressor.parameters()])
        disc = torch.cat([p.detach().flatten() for p in module.discriminator.parameters()])
        report = {"rank": trainer.global_rank, "world_size": trainer.world_size,
                  "batches": self.seen, "weights": weights.tolist(),
                  "discriminator": disc.tolist(), "stream": self.stream}
        (self.out / f"{self.name}{trainer.global_rank}.json").write_text(json.dumps(report))


def _fit(out: Path, name: str, ckpt_path: Path | None = None) -> None:
    torch.set_num_threads(1)
    generator = torch.Generator().manual_seed(0)
    samples = [PoseSample(torch.rand(3, 8, 8, generator=generator), group=g, frame=f,
                          keypoints=torch.rand(24, 2, generator=generator) * 2 - 1,
                          keypoint_confidence=torch.ones(24))
               for f in range(VIEWS) for g in range(GROUPS)]
    train = SampleListDataset(samples)
    # no num_replicas / rank: the sampler reads them from the process group Lightning
    # creates after this script has built it
    sampler = GroupBatchSampler(train.groups, train.frames, frames_per_group=None,
                                groups_per_batch=1, seed=3)
    loader = ResumableDataLoader(train, sampler, collate_fn=collate_samples)
    pl.seed_everything(0 if ckpt_path is None else 1, verbose=False)
    module = TexturePoseModule(
        KeypointRegressor(24, embed_dim=16, hidden=32), synthetic_smpl(),
        discriminator=PoseShapeDiscriminator(pose_hidden=16),
        real_poses=RealPoseSampler(random_poses(64, torch.Generator().manual_seed(5))),
        config=TexturePoseConfig(
            weights=LossWeights(keypoints=1.0, adversarial=0.1), lr=1e-2,
            discriminator_lr=1e-2, regressor_inputs=("keypoints", "keypoint_confidence")))
    trainer = pl.Trainer(
        strategy="ddp", accelerator="cpu", devices=2, max_epochs=EPOCHS,
        use_distributed_sampler=False,
        enable_progress_bar=False, enable_model_summary=False, num_sanity_val_steps=0,
        default_root_dir=str(out), callbacks=[_Record(out, name)],
        logger=False, enable_checkpointing=ckpt_path is None)
    if ckpt_path is None:
        trainer.callbacks.append(pl.callbacks.ModelCheckpoint(
            dirpath=out / "ckpt", every_n_train_steps=module.trainer_steps(CHECKPOINT_EVERY),
            save_top_k=-1, filename="{step}"))
    trainer.fit(module, loader, ckpt_path=ckpt_path)


def main(out: Path) -> None:
    _fit(out, "rank")
    _fit(out, "resumed_rank", out / "ckpt" / RESUME_FROM)


if __name__ == "__main__":
    main(Path(sys.argv[1]))
