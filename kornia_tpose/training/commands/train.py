"""``kornia-tpose train``: train a regressor with the TexturePose losses (Lightning).

Data, one of:

* the synthetic benchmark (default): its training subjects, validated on its
  held-out ones (``--views N --grouping instant`` for calibrated multi-view groups);
* ``--data FOLDER``: a data folder (:mod:`~kornia_tpose.training.data.folder`), with
  ``--val-data FOLDER`` (another data folder, with 3D joints) for validation;
* ``--npz FILE --image-root DIR``: SPIN's preprocessed annotations
  (:mod:`~kornia_tpose.training.data.spin_data`), with ``--val-npz`` for validation;
  its clips are the file's ``group`` field, else found from the image paths
  (``--npz-groups``, :func:`~kornia_tpose.training.data.spin_groups.spin_groups`).

The consistency terms compare the frames of a window: ``--frames-per-group`` (default
5, the paper's) consecutive frames of a clip, or whole groups (``all``; the default
for the synthetic benchmark's instants); a group with fewer frames, a single image
for instance, is a window of its own. A batch holds ``--groups-per-batch`` windows.

Without ``--val-data`` / ``--val-npz`` a data folder or an npz trains without
validation (the training samples are never scored as if they were a validation set);
``results.json`` then has an empty ``validation`` and says so in
``validation_source``.

The model is :class:`~kornia_tpose.training.lightning.module.TexturePoseModule` around a
:class:`~kornia_tpose.models.KeypointRegressor` (``--regressor keypoints``, the
default) or an image :class:`~kornia_tpose.models.PoseRegressor`
(``--regressor image``), with the loss weights of the options. Lightning's
``Trainer`` runs it with its progress bar, a CSV log (``OUT/lightning_logs``) and
checkpoints (``OUT/checkpoints``: every ``--checkpoint-every`` regressor updates,
``epoch=E-updates=U.ckpt`` after ``U`` updates (``--steps`` counts them too; the
``--keep-checkpoints N`` newest only, if given), and
``last.ckpt``, which at the end holds the final weights, those whose validation
``results.json`` reports, whether or not ``--steps`` is a multiple of
``--checkpoint-every``); ``--resume CKPT`` goes on from one (optimisers, step count,
random state and position in the epoch), ``last.ckpt`` included: a resumed run ends
with the weights an uninterrupted one would have. It takes the options of the run that
wrote the checkpoint (another ``--lr``, loss weight, ``--regressor``, data source,
``--image-size``, ``--groups-per-batch``, ``--frames-per-group``, ``--npz-groups``,
``--seed`` or synthetic ``--subjects`` / ``--views`` / ``--grouping`` is refused, not
ignored) and its body (another ``--body`` / ``--smpl-path`` model is refused, even one
of the same sizes) and goes into that run's folder (from its newest checkpoint there)
or a new one (see ``docs/training.rst``). A running ``train`` claims ``--out`` with
``OUT/.kornia-tpose-train.lock``: a second one with the same ``--out`` is refused while
it runs. ``OUT/results.json`` gets the configuration (data source, body and the
``--body`` it came from (``body_option``), regressor,
loss weights, ``lr``, ``steps``, ``seed``, ``groups_per_batch``, ``frames_per_group``,
``image_size``, ``checkpoint_every``, ...), the last training terms, the validation
MPJPE / PA-MPJPE and where they come from (``validation_source``), and the path of
``last.ckpt``.

To predict with the trained regressor, rebuild its architecture with
:func:`~kornia_tpose.training.lightning.protocol.make_regressor` (the ``--regressor``
kind) and load it with
:meth:`~kornia_tpose.training.lightning.module.TexturePoseModule.load_for_inference`
(see :doc:`/training`).
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import hashlib
import json
import logging
import math
import os
import re
import shutil
import signal
import sys
import threading
import time
import warnings
from collections import Counter
from collections.abc import Iterator
from pathlib import Path

import pytorch_lightning as pl
import torch
from pytorch_lightning.utilities.warnings import PossibleUserWarning

from kornia_tpose.core.check import ValueCheckError
from kornia_tpose.losses.composite import LossWeights
from kornia_tpose.models import (
    PoseShapeDiscriminator,
)
from kornia_tpose.training.bodies import load_body
from kornia_tpose.training.commands.demo import body_options
from kornia_tpose.training.commands.fit import _check_input_files, parse_device
from kornia_tpose.training.commands.output import option_names, write_file
from kornia_tpose.training.commands.run_lock import (
    LOCK_NAME,
    claim_output,
    ddp_child,
    in_use,
    lock_holder,
    release_output,
)
from kornia_tpose.training.data.datamodule import TexturePoseDataModule
from kornia_tpose.training.data.dataset import SampleListDataset, collate_samples, group_id
from kornia_tpose.training.data.sampler import GroupBatchSampler
from kornia_tpose.training.lightning.checkpoint import (
    _body_mismatch,
    _check_finite_weights,
    read_checkpoint,
)
from kornia_tpose.training.lightning.module import TexturePoseConfig, TexturePoseModule
from kornia_tpose.training.lightning.protocol import make_mapper, make_real_poses, make_regressor

__all__ = ["run_train"]


def _synthetic(args, body, layout, batching: dict):
    """The synthetic benchmark's data module (validated on its test subjects) and source."""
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
    return (TexturePoseDataModule(SampleListDataset(train), val, **batching),
            "synthetic benchmark: its held-out test subjects")


def _folder(args, batching: dict):
    """The data folder's data module (validated on ``--val-data`` only) and its source."""
    with option_names({"path": "--data", "val_path": "--val-data", **_BATCHING_OPTIONS}):
        # never the training samples: their error is no validation error
        data = TexturePoseDataModule.from_folder(args.data, args.image_size,
                                                 val_path=args.val_data or None,
                                                 num_joints=24, **batching)
    return data, f"data folder {args.val_data}" if data.has_validation else None


def _spin(args, batching: dict):
    """The SPIN npz's data module (validated on ``--val-npz`` only) and its source."""
    if not args.image_root:
        raise ValueError("--npz: needs --image-root, the folder imgname is relative to")
    labels = "3d" if args.joints3d_weight > 0 or args.smpl_weight > 0 else "keypoints"
    # validation scores 3D joints: a file without S is refused, as --val-data without
    # joints3d is
    with option_names({"npz": "--npz", "val_npz": "--val-npz", "image_root": "--image-root",
                       "image_size": "--image-size", "groups": "--npz-groups",
                       **_BATCHING_OPTIONS}):
        data = TexturePoseDataModule.from_spin_npz(
            args.npz, args.image_root, args.image_size, groups=args.npz_groups,
            labels=labels, val_npz=args.val_npz or None, **batching)
    return data, f"SPIN npz {args.val_npz}" if data.has_validation else None


