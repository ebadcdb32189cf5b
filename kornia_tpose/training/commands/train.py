"""``kornia-tpose train``: train a regressor with the TexturePose losses (Lightning).

Data, one of:

* the synthetic benchmark (default): its training subjects, validated on its
  held-out ones (``--views N --grouping instant`` for calibrated multi-view groups);
* ``--data FOLDER``: a data folder (:mod:`~kornia_tpose.training.data.folder`), with
  ``--val-data FOLDER`` (another data folder, with 3D joints) for validation;
* ``--npz FILE --image-root DIR``: SPIN's preprocessed annotations
  (:mod:`~kornia_tpose.training.data.spin_data`), with ``--val-npz`` for validation.

Without ``--val-data`` / ``--val-npz`` a data folder or an npz trains without
validation (the training samples are never scored as if they were a validation set);
``results.json`` then has an empty ``validation`` and says so in
``validation_source``.

The model is :class:`~kornia_tpose.training.lightning.module.TexturePoseModule` around a
:class:`~kornia_tpose.models.KeypointRegressor` (``--regressor keypoints``, the
default) or an image :class:`~kornia_tpose.models.PoseRegressor`
(``--regressor image``), with the loss weights of the options. Lightning's
``Trainer`` runs it with its progress bar, a CSV log (``OUT/lightning_logs``) and
checkpoints (``OUT/checkpoints``: every ``--checkpoint-every`` regressor updates, and
``last.ckpt``, which at the end holds the final weights, those whose validation
``results.json`` reports, whether or not ``--steps`` is a multiple of
``--checkpoint-every``); ``--resume CKPT`` goes on from one (optimisers, step count,
random state and position in the epoch), ``last.ckpt`` included: a resumed run ends
with the weights an uninterrupted one would have. ``OUT/results.json`` gets the
configuration (data source, body, regressor, loss weights, ``lr``, ``steps``,
``seed``, ``groups_per_batch``, ``image_size``, ``checkpoint_every``, ...), the last
training terms, the validation MPJPE / PA-MPJPE and where they come from
(``validation_source``), and the path of ``last.ckpt``.

To predict with the trained regressor, rebuild its architecture with
:func:`~kornia_tpose.training.lightning.protocol.make_regressor` (the ``--regressor``
kind) and load it with
:meth:`~kornia_tpose.training.lightning.module.TexturePoseModule.load_for_inference`
(see :doc:`/training`).
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import time
from pathlib import Path

import pytorch_lightning as pl
import torch

from kornia_tpose.losses.composite import LossWeights
from kornia_tpose.models import (
    PoseShapeDiscriminator,
)
from kornia_tpose.texture.atlas import UVAtlas
from kornia_tpose.texture.mapper import TextureMapper
from kornia_tpose.training.commands.demo import load_body
from kornia_tpose.training.commands.fit import parse_device
from kornia_tpose.training.data.dataset import PoseSample, SampleListDataset, collate_samples
from kornia_tpose.training.data.loader import ResumableDataLoader
from kornia_tpose.training.data.sampler import GroupBatchSampler
from kornia_tpose.training.lightning.module import TexturePoseConfig, TexturePoseModule
from kornia_tpose.training.lightning.protocol import make_regressor
from kornia_tpose.training.synthetic.motion import real_pose_pool

__all__ = ["run_train"]


def _synthetic(args, body, layout):
    from kornia_tpose.training.synthetic.benchmark import SyntheticConfig, make_synthetic_benchmark

    if args.grouping == "instant" and args.views < 2:
        raise ValueError("--grouping instant: needs --views >= 2")
    config = SyntheticConfig(train_subjects=args.subjects, test_subjects=4,
                             clips_per_subject=4, frames_per_clip=5, views=args.views,
                             image_size=args.image_size, texture_resolution=128,
                             seed=args.seed)
    data = make_synthetic_benchmark(config, body, layout)
    labels = "3d" if args.joints3d_weight > 0 or args.smpl_weight > 0 else "keypoints"
    train = data.samples(data.indices("train"), grouping=args.grouping, labels=labels)
    val = data.samples(data.indices("test"), grouping=args.grouping, labels="3d")
    return SampleListDataset(train), val, "synthetic benchmark: its held-out test subjects"


def _folder_samples(path, image_size):
    from kornia_tpose.training.data.folder import load_folder

    data = load_folder(path, image_size, num_joints=24)
    samples = []
    for i in range(len(data.names)):
        kw = {}
        if data.joints3d is not None:
            kw["joints3d"] = data.joints3d[i]
        samples.append(PoseSample(data.images[i], group=int(data.group[i]),
                                  frame=int(data.frame[i]), keypoints=data.keypoints[i],
                                  keypoint_confidence=data.confidence[i], **kw))
    return samples, data.joints3d is not None


def _folder(args):
    samples, _ = _folder_samples(args.data, args.image_size)
    val, source = [], None
    val_data = getattr(args, "val_data", None)
    if val_data:
        val, has_3d = _folder_samples(val_data, args.image_size)
        if not has_3d:
            raise ValueError(f"--val-data: {val_data} has no joints3d, which validation "
                             "(MPJPE / PA-MPJPE) needs")
        source = f"data folder {val_data}"
    # never the training samples: their error is no validation error
    return SampleListDataset(samples), val, source


def _spin(args):
    from kornia_tpose.training.data.spin_data import SpinNpzDataset

    if not args.image_root:
        raise ValueError("--npz: needs --image-root, the folder imgname is relative to")
    labels = "3d" if args.joints3d_weight > 0 or args.smpl_weight > 0 else "keypoints"
    train = SpinNpzDataset(args.npz, args.image_root, args.image_size, labels=labels)
    val, source = [], None
    if args.val_npz:
        val_data = SpinNpzDataset(args.val_npz, args.image_root, args.image_size, labels="3d")
        val = [val_data[i] for i in range(len(val_data))]
        source = f"SPIN npz {args.val_npz}"
    return train, val, source


def _weights(args) -> LossWeights:
    return LossWeights(keypoints=args.keypoints_weight, texture=args.texture_weight,
                       shape=args.shape_weight, mesh=args.mesh_weight,
                       adversarial=args.adversarial_weight, joints3d=args.joints3d_weight,
                       smpl=args.smpl_weight, silhouette=args.silhouette_weight)


def run_train(args: argparse.Namespace) -> int:
    """The ``train`` subcommand."""
    if args.data and args.npz:
        raise ValueError("--data, --npz: expected one data source, got both")
    val_data = getattr(args, "val_data", None)
    if val_data and not args.data:
        raise ValueError("--val-data: validates a --data FOLDER run (use --val-npz with "
                         f"--npz), got --val-data {val_data} without --data")
    if getattr(args, "val_npz", None) and not args.npz:
        raise ValueError("--val-npz: validates an --npz run (use --val-data with --data), "
                         f"got --val-npz {args.val_npz} without --npz")
    if args.resume and not Path(args.resume).is_file():
        raise FileNotFoundError(f"--resume: {args.resume} does not exist")
    device = parse_device(args.device)
    devices = getattr(args, "devices", 1)
    if devices > 1 and device.index is not None:
        raise ValueError(f"--devices {devices}: expected --device cuda or cpu without an "
                         f"index (DDP takes devices 0..{devices - 1}), got {device}")
    if devices > 1 and device.type == "cuda" and devices > torch.cuda.device_count():
        raise ValueError(f"--devices: expected at most the {torch.cuda.device_count()} GPUs "
                         f"here, got {devices}")
    torch.set_num_threads(args.threads)
    logging.getLogger("pytorch_lightning").setLevel(logging.WARNING)
    out = Path(args.out)
    if out.exists() and any(out.iterdir()) and not args.resume:
        raise ValueError(f"--out: {out} exists and is not empty; choose another folder or "
                         "--resume from one of its checkpoints")
    body, layout, body_name = load_body(args.body, args.smpl_path, args.uv_obj)
    if args.npz:
        train, val, val_source = _spin(args)
        source = f"SPIN npz {args.npz}"
    elif args.data:
        train, val, val_source = _folder(args)
        source = f"data folder {args.data}"
    else:
        train, val, val_source = _synthetic(args, body, layout)
        source = "synthetic benchmark"
    if not val:
        val_source = ("none: no validation data (" + (
            "--val-data FOLDER" if args.data else "--val-npz FILE") + " gives it); the "
            "training samples are not scored as validation")
    weights = _weights(args)
    sampler = GroupBatchSampler(train.groups, train.frames, frames_per_group=None,
                                groups_per_batch=args.groups_per_batch, seed=args.seed)
    loader = ResumableDataLoader(train, sampler, collate_fn=collate_samples)
    val_loader = None
    if val:
        val_loader = torch.utils.data.DataLoader(SampleListDataset(val), batch_size=64,
                                                 collate_fn=collate_samples)
    pl.seed_everything(args.seed, workers=False, verbose=False)
    net, inputs = make_regressor(args.regressor, body)
    mapper = None
    if weights.texture > 0:
        atlas = UVAtlas.from_arrays(layout.uv, layout.uv_faces, 64, faces=layout.faces)
        mapper = TextureMapper(body.faces, atlas)
    discriminator = real = None
    if weights.adversarial > 0:
        discriminator = PoseShapeDiscriminator(body.num_joints - 1, body.num_betas)
        real = real_pose_pool(body.num_betas, 2000, args.seed, 0.8)
    module = TexturePoseModule(
        net, body, mapper=mapper, discriminator=discriminator, real_poses=real,
        config=TexturePoseConfig(weights=weights, lr=args.lr, discriminator_lr=args.lr,
                                 regressor_inputs=inputs, texture_blur=args.texture_blur,
                                 texture_start=args.texture_start,
                                 adversarial_iterations=args.adversarial_iterations))
    checkpoints = pl.callbacks.ModelCheckpoint(
        dirpath=out / "checkpoints", save_last=True, save_top_k=-1,
        every_n_train_steps=module.trainer_steps(args.checkpoint_every))
    final = _FinalCheckpoint(out / "checkpoints" / "last.ckpt")
    trainer = pl.Trainer(
        max_epochs=-1, max_steps=module.trainer_steps(args.steps),
        accelerator=device.type, **_devices(device, devices),
        default_root_dir=str(out), logger=pl.loggers.CSVLogger(str(out)),
        callbacks=[checkpoints, final], num_sanity_val_steps=0, enable_model_summary=False,
        use_distributed_sampler=False,  # the group sampler splits the data itself
        # validation every --checkpoint-every training batches (not epochs)
        check_val_every_n_epoch=None if val_loader is not None else 1,
        val_check_interval=min(args.checkpoint_every, args.steps)
        if val_loader is not None else None,
    )
    start = time.perf_counter()
    trainer.fit(module, train_dataloaders=loader, val_dataloaders=val_loader,
                ckpt_path=args.resume)
    seconds = time.perf_counter() - start
    logged = {k: float(v) for k, v in trainer.callback_metrics.items()
              if k.startswith("train/") and math.isfinite(float(v))}
    metrics = {}
    if val_loader is not None:
        metrics = trainer.validate(module, dataloaders=val_loader, verbose=False)[0]
    summary = {"source": source, "body": body_name, "regressor": args.regressor,
               "updates": module.regressor_updates, "seconds": seconds,
               "weights": weights.as_dict(), "lr": args.lr, "steps": args.steps,
               "seed": args.seed, "groups_per_batch": args.groups_per_batch,
               "image_size": args.image_size, "checkpoint_every": args.checkpoint_every,
               "texture_blur": args.texture_blur, "texture_start": args.texture_start,
               "devices": devices, "resumed_from": args.resume,
               "validation_source": val_source,
               "validation": {k: float(v) for k, v in metrics.items()},
               "train_last": logged, "checkpoint": str(final.path)}
    if trainer.is_global_zero:  # under DDP, one process writes
        (out / "results.json").write_text(json.dumps(summary, indent=1, allow_nan=False))
        print(json.dumps({"updates": summary["updates"], "validation": summary["validation"]}))
    return 0


class _FinalCheckpoint(pl.callbacks.Checkpoint):
    """Save the final weights to ``path`` (``last.ckpt``) when training ends.

    ``ModelCheckpoint(save_last=True)`` writes ``last.ckpt`` with its periodic
    checkpoints only, so when the last update is not one of theirs the file would hold
    older weights than the run ends with. A :class:`~pytorch_lightning.callbacks.Checkpoint`,
    so Lightning runs it after the ``ModelCheckpoint`` before it in the list.
    """

    def __init__(self, path: Path) -> None:
        self.path = Path(path)

    def on_train_end(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        trainer.save_checkpoint(self.path)  # every process calls it; one writes


def _devices(device: torch.device, count: int) -> dict:
    """The Trainer's ``devices`` (and ``strategy`` for several processes)."""
    if count > 1:  # Lightning's DDP: one process per device (gloo on the CPU)
        return {"devices": count, "strategy": "ddp"}
    return {"devices": [device.index or 0] if device.type == "cuda" else 1}
