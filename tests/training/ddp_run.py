"""Two-process data-parallel training through Lightning, run by ``test_ddp.py``.

``python tests/training/ddp_run.py OUT`` trains a keypoint regressor for two epochs
with ``Trainer(strategy="ddp", accelerator="cpu", devices=2)`` (Lightning starts the
second process by running this script again), saving checkpoints, and writes, per
rank, the samples each training batch held and the regressor's final weights to
``OUT/rank<r>.json``. Then both processes resume a fresh model from the checkpoint
taken in the middle of the second epoch and write the same to
``OUT/resumed_rank<r>.json``.
"""

import json
import sys
from pathlib import Path

import pytorch_lightning as pl
import torch

from kornia_tpose.body.synthetic import synthetic_smpl
from kornia_tpose.losses.composite import LossWeights
from kornia_tpose.models import KeypointRegressor
from kornia_tpose.training.data.dataset import PoseSample, SampleListDataset, collate_samples
from kornia_tpose.training.data.loader import ResumableDataLoader
from kornia_tpose.training.data.sampler import GroupBatchSampler
from kornia_tpose.training.lightning.module import TexturePoseConfig, TexturePoseModule

GROUPS, VIEWS, EPOCHS = 7, 3, 2  # 7 groups: one is left over each epoch on 2 ranks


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
        report = {"rank": trainer.global_rank, "world_size": trainer.world_size,
                  "batches": self.seen, "weights": weights.tolist(),
                  "stream": self.stream}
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
        config=TexturePoseConfig(
            weights=LossWeights(keypoints=1.0), lr=1e-2,
            regressor_inputs=("keypoints", "keypoint_confidence")))
    trainer = pl.Trainer(
        strategy="ddp", accelerator="cpu", devices=2, max_epochs=EPOCHS,
        use_distributed_sampler=False,
        enable_progress_bar=False, enable_model_summary=False, num_sanity_val_steps=0,
        default_root_dir=str(out), callbacks=[_Record(out, name)],
        logger=False, enable_checkpointing=ckpt_path is None)
    if ckpt_path is None:
        trainer.callbacks.append(pl.callbacks.ModelCheckpoint(
            dirpath=out / "ckpt", every_n_train_steps=2, save_top_k=-1, filename="{step}"))
    trainer.fit(module, loader, ckpt_path=ckpt_path)


def main(out: Path) -> None:
    _fit(out, "rank")
    # 3 batches per epoch and rank: step 4 is the first batch of the second epoch
    _fit(out, "resumed_rank", out / "ckpt" / "step=4.ckpt")


if __name__ == "__main__":
    main(Path(sys.argv[1]))