def _warn_mesh_on_clips(args, data: TexturePoseDataModule) -> None:
    """Warn when ``--mesh-weight`` would compare the meshes of a clip's frames.

    Mesh consistency compares a group's meshes as one moment (the views of an instant,
    paper §3.4); the frames of a clip hold different poses, so the term pulls them
    together. The synthetic benchmark's ``--grouping instant`` and a data folder's
    instants (entries with ``view``) are moments; everything else of two frames or more
    is a clip.
    """
    if args.mesh_weight <= 0 or (not (args.data or args.npz) and args.grouping == "instant"):
        return
    whole = {group_id(g) for g in data.whole_groups}
    sizes = Counter(group_id(g) for g in data.train_set.groups)
    clips = sum(1 for g, n in sizes.items() if n > 1 and g not in whole)
    if clips:
        print(f"kornia-tpose train: warning: --mesh-weight {args.mesh_weight:g}: mesh "
              f"consistency compares a group's meshes as one moment (the views of an "
              f"instant), but {clips} group{'s' if clips > 1 else ''} of the training data "
              "are clips, whose frames hold different poses: the term pulls them together "
              "(a data folder marks instants with 'view'; the synthetic benchmark with "
              "--grouping instant)", file=sys.stderr)


def _check_smpl_labels(args, train, body, body_name: str) -> None:
    """Refuse ``--smpl-weight`` on SPIN's SMPL fits with a body of another parameter layout.

    SPIN's ``pose`` and ``shape`` are SMPL's 24 joint rotations and 10 betas; the SMPL
    parameter loss compares them with the body's own parameters, which must have those
    sizes (Anny has 6 shape parameters). Without this check the run started and failed
    at its first step, naming ``gt_betas`` only.

    Raises:
        ValueError: naming ``--smpl-weight`` and ``--body``.
    """
    if args.smpl_weight <= 0 or not {"pose", "shape"} <= set(train.data):
        return
    betas = train.data["shape"].shape[-1]
    if (body.num_joints, body.num_betas) != (24, betas):
        raise ValueError(
            f"--smpl-weight: SPIN's SMPL fits (--npz {args.npz}: 24 joint rotations and "
            f"{betas} betas) need a body of SMPL's parameters, got --body {args.body} "
            f"({body_name}), with {body.num_joints} joints and {body.num_betas} shape "
            "parameters; use "
            "--body smpl (--smpl-path), or --smpl-weight 0 to train without the fits")


def _frames_per_group(args) -> int | None:
    """The sampler's window: ``--frames-per-group`` (``None``: whole groups).

    By default 5 (the paper's clips), and whole groups for the synthetic benchmark's
    instants (``--grouping instant``).
    """
    k = args.frames_per_group
    if k is None:
        synthetic_instants = not (args.data or args.npz) and args.grouping == "instant"
        return None if synthetic_instants else 5
    return None if k == "all" else k


#: The data module's batching arguments and ``train``'s options for them.
_BATCHING_OPTIONS = {"frames_per_group": "--frames-per-group",
                     "groups_per_batch": "--groups-per-batch", "seed": "--seed"}


def _batching(args) -> dict:
    """The :class:`~kornia_tpose.training.data.datamodule.TexturePoseDataModule` options.

    ``collate_fn`` and ``batch_sampler_class`` are this module's names, looked up when
    the run starts.
    """
    return {"frames_per_group": _frames_per_group(args),
            "groups_per_batch": args.groups_per_batch, "seed": args.seed,
            "keep_short_groups": True, "collate_fn": collate_samples,
            "batch_sampler_class": GroupBatchSampler}


def _weights(args) -> LossWeights:
    return LossWeights(keypoints=args.keypoints_weight, texture=args.texture_weight,
                       shape=args.shape_weight, mesh=args.mesh_weight,
                       adversarial=args.adversarial_weight, joints3d=args.joints3d_weight,
                       smpl=args.smpl_weight, silhouette=args.silhouette_weight)


#: The options of the synthetic benchmark alone (a data folder or an npz has its own
#: subjects, views and groups), and their ``args`` names.
_SYNTHETIC_OPTIONS = {"subjects": "--subjects", "views": "--views", "grouping": "--grouping"}


def _train_defaults() -> argparse.Namespace:
    """The defaults of ``kornia-tpose train``'s options (its parser's)."""
    from kornia_tpose.cli import build_parser  # imported here: cli imports this lazily

    return build_parser().parse_args(["train"])


def _check_synthetic_options(args: argparse.Namespace) -> None:
    """Refuse ``--subjects``, ``--views`` or ``--grouping`` with ``--data`` / ``--npz``.

    They shape the synthetic benchmark only; another value than the parser's default
    (the option given) would be ignored.

    Raises:
        ValueError: naming the options given and the data option.
    """
    if not (args.data or args.npz):
        return
    defaults = _train_defaults()
    given = [(option, getattr(args, name)) for name, option in _SYNTHETIC_OPTIONS.items()
             if getattr(args, name, getattr(defaults, name)) != getattr(defaults, name)]
    if not given:
        return
    source = f"--data {args.data}" if args.data else f"--npz {args.npz}"
    raise ValueError(
        f"{', '.join(o for o, _ in given)}: options of the synthetic benchmark, expected "
        f"none with {source} (its subjects, views and groups are its own), got "
        + " ".join(f"{o} {v}" for o, v in given) + "; leave them out")


#: The checkpoint's entry: the data options and the seed of the run that wrote it.
_OPTIONS = "kornia_tpose_train_options"

#: The options ``_OPTIONS`` records (``args`` name: option), all compared on ``--resume``.
_RECORDED_OPTIONS = {"image_size": "--image-size", "groups_per_batch": "--groups-per-batch",
                     "frames_per_group": "--frames-per-group", "npz_groups": "--npz-groups",
                     "seed": "--seed", **_SYNTHETIC_OPTIONS}


def _data_kind(args: argparse.Namespace) -> str:
    return "--data" if args.data else "--npz" if args.npz else "synthetic"


def _data_file(args: argparse.Namespace) -> Path | None:
    """The file that says what the training data are: the folder's annotations, the npz."""
    if args.data:
        return Path(args.data) / "annotations.json"
    return Path(args.npz) if args.npz else None


def _data_fingerprint(args: argparse.Namespace) -> str | None:
    """The BLAKE2b digest of :func:`_data_file`'s bytes.

    ``None`` for the synthetic benchmark (its options say what it is) or a file that
    cannot be read (the data's own reader reports it). The paths inside the file are
    relative, so a moved folder keeps its fingerprint.
    """
    file = _data_file(args)
    if file is None:
        return None
    digest = hashlib.blake2b(digest_size=16)
    try:
        with open(file, "rb") as stream:
            for chunk in iter(lambda: stream.read(1 << 20), b""):
                digest.update(chunk)
    except OSError:
        return None
    return digest.hexdigest()


def _run_options(args: argparse.Namespace) -> dict:
    """What a checkpoint records of the run's data and seed (``_OPTIONS``).

    ``data``: ``"synthetic"``, ``"--data"`` or ``"--npz"`` (the data source, not its
    path: a moved folder resumes); ``data_fingerprint``: the digest of the data's
    annotations (:func:`_data_fingerprint`); the synthetic benchmark's own options only
    with it.
    """
    names = [n for n in _RECORDED_OPTIONS if n not in _SYNTHETIC_OPTIONS
             or _data_kind(args) == "synthetic"]
    options = {"data": _data_kind(args), **{n: _recorded_value(args, n) for n in names}}
    if _data_kind(args) != "synthetic":
        options["data_fingerprint"] = _data_fingerprint(args)
    return options


def _recorded_value(args: argparse.Namespace, name: str):
    """The value ``_OPTIONS`` records of option ``name`` (the window as it applies)."""
    if name == "frames_per_group":
        k = _frames_per_group(args)
        return "all" if k is None else k
    return getattr(args, name)


class _RecordOptions(pl.Callback):
    """Records ``options`` (``_run_options``) in every checkpoint the run saves."""

    def __init__(self, options: dict) -> None:
        self.options = dict(options)

    def on_save_checkpoint(self, trainer, pl_module, checkpoint: dict) -> None:  # noqa: D102
        checkpoint[_OPTIONS] = dict(self.options)


def run_train(args: argparse.Namespace) -> int:
    """The ``train`` subcommand.

    Before the body and the data are built: ``--subjects`` / ``--views`` /
    ``--grouping`` given with ``--data`` / ``--npz`` are refused
    (``_check_synthetic_options``), the ``--resume`` file is read (its weights must be
    finite) and its run's options compared with the given ones
    (``_check_resume_options``), ``--out`` must be a new or empty folder, or the
    resumed run's own with no newer checkpoint (``_check_output``), and it is claimed
    for this run (:func:`~kornia_tpose.training.commands.run_lock.claim_output`; the
    lock is removed at the end). A run that fails or is interrupted before its first
    checkpoint removes what it wrote.

    Raises:
        ValueError: naming the option, for the refusals above (``--out`` another running
            ``train`` uses included), for a ``--resume``
            checkpoint trained with another body than ``--body`` gives (once the body is
            loaded, before the data are built), and when the training diverges (naming
            ``--lr``).
        KeyboardInterrupt: on Ctrl-C or SIGTERM (``kornia_tpose.cli.Terminated``), its
            message naming the last checkpoint, or saying that none was written.
    """
    if args.data and args.npz:
        raise ValueError("--data, --npz: expected one data source, got both")
    val_data = args.val_data
    if val_data and not args.data:
        raise ValueError("--val-data: validates a --data FOLDER run (use --val-npz with "
                         f"--npz), got --val-data {val_data} without --data")
    if args.val_npz and not args.npz:
        raise ValueError("--val-npz: validates an --npz run (use --val-data with --data), "
                         f"got --val-npz {args.val_npz} without --npz")
    if args.npz_groups != "auto" and not args.npz:
        raise ValueError("--npz-groups: groups the images of --npz, got --npz-groups "
                         f"{args.npz_groups} without --npz")
    _check_synthetic_options(args)
    saved = None
    if args.resume:  # before the body and the data are built
        saved = _read_checkpoint(args.resume)
        _check_resume_options(args, saved)
    device = parse_device(args.device)
    devices = args.devices
    if devices > 1 and device.index is not None:
        raise ValueError(f"--devices {devices}: expected --device cuda or cpu without an "
                         f"index (DDP takes devices 0..{devices - 1}), got {device}")
    if devices > 1 and device.type == "cuda" and devices > torch.cuda.device_count():
        raise ValueError(f"--devices: expected at most the {torch.cuda.device_count()} GPUs "
                         f"here, got {devices}")
    torch.set_num_threads(args.threads)
    logging.getLogger("pytorch_lightning").setLevel(logging.WARNING)
    out = Path(args.out)
    _check_output(out, args.resume, saved)
    _check_input_files(args)
    top = _new_top(out)  # what a failed run removes (nothing of a folder that held files)
    was_empty = top is None and not [p for p in out.iterdir() if p.name != LOCK_NAME]
    # a DDP process that Lightning started runs this again: its launcher holds the lock
    lock = None if ddp_child() else claim_output(out)
    try:
        return _train(args, out, saved, top, was_empty, device, devices)
    except (Exception, KeyboardInterrupt):
        if lock is not None and _last_checkpoint(out) is None:
            _undo_outputs(out, top, was_empty)  # what was written before the training
        raise
    finally:
        if lock is not None:
            release_output(lock)


def _train(args, out: Path, saved: dict | None, top: Path | None, was_empty: bool,
           device: torch.device, devices: int) -> int:
    """``run_train`` once the options, the checkpoint and ``--out`` are checked."""
    with body_options():
        body, layout, body_name = load_body(args.body, args.smpl_path, args.uv_obj)
    if saved is not None:  # before the data are built
        _check_resume_body(body, saved, args)
    # one pipeline: the data module's windows (a data folder's instants kept whole),
    # resumable loader and validation loader
    batching = _batching(args)
    if args.npz:
        data, val_source = _spin(args, batching)
        _check_smpl_labels(args, data.train_set, body, body_name)
        source = f"SPIN npz {args.npz} (groups: {data.train_set.group_rule})"
    elif args.data:
        data, val_source = _folder(args, batching)
        source = f"data folder {args.data}"
    else:
        data, val_source = _synthetic(args, body, layout, batching)
        source = "synthetic benchmark"
    if not data.has_validation:
        val_source = ("none: no validation data (" + (
            "--val-data FOLDER" if args.data else "--val-npz FILE") + " gives it); the "
            "training samples are not scored as validation")
    weights = _weights(args)
    _warn_mesh_on_clips(args, data)
    pl.seed_everything(args.seed, workers=False, verbose=False)
    net, inputs = make_regressor(args.regressor, body)
    mapper = None
    if weights.texture > 0:
        mapper = make_mapper(body, layout)
    discriminator = real = None
    if weights.adversarial > 0:
        discriminator = PoseShapeDiscriminator(body.num_joints - 1, body.num_betas)
        real = make_real_poses(body, args.seed)
    module = TexturePoseModule(
        net, body, mapper=mapper, discriminator=discriminator, real_poses=real,
        config=TexturePoseConfig(weights=weights, lr=args.lr, discriminator_lr=args.lr,
                                 regressor_inputs=inputs, texture_blur=args.texture_blur,
                                 texture_start=args.texture_start,
                                 adversarial_iterations=args.adversarial_iterations))
    if saved is not None:
        _check_resume_regressor(module, saved, args)
        del saved  # Lightning reads the file again
    checkpoints = _UpdateCheckpoint(out / "checkpoints", args.checkpoint_every,
                                    steps_per_update=module.trainer_steps(1),
                                    resuming=bool(args.resume), keep=args.keep_checkpoints)
    final = _FinalCheckpoint(out / "checkpoints" / "last.ckpt")
    interruption = _Interruption()
    recorder = _RecordOptions(_run_options(args))
    trainer = pl.Trainer(
        max_epochs=-1, max_steps=module.trainer_steps(args.steps),
        accelerator=device.type, **_devices(device, devices),
        default_root_dir=str(out), logger=pl.loggers.CSVLogger(str(out)),
        callbacks=[recorder, checkpoints, final, interruption], num_sanity_val_steps=0,
        enable_model_summary=False,
        log_every_n_steps=_log_interval(data.batch_sampler(), devices),
        use_distributed_sampler=False,  # the group sampler splits the data itself
        # validation every --checkpoint-every training batches (not epochs)
        check_val_every_n_epoch=None if data.has_validation else 1,
        val_check_interval=min(args.checkpoint_every, args.steps)
        if data.has_validation else None,
    )
    main_thread = threading.current_thread() is threading.main_thread()
    sigint = signal.getsignal(signal.SIGINT) if main_thread else None
    try:
        return _fit_and_report(args, out, trainer, module, data, final, {
            "source": source, "body": body_name, "regressor": args.regressor,
            "weights": weights.as_dict(), "devices": devices, "validation_source": val_source})
    except BaseException as error:
        # Lightning turns Ctrl-C / SIGTERM into sys.exit(1): the interruption it caught
        interrupt = error if isinstance(error, KeyboardInterrupt) else (
            interruption.interrupt if isinstance(error, SystemExit) else None)
        if isinstance(error, SystemExit) and interrupt is None:
            raise
        last = _last_checkpoint(out)
        if last is None:  # nothing to resume from: nothing left that the run wrote
            _undo_outputs(out, top, was_empty)
        if interrupt is not None:
            interrupt.args = (f"the last checkpoint is {last} (go on with --resume {last})"
                              if last is not None else "no checkpoint written",)
            raise interrupt from None
        if _diverged(module, error):
            kept = (f"; the checkpoints in {last.parent} may hold diverged weights"
                    if last is not None else "; no checkpoint written")
            raise ValueError(f"training diverged with --lr {args.lr:g}: non-finite values "
                             f"after {module.regressor_updates} regressor update(s) ({error}); "
                             f"lower --lr{kept}") from error
        raise
    finally:
        if sigint is not None:  # Lightning ignores Ctrl-C after catching one
            signal.signal(signal.SIGINT, sigint)


def _fit_and_report(args, out: Path, trainer: pl.Trainer, module: TexturePoseModule,
                    data: TexturePoseDataModule, final: _FinalCheckpoint, known: dict) -> int:
    """Train, validate and write ``OUT/results.json`` (through a temporary file).

    ``known``: the ``source``, ``body``, ``regressor``, ``weights``, ``devices`` and
    ``validation_source`` of ``results.json``.
    """
    start = time.perf_counter()
    with _without_lightning_noise():
        trainer.fit(module, datamodule=data, ckpt_path=args.resume)
    seconds = time.perf_counter() - start
    logged = {k: float(v) for k, v in trainer.callback_metrics.items()
              if k.startswith("train/") and math.isfinite(float(v))}
    metrics = {}
    if data.has_validation:
        with _without_lightning_noise():
            metrics = trainer.validate(module, datamodule=data, verbose=False)[0]
    summary = {"source": known["source"], "body": known["body"], "body_option": args.body,
               "regressor": known["regressor"], "updates": module.regressor_updates,
               "seconds": seconds, "weights": known["weights"], "lr": args.lr,
               "steps": args.steps, "seed": args.seed,
               "groups_per_batch": args.groups_per_batch,
               "frames_per_group": _recorded_value(args, "frames_per_group"),
               "image_size": args.image_size,
               "checkpoint_every": args.checkpoint_every, "texture_blur": args.texture_blur,
               "texture_start": args.texture_start, "devices": known["devices"],
               "resumed_from": args.resume, "validation_source": known["validation_source"],
               "validation": {k: float(v) for k, v in metrics.items()},
               "train_last": logged, "checkpoint": str(final.path)}
    if trainer.is_global_zero:  # under DDP, one process writes
        write_file(out / "results.json",
                   json.dumps(summary, indent=1, allow_nan=False).encode())
        print(json.dumps({"updates": summary["updates"], "validation": summary["validation"]}))
    return 0


#: The start of the warning of Lightning's ``ModelCheckpoint(every_n_train_steps=...)``
#: under manual optimisation (see :func:`_without_lightning_noise`).
_AFTER_OPTIMIZATION_WARNING = ("Using ModelCheckpoint with manual optimization and "
                               "every_n_train_steps")

#: The start of torch's deprecation warning (a ``FutureWarning``) that Lightning's own
#: ``pytorch_lightning.utilities._pytree`` triggers (it builds a ``LeafSpec`` for every
#: data loader it combines), see :func:`_without_lightning_noise`.
_LEAFSPEC_WARNING = "`isinstance(treespec, LeafSpec)` is deprecated"

#: Lightning's warning (a ``PossibleUserWarning``) for a ``fit`` without validation data,
#: see :func:`_without_lightning_noise`.
_NO_VALIDATION_WARNING = "You defined a `validation_step` but have no `val_dataloader`"

#: Lightning's warning (a ``UserWarning``) for the empty list of validation loaders that
#: the data module's ``val_dataloader`` returns without validation data, see
#: :func:`_without_lightning_noise`.
_EMPTY_VALIDATION_WARNING = ("Total length of `list` across ranks is zero. Please make sure "
                             "this was your intention.")

#: Lightning's warning on resuming a checkpoint whose checkpoint callback had other
#: settings (another ``--checkpoint-every``), see :func:`_without_lightning_noise`: the
#: whole message, for the run's own checkpoint callback alone (another callback's warns).
_CHECKPOINT_CALLBACK_WARNING = (
    re.escape("Be aware that when using `ckpt_path`, callbacks used to create the checkpoint "
              "need to be provided during `Trainer` instantiation. Please add the following "
              "callbacks: ") + r'\["ModelCheckpoint\{[^"\]]*\}"\]\.\Z')

#: Lightning's default ``Trainer(log_every_n_steps=...)``; see :func:`_log_interval`.
_LOG_EVERY = 50


@contextlib.contextmanager
def _without_lightning_noise() -> Iterator[None]:
    """Within the block, warnings of Lightning's that the user cannot act on are not shown.

    Each is matched by its category and the start of its message; every other warning
    (Lightning's others included) comes through as before.

    * ``UserWarning`` "Using ModelCheckpoint with manual optimization and
      every_n_train_steps ...": Lightning 2.6 warns, at the periodic checkpoints of a
      manually optimised module, that they hold the weights after the optimiser step
      (its remedy: copies from before the step kept in the module). That does not
      apply: the checkpoint after N updates is meant to hold the weights after them,
      those ``--resume`` goes on from.
    * ``FutureWarning`` "`isinstance(treespec, LeafSpec)` is deprecated ...": torch's
      deprecation of an API that Lightning itself still uses (to combine the data
      loaders of ``fit`` and ``validate``); nothing the command or its user passes
      causes it or avoids it.
    * ``PossibleUserWarning`` "You defined a `validation_step` but have no
      `val_dataloader`. Skipping val loop.": a ``--data`` or ``--npz`` run without
      ``--val-data`` / ``--val-npz`` does not validate, by design, and
      ``results.json``'s ``validation_source`` says so.
    * ``UserWarning`` "Total length of `list` across ranks is zero. ...": the same run's
      data module returns no validation loaders (``[]``) to say so.
    * ``UserWarning`` "Be aware that when using `ckpt_path`, callbacks used to create
      the checkpoint need to be provided ...", naming only a ``ModelCheckpoint``: a
      resumed run with another ``--checkpoint-every`` has a checkpoint callback of
      other settings, whose saved state (Lightning's best and last paths) it does not
      need: ``--keep-checkpoints`` prunes from the folder's files, and ``last.ckpt``
      keeps its name.
    """
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", category=UserWarning,
                                message=re.escape(_AFTER_OPTIMIZATION_WARNING))
        warnings.filterwarnings("ignore", category=FutureWarning,
                                message=re.escape(_LEAFSPEC_WARNING))
        warnings.filterwarnings("ignore", category=PossibleUserWarning,
                                message=re.escape(_NO_VALIDATION_WARNING))
        warnings.filterwarnings("ignore", category=UserWarning,
                                message=re.escape(_EMPTY_VALIDATION_WARNING) + r"\Z")
        warnings.filterwarnings("ignore", category=UserWarning,
                                message=_CHECKPOINT_CALLBACK_WARNING)
        yield


def _log_interval(sampler: GroupBatchSampler, devices: int) -> int:
    """``Trainer(log_every_n_steps=...)``: Lightning's 50, at most the batches of an epoch.

    Lightning warns when an epoch has fewer training batches than the interval (the
    CSV log would then see no row in an epoch); small data (a short data folder, a few
    synthetic subjects) log every epoch's last batch instead. The batches are those
    ``sampler`` gives one of the ``devices`` processes, as it splits them under DDP
    (where the data have too few groups for the processes, 1: the sampler's own error
    says so when training starts).
    """
    split = copy.copy(sampler)
    split.num_replicas, split.rank = devices, 0
    try:
        batches = len(split)
    except ValueError:
        return 1
    return max(1, min(_LOG_EVERY, batches))


class _UpdateCheckpoint(pl.callbacks.ModelCheckpoint):
    """Every ``every`` regressor updates, ``epoch=E-updates=U.ckpt`` (and ``last.ckpt``).

    With ``keep``, only the ``keep`` newest of them in the folder (``--keep-checkpoints``):
    after each one written, the older ones are removed, those of the run resumed from
    included (not the checkpoint resumed from itself).

    ``U`` counts the regressor updates (``--steps``), not Lightning's ``global_step``,
    which under manual optimisation counts every optimiser's steps: two per update
    with the discriminator's (``steps_per_update``, see
    :meth:`~kornia_tpose.training.lightning.module.TexturePoseModule.trainer_steps`).
    Its state is saved under a plain ``ModelCheckpoint``'s key, so that the checkpoints
    of earlier versions (``epoch=E-step=S.ckpt``) resume as these do.

    With ``resuming``, the run goes on in a folder that may already hold the checkpoints
    of the run it resumes (``--resume OUT/checkpoints/last.ckpt --out OUT``, the intended
    use, which ``_check_output`` allows), and Lightning's warning that the checkpoint
    folder "exists and is not empty" is not shown; a new run's folder is new or empty.
    """

    def __init__(self, dirpath: Path, every: int, steps_per_update: int,
                 resuming: bool = False, keep: int | None = None) -> None:
        # no version counter: last.ckpt of a copied run folder is overwritten, not
        # joined by a last-v1.ckpt (the folder is this run's: _check_output)
        super().__init__(dirpath=dirpath, filename="{epoch}-{updates}", save_last=True,
                         save_top_k=-1, every_n_train_steps=every * steps_per_update,
                         enable_version_counter=False)
        self.steps_per_update = steps_per_update
        self.resuming = resuming
        self.keep = keep

    def on_train_batch_end(self, trainer: pl.Trainer, pl_module: pl.LightningModule,
                           outputs, batch, batch_idx: int) -> None:
        """Lightning's (the periodic checkpoint), then ``keep``'s pruning."""
        super().on_train_batch_end(trainer, pl_module, outputs, batch, batch_idx)
        # after a checkpoint was written at this step (Lightning's own record of it)
        saved = getattr(self, "_last_global_step_saved", trainer.global_step)
        if self.keep is not None and trainer.is_global_zero and saved == trainer.global_step:
            self._prune(trainer)

    def _prune(self, trainer: pl.Trainer) -> None:
        """Remove all but the ``keep`` newest ``epoch=E-updates=U.ckpt`` of the folder.

        From the folder's files, not from Lightning's record of what it saved, so that
        the checkpoints of the run before a resume (another or no ``keep``, a moved
        folder) count too; never the checkpoint resumed from, nor those of the names
        before ``updates`` (``epoch=E-step=S.ckpt``, whose numbers count other steps).
        """
        periodic = []
        for path in Path(self.dirpath).glob("epoch=*-updates=*.ckpt"):
            match = _CHECKPOINT_NAME.match(path.name)
            if match and match[1] == "updates":
                periodic.append((int(match[2]), path.name, path))
        resumed = Path(trainer.ckpt_path).resolve() if trainer.ckpt_path else None
        for _, _, path in sorted(periodic)[:-self.keep]:
            if path.resolve() != resumed:
                path.unlink(missing_ok=True)

    def setup(self, trainer: pl.Trainer, pl_module: pl.LightningModule,  # noqa: D102
              stage: str) -> None:
        if not self.resuming:
            return super().setup(trainer, pl_module, stage)
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", category=UserWarning, message=re.escape(
                f"Checkpoint directory {self.dirpath} exists and is not empty."))
            return super().setup(trainer, pl_module, stage)

    def load_state_dict(self, state_dict: dict) -> None:
        """Lightning's, without its warning about a run resumed into a new ``--out``.

        Lightning warns that the old folder's best checkpoints are not reloaded when a
        run branches into another ``--out`` (``_check_newest``): this callback keeps no
        best checkpoints.
        """
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", category=UserWarning,
                                    message=re.escape("The dirpath has changed from"))
            super().load_state_dict(state_dict)

    @property
    def state_key(self) -> str:  # noqa: D102 (Lightning's)
        return "ModelCheckpoint" + super().state_key.removeprefix(type(self).__qualname__)

    def format_checkpoint_name(self, metrics, filename=None, ver=None, prefix=None) -> str:
        """Lightning's name, with ``updates``: the regressor updates of ``metrics["step"]``."""
        if "step" in metrics:
            metrics = {**metrics, "updates": int(metrics["step"]) // self.steps_per_update}
        return super().format_checkpoint_name(metrics, filename, ver, prefix)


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


#: The loss-weight fields of :class:`~kornia_tpose.losses.composite.LossWeights` that
#: ``train`` has an option for, and the option.
_WEIGHT_OPTIONS = {"keypoints": "--keypoints-weight", "texture": "--texture-weight",
                   "shape": "--shape-weight", "mesh": "--mesh-weight",
                   "adversarial": "--adversarial-weight", "joints3d": "--joints3d-weight",
                   "smpl": "--smpl-weight", "silhouette": "--silhouette-weight"}


def _read_checkpoint(path: str) -> dict:
    """The checkpoint of ``--resume``, read (on the CPU) before anything is built.

    Raises:
        FileNotFoundError: when ``path`` does not exist.
        ValueError: naming ``--resume``, when it is a folder, cannot be read as a
            checkpoint (a text file, a truncated one) or is not one of
            ``kornia-tpose train`` (no :class:`TexturePoseModule` configuration); see
            :func:`~kornia_tpose.training.lightning.checkpoint.read_checkpoint`; or
            when its regressor's or discriminator's weights are not all finite (a
            diverged run's), naming the first such parameter.
    """
    saved = read_checkpoint(path, "--resume")
    _check_finite_weights(saved, path, "--resume")
    return saved


def _checkpoint_updates(saved: dict) -> int:
    """The regressor updates a checkpoint has done (two optimiser steps each with the prior)."""
    adversarial = any(k.startswith("discriminator.") for k in saved["state_dict"])
    return int(saved["global_step"]) // (2 if adversarial else 1)


def _shown(value) -> str:
    return f"{value:g}" if isinstance(value, float) else str(value)


def _check_resume_options(args: argparse.Namespace, saved: dict) -> None:
    """Refuse options that differ from the run of the checkpoint, and a smaller ``--steps``.

    A resumed run goes on with the checkpoint's optimiser states (its learning rate) and
    loss configuration: an option that would change them is refused rather than ignored.

    Raises:
        ValueError: naming the options that differ (with the checkpoint's values), or
            ``--steps`` when it is below the updates the checkpoint has done.
    """
    config = saved["hyper_parameters"]["config"]
    weights, saved_weights = _weights(args).as_dict(), config.get("weights") or {}
    inputs = tuple(config.get("regressor_inputs") or ())
    pairs = [(option, weights[name], saved_weights.get(name))
             for name, option in _WEIGHT_OPTIONS.items()]
    pairs += [("--lr", args.lr, config.get("lr")),
              ("--texture-blur", args.texture_blur, config.get("texture_blur")),
              ("--texture-start", args.texture_start, config.get("texture_start")),
              ("--adversarial-iterations", args.adversarial_iterations,
               config.get("adversarial_iterations")),
              ("--regressor", args.regressor,
               ("image" if "images" in inputs else "keypoints") if inputs else None)]
    differ = [(option, given, was) for option, given, was in pairs
              if was is not None and given != was]
    if differ:
        raise _resume_mismatch(args, differ, "optimiser states and losses")
    _check_resume_data(args, saved)
    done = _checkpoint_updates(saved)
    if args.steps < done:
        raise ValueError(f"--steps: expected at least the {done} regressor updates that "
                         f"--resume {args.resume} has done (--steps counts the updates of the "
                         f"whole run, the resumed ones included), got {args.steps}")
    if args.steps == done:
        print(f"kornia-tpose train: note: --resume {args.resume} has done the {done} updates "
              f"of --steps {args.steps}: nothing left to train; validating it",
              file=sys.stderr)


def _data_shown(kind: str) -> str:
    return {"synthetic": "the synthetic benchmark", "--data": "a data folder (--data)",
            "--npz": "a SPIN npz (--npz)"}.get(kind, str(kind))


def _resume_mismatch(args: argparse.Namespace, differ: list[tuple[str, object, object]],
                     kept: str) -> ValueError:
    """The error for options ``(option, given, recorded)`` that differ from the checkpoint's.

    ``kept`` says what a resumed run takes over from the checkpoint. A value that is
    the option's default is marked so: an option left out takes its default, not the
    checkpoint's value, which is what a user who typed none of them meets.
    """
    defaults = _train_defaults()

    def given(option: str, value: object) -> str:
        name = option[2:].replace("-", "_")
        default = hasattr(args, name) and getattr(args, name) == getattr(defaults, name, ())
        return f"{option} {_shown(value)}" + (" (its default)" if default else "")

    return ValueError(
        f"{', '.join(o for o, _, _ in differ)}: expected the values of the run that "
        f"wrote --resume {args.resume} ("
        + " ".join(f"{o} {_shown(w)}" for o, _, w in differ) + "), got "
        + " ".join(given(o, g) for o, g, _ in differ)
        + f": a resumed run goes on with the checkpoint's {kept}; pass its values (an "
        "option left out takes its default, not the checkpoint's), or start a new run "
        "(no --resume) to change them")


def _whole_groups_as_before(args: argparse.Namespace) -> str:
    """Resume a checkpoint of a version before ``--frames-per-group`` with its windows.

    Those versions kept every group whole; without ``--frames-per-group`` given, the
    resumed run does too. Returns the sentence the warning ends with (or ``""``).
    """
    if args.frames_per_group is not None:
        return ""
    args.frames_per_group = "all"
    return "; it goes on with whole groups (--frames-per-group all), as they did"


def _check_resume_data(args: argparse.Namespace, saved: dict) -> None:
    """Refuse data options and a seed other than those the checkpoint records.

    A checkpoint written before they were recorded (no ``_OPTIONS``) is not checked:
    a warning line says so.

    Raises:
        ValueError: naming the options that differ, with the checkpoint's values.
    """
    recorded = saved.get(_OPTIONS)
    if not isinstance(recorded, dict):
        kept = _whole_groups_as_before(args)
        print(f"kornia-tpose train: warning: --resume {args.resume} records no data options "
              "or seed (written by an earlier version of kornia-tpose), so "
              + ", ".join(_RECORDED_OPTIONS.values()) + " and the data source cannot be "
              f"checked against it; make sure they are those of the run that wrote it{kept}",
              file=sys.stderr)
        return
    kind = recorded.get("data")
    if kind is not None and kind != _data_kind(args):
        given = {"--data": f"--data {args.data}", "--npz": f"--npz {args.npz}"}.get(
            _data_kind(args), "the synthetic benchmark (no --data or --npz)")
        raise ValueError(f"--data, --npz: expected the data source of the run that wrote "
                         f"--resume {args.resume} ({_data_shown(kind)}), got {given}: a "
                         "resumed run goes on with the same data; start a new run (no "
                         "--resume) to train on other data")
    expected = [n for n in _RECORDED_OPTIONS if n not in _SYNTHETIC_OPTIONS
                or recorded.get("data", _data_kind(args)) == "synthetic"]
    missing = [_RECORDED_OPTIONS[n] for n in expected if n not in recorded]
    if missing:  # an earlier version recorded fewer (its defaults may differ from these)
        kept = _whole_groups_as_before(args) if "frames_per_group" not in recorded else ""
        print(f"kornia-tpose train: warning: --resume {args.resume} records no "
              + ", ".join(missing) + " (written by an earlier version of kornia-tpose, "
              "whose batches may have been made otherwise, an npz's by folder), so they "
              "cannot be checked against it; make sure they are those of the run that "
              f"wrote it{kept}", file=sys.stderr)
    differ = [(option, _recorded_value(args, name), recorded[name])
              for name, option in _RECORDED_OPTIONS.items()
              if name in recorded and _recorded_value(args, name) != recorded[name]]
    if differ:
        raise _resume_mismatch(args, differ, "data, batches and random state")
    _check_resume_fingerprint(args, recorded)


def _check_resume_fingerprint(args: argparse.Namespace, recorded: dict) -> None:
    """Refuse other data than the checkpoint's: another annotations file or npz.

    The data source and the options can be those of the run while the data are not
    (``--data`` naming another folder): the position in the epoch and the random
    state would then go on over other samples. A checkpoint of an earlier version
    records no fingerprint: a warning says the data cannot be checked.

    Raises:
        ValueError: naming the data option and the file whose contents differ.
    """
    if _data_kind(args) == "synthetic":
        return
    file = _data_file(args)
    option = "--data" if args.data else "--npz"
    if "data_fingerprint" not in recorded:
        print(f"kornia-tpose train: warning: --resume {args.resume} records no fingerprint "
              f"of its data (written by an earlier version of kornia-tpose), so {option} "
              "cannot be checked against it; make sure it is the data of the run that "
              "wrote it", file=sys.stderr)
        return
    given = _data_fingerprint(args)  # None: unreadable, which the data's reader reports
    if given is not None and recorded["data_fingerprint"] not in (None, given):
        raise ValueError(
            f"{option}: expected the data of the run that wrote --resume {args.resume}, got "
            f"{file}, whose contents differ from that run's (BLAKE2b "
            f"{str(recorded['data_fingerprint'])[:12]}... then, {str(given)[:12]}... now): a "
            "resumed run goes on with the same data (a moved folder is the same data); "
            "start a new run (no --resume) to train on other data")


def _check_resume_body(body, saved: dict, args) -> None:
    """Refuse a checkpoint trained with another body than ``--body`` (``--smpl-path``) gives.

    The checkpoint records the body it trained with (kind, sizes, a fingerprint of its
    values): another one is refused even when the regressor's shapes fit (another
    gender of SMPL, the synthetic body for a real one). A checkpoint of an earlier
    version, which records none, is not checked (with a warning).

    Raises:
        ValueError: naming ``--body`` (and ``--smpl-path``) and ``--resume``.
    """
    mismatch = _body_mismatch(saved, body, warn=False)  # Lightning's loading warns
    if mismatch is None:
        return
    given = f"--body {args.body}" + (f" --smpl-path {args.smpl_path}"
                                     if args.body == "smpl" else "")
    raise ValueError(f"--body: expected the body the run that wrote --resume {args.resume} "
                     f"trained with ({mismatch[0]}), got {given} ({mismatch[1]}); resume with "
                     "that run's --body (and --smpl-path, the same model file)")


def _check_resume_regressor(module: TexturePoseModule, saved: dict, args) -> None:
    """Refuse a checkpoint whose regressor does not fit this run's (another body, ...).

    Raises:
        ValueError: naming ``--resume``, ``--regressor`` and ``--body``.
    """
    own = {f"regressor.{k}": tuple(v.shape) for k, v in module.regressor.state_dict().items()}
    held = {k: tuple(v.shape) for k, v in saved["state_dict"].items()
            if k.startswith("regressor.")}
    if own == held:
        return
    missing, extra = sorted(set(own) - set(held)), sorted(set(held) - set(own))
    shapes = [k for k in sorted(set(own) & set(held)) if own[k] != held[k]]
    if shapes:
        what = (f"{shapes[0]} is {list(held[shapes[0]])} there, {list(own[shapes[0]])} "
                "here")
    else:
        what = (f"{len(missing)} weight(s) missing, {len(extra)} unexpected "
                f"(e.g. {(missing or extra)[0]})")
    raise ValueError(f"--resume: expected a checkpoint of this run's regressor (--regressor "
                     f"{args.regressor}, --body {args.body}), got {args.resume}, whose regressor "
                     f"differs ({what}); resume with the options of the run that wrote it")


def _last_checkpoint(out: Path) -> Path | None:
    """The newest checkpoint in ``out/checkpoints`` (``None`` when there is none)."""
    folder = out / "checkpoints"
    saved = [p for p in folder.glob("*.ckpt") if p.is_file()] if folder.is_dir() else []
    return max(saved, key=lambda p: (p.stat().st_mtime_ns, p.name == "last.ckpt"),
               default=None)


def _run_folder(checkpoint: str) -> Path | None:
    """The output folder a checkpoint of ``train`` is in (``OUT/checkpoints/X.ckpt``)."""
    parent = Path(os.path.abspath(checkpoint)).parent
    return parent.parent if parent.name == "checkpoints" else None


def _check_output(out: Path, resume: str | None, saved: dict | None = None) -> None:
    """Refuse an ``--out`` that is a file, or a non-empty folder not the resumed run's.

    ``--out`` is a new or empty folder, or, with ``--resume``, the folder of the run the
    checkpoint belongs to (``--resume OUT/checkpoints/last.ckpt``), as long as it holds
    no checkpoint of more updates than ``saved`` (the ``--resume`` checkpoint, read):
    going on from an older one there would mix two branches of the run. A folder that
    another running ``train`` has claimed
    (:func:`~kornia_tpose.training.commands.run_lock.claim_output`) is refused; the
    lock a killed run left is not counted.

    Raises:
        ValueError: naming ``--out`` (and, when it holds checkpoints, how to resume), or
            ``--resume`` and ``--out`` for an older checkpoint of the run in ``--out``.
    """
    if not (out.exists() or out.is_symlink()):
        return
    if not out.is_dir():
        raise ValueError(f"--out: expected a folder, got {out}, which is "
                         f"{'a broken link' if out.is_symlink() else 'a file'}")
    if not ddp_child():
        holder = lock_holder(out / LOCK_NAME)
        if holder is not None:
            raise in_use(out, holder)
    entries = sorted(p.name + ("/" if p.is_dir() else "") for p in out.iterdir()
                     if p.name != LOCK_NAME)
    if not entries:
        return
    own = _run_folder(resume) if resume else None
    if own is not None and own.resolve() == out.resolve():
        if saved is not None:
            _check_newest(out, resume, saved)
        return
    shown = ", ".join(entries[:5]) + (f" and {len(entries) - 5} more" if len(entries) > 5
                                       else "")
    last = _last_checkpoint(out)
    hint = f", or --resume {last} to go on with the run there" if last is not None else ""
    expected = "a new or empty folder"
    if resume:
        expected = (f"the folder of the run --resume {resume} belongs to"
                    + (f" ({own})" if own is not None else "") + ", or a new or empty one")
    raise ValueError(f"--out: expected {expected}, got {out}, which holds {shown}; choose "
                     f"another --out{hint}")


_CHECKPOINT_NAME = re.compile(r"^epoch=\d+-(updates|step)=(\d+)(?:-v\d+)?\.ckpt$")


def _check_newest(out: Path, resume: str, saved: dict) -> None:
    """Refuse ``--resume`` into its run's folder when a checkpoint there has more updates.

    A checkpoint's updates come from its name (``epoch=E-updates=U``, or the earlier
    ``epoch=E-step=S``), else (``last.ckpt``) from the file; an unreadable one is not
    counted.

    Raises:
        ValueError: naming ``--resume``, ``--out`` and the newer checkpoints.
    """
    done = _checkpoint_updates(saved)
    per_update = max(1, int(saved["global_step"]) // done) if done else 1
    resumed = Path(resume).resolve()
    newer = []
    for path in sorted((out / "checkpoints").glob("*.ckpt")):
        if not path.is_file() or path.resolve() == resumed:
            continue
        match = _CHECKPOINT_NAME.match(path.name)
        if match is not None:
            count = int(match[2]) // (per_update if match[1] == "step" else 1)
        else:
            try:
                held = torch.load(path, map_location="cpu", weights_only=True, mmap=True)
                count = _checkpoint_updates(held)
            except Exception:  # damaged, not a checkpoint: not one to resume either
                continue
        if count > done:
            newer.append((count, path.name == "last.ckpt", path))
    if not newer:
        return
    newer.sort(key=lambda item: (item[0], item[1]))
    newest = newer[-1][2]
    shown = ", ".join(f"{p.name} ({n} updates)" for n, _, p in newer[:4]) + (
        f" and {len(newer) - 4} more" if len(newer) > 4 else "")
    raise ValueError(
        f"--resume: expected the newest checkpoint of the run in --out {out}, got "
        f"{resume} ({done} updates), and {out / 'checkpoints'} holds newer ones: {shown}; "
        "going on there from the older one would mix two branches of the run (and "
        f"overwrite last.ckpt with it): go on with the newest (--resume {newest}), or "
        f"branch from {resume} into another --out (a new folder)")


def _new_top(out: Path) -> Path | None:
    """The outermost folder of ``out``'s path that does not exist yet (``None``: all do)."""
    path, top = Path(os.path.abspath(out)), None
    while not (path.exists() or path.is_symlink()):
        path, top = path.parent, path
    return top


def _undo_outputs(out: Path, top: Path | None, was_empty: bool) -> None:
    """Remove what a failed run without checkpoints wrote (its CSV log): nothing else.

    ``top``: the outermost folder the run created, removed with ``out`` as long as the
    folders between them hold nothing else (else ``out`` alone goes); for an ``out``
    that was empty when the run started, its contents.
    """
    if top is not None:
        if not top.is_dir():  # the run stopped before writing anything
            return
        out = Path(os.path.abspath(out))
        while top != out and [p.name for p in top.iterdir()] != [out.relative_to(top).parts[0]]:
            top = top / out.relative_to(top).parts[0]  # something else came in there
        shutil.rmtree(top, ignore_errors=True)
    elif was_empty and out.is_dir():
        for entry in out.iterdir():
            if entry.is_dir() and not entry.is_symlink():
                shutil.rmtree(entry, ignore_errors=True)
            else:
                entry.unlink(missing_ok=True)


def _diverged(module: TexturePoseModule, error: BaseException) -> bool:
    """Whether ``error`` is the training going non-finite (the data are checked finite).

    The weights are non-finite, or a layer refused the non-finite values that weights
    grown too large gave (:func:`~kornia_tpose.core.check.check_finite`).
    """
    if not isinstance(error, Exception):
        return False
    if isinstance(error, ValueCheckError) and "expected finite values" in str(error):
        return True
    return any(not bool(torch.isfinite(p).all()) for p in module.parameters()
               if p.is_floating_point())


class _Interruption(pl.Callback):
    """Keeps the ``KeyboardInterrupt`` (Ctrl-C, or SIGTERM's ``Terminated``) Lightning catches.

    Lightning turns it into ``sys.exit(1)`` after its clean-ups; ``run_train`` raises it
    again, with a message naming the last checkpoint.
    """

    def __init__(self) -> None:
        self.interrupt: KeyboardInterrupt | None = None

    def on_exception(self, trainer, pl_module, exception: BaseException) -> None:
        if isinstance(exception, KeyboardInterrupt):
            self.interrupt = exception
