"""The paper's training protocol on the synthetic benchmark: (a), (b), (c) by training.

TexturePose (paper Tables 1 and 5) trains one regressor three ways on the same data,
model and budget and evaluates it on held-out people:

* **(a)** 2D keypoints + the adversarial prior;
* **(b)** the same + texture and shape consistency within groups (the frames of a
  clip, or the calibrated views of an instant, which add mesh consistency with the
  views' extrinsics);
* **(c)** 3D supervision (every training sample's 3D joints), the reference.

:func:`run_protocol` does that with
:class:`~kornia_tpose.training.lightning.module.TexturePoseModule` and Lightning's ``Trainer``
on :func:`~kornia_tpose.training.synthetic.benchmark.make_synthetic_benchmark` data:
training subjects for training, other subjects (other shapes, clothes and motions)
for the evaluation. The regressor is a
:class:`~kornia_tpose.models.KeypointRegressor` (a keypoint lifter on HMR's iterative
head) by default, which trains on a CPU in minutes; an image regressor
(``regressor="image"``: :class:`~kornia_tpose.models.PoseRegressor` on the small
convolutional backbone) is the paper's architecture but needs far more steps than a
CPU budget allows. ``python -m benchmarks.table1`` runs it and writes the tables.
"""

from __future__ import annotations

import statistics
import time
import warnings
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace

import pytorch_lightning as pl
import torch

from kornia_tpose.core.check import check_choice
from kornia_tpose.losses.composite import LossWeights
from kornia_tpose.metrics.mpjpe import mpjpe, pa_mpjpe
from kornia_tpose.models import (
    KeypointRegressor,
    PoseRegressor,
    PoseShapeDiscriminator,
    SmallConvBackbone,
)
from kornia_tpose.texture.mapper import TextureMapper
from kornia_tpose.texture.obj import UVLayout
from kornia_tpose.training.data.dataset import SampleListDataset, collate_samples
from kornia_tpose.training.data.sampler import GroupBatchSampler
from kornia_tpose.training.lightning.module import TexturePoseConfig, TexturePoseModule
from kornia_tpose.training.placement import on_device
from kornia_tpose.training.prior.real_poses import RealPoseSampler
from kornia_tpose.training.synthetic.benchmark import SyntheticConfig, make_synthetic_benchmark
from kornia_tpose.training.synthetic.motion import real_pose_pool

__all__ = [
    "PROTOCOL_RUNS", "ProtocolConfig", "evaluate_module", "gap_closed", "group_loader",
    "make_mapper", "make_real_poses", "make_regressor", "run_protocol", "train_module",
]

#: The labels of the three runs.
PROTOCOL_RUNS = {
    "a": "2D keypoints + GAN prior",
    "b": "2D keypoints + GAN prior + texture (+ shape, + mesh for views) consistency",
    "c": "3D supervision",
}


@dataclass
class ProtocolConfig:
    """Settings of :func:`run_protocol` (the defaults are the monocular protocol's).

    Attributes:
        data: the benchmark of each seed (its ``seed`` is offset by 1000 per seed);
            ``views > 1`` with ``grouping="instant"`` is the multi-view protocol.
        grouping: ``"clip"`` (the frames of a clip form a group) or ``"instant"``
            (the views of a frame).
        seeds: the number of seeds (data, initialisation and batches change).
        steps: optimiser steps of every run.
        groups_per_batch: whole groups per batch.
        lr: Adam learning rate of the regressor (and of the discriminator).
        regressor: ``"keypoints"`` (:class:`~kornia_tpose.models.KeypointRegressor`)
            or ``"image"`` (:class:`~kornia_tpose.models.PoseRegressor` on
            :class:`~kornia_tpose.models.SmallConvBackbone`).
        texture_resolution: side of the texture maps of the texture term.
        texture_blur: Gaussian blur (sigma, pixels) of the images the texture term
            samples (``texture_blur`` of
            :class:`~kornia_tpose.training.lightning.module.TexturePoseConfig`).
        texture_start: the regressor update from which the texture term counts.
        real_poses: size of the pool of real poses of the adversarial prior.
        weights: the loss weights of each run; ``"b"`` gets mesh consistency only
            with ``grouping="instant"`` (its ``mesh`` weight is ignored for clips).
        runs: which of ``"a"``, ``"b"``, ``"c"`` to run.

    Raises:
        ValueError: naming the field: a ``grouping`` other than ``"clip"`` and
            ``"instant"``, a ``regressor`` other than ``"keypoints"`` and ``"image"``,
            ``grouping="instant"`` with fewer than 2 ``data.views``, a ``seeds``,
            ``steps`` or ``groups_per_batch`` below 1, or ``runs`` empty or naming
            another run than ``"a"``, ``"b"`` and ``"c"``.
    """

    data: SyntheticConfig = field(default_factory=lambda: SyntheticConfig(
        train_subjects=32, test_subjects=4, clips_per_subject=4, frames_per_clip=5,
        image_size=64, texture_resolution=128))
    grouping: str = "clip"
    seeds: int = 3
    steps: int = 1000
    groups_per_batch: int = 4
    lr: float = 1e-3
    regressor: str = "keypoints"
    texture_resolution: int = 64
    texture_blur: float = 0.0
    texture_start: int = 0
    real_poses: int = 2000
    weights: dict[str, LossWeights] = field(default_factory=lambda: {
        "a": LossWeights(adversarial=0.01, betas_norm=1e-3),
        "b": LossWeights(adversarial=0.01, texture=1.0, shape=0.1, mesh=1.0, betas_norm=1e-3),
        "c": LossWeights(adversarial=0.01, joints3d=10.0, betas_norm=1e-3),
    })
    runs: tuple[str, ...] = ("a", "b", "c")

    def __post_init__(self) -> None:
        check_choice(self.grouping, ("clip", "instant"), "grouping")
        check_choice(self.regressor, ("keypoints", "image"), "regressor")
        if self.grouping == "instant" and self.data.views < 2:
            raise ValueError("data.views: the multi-view protocol (grouping='instant') needs "
                             f">= 2 views, got {self.data.views}")
        for name, value in (("seeds", self.seeds), ("steps", self.steps),
                            ("groups_per_batch", self.groups_per_batch)):
            if value < 1:
                raise ValueError(f"{name}: expected >= 1, got {value}")
        unknown = [r for r in self.runs if r not in PROTOCOL_RUNS]
        if unknown or not self.runs:
            raise ValueError(f"runs: expected some of {list(PROTOCOL_RUNS)}, got {self.runs}")


def gap_closed(a: float, b: float, c: float) -> float:
    """The share of the (a)-(c) gap that (b) closes: ``(a - b) / (a - c)``.

    Args:
        a: the error of run (a) (keypoints and prior).
        b: the error of run (b) (with the consistency terms).
        c: the error of run (c) (3D supervision).

    Returns:
        The share, NaN when ``a == c`` (no gap).

    Example:
        >>> gap_closed(60.0, 50.0, 40.0)
        0.5
    """
    return (a - b) / (a - c) if a != c else float("nan")


def make_regressor(kind: str, body) -> tuple[torch.nn.Module, tuple[str, ...]]:
    """The regressor of ``kind`` for ``body`` and its ``regressor_inputs``.

    ``"keypoints"``: a :class:`~kornia_tpose.models.KeypointRegressor` over the body's
    joints; ``"image"``: a :class:`~kornia_tpose.models.PoseRegressor` on
    :class:`~kornia_tpose.models.SmallConvBackbone`.

    Args:
        kind: ``"keypoints"`` or ``"image"`` (``kornia-tpose train --regressor``).
        body: the body model (its ``num_joints`` and ``num_betas``).

    Returns:
        The regressor and the ``regressor_inputs`` it takes (of
        :class:`~kornia_tpose.training.lightning.config.TexturePoseConfig`).

    Raises:
        ValueError: naming ``regressor``, on a ``kind`` other than ``"keypoints"`` and
            ``"image"``.
    """
    check_choice(kind, ("keypoints", "image"), "regressor")
    if kind == "keypoints":
        net = KeypointRegressor(body.num_joints, num_joints=body.num_joints,
                                num_betas=body.num_betas)
        return net, ("keypoints", "keypoint_confidence")
    net = PoseRegressor(SmallConvBackbone(feature_dim=256), hidden=512,
                        num_joints=body.num_joints, num_betas=body.num_betas)
    return net, ("images",)


def make_mapper(body, layout: UVLayout, resolution: int = 64) -> TextureMapper:
    """The :class:`~kornia_tpose.texture.TextureMapper` of ``body`` on the UV map ``layout``.

    ``kornia-tpose train``'s mapper (its texture maps are ``64 x 64``): give it again,
    built from the same body and layout, to load one of its checkpoints with
    :meth:`~kornia_tpose.training.lightning.module.TexturePoseModule.load_from_checkpoint`.

    Args:
        body: the body model (its ``faces``).
        layout: its :class:`~kornia_tpose.texture.obj.UVLayout`, the second value
            :func:`~kornia_tpose.training.bodies.load_body` returns.
        resolution: the texture maps' size in texels.

    Returns:
        The mapper, on the CPU.

    Raises:
        TypeError: ``layout`` is not a ``UVLayout``.
        ShapeError: the body has another number of faces than the layout
            (:meth:`~kornia_tpose.texture.atlas.UVAtlas.check_faces`).
    """
    if not isinstance(layout, UVLayout):
        raise TypeError(f"layout: expected a UVLayout (load_body's second value, or "
                        f"kornia_tpose.texture.obj.load_uv_obj(path)), got "
                        f"{type(layout).__name__}")
    return TextureMapper.from_layout(layout, resolution, faces=body.faces)


def make_real_poses(body, seed: int = 0) -> RealPoseSampler:
    """``kornia-tpose train``'s pool of real poses for the adversarial prior.

    ``kornia_tpose.training.synthetic.motion.real_pose_pool`` with its defaults
    (2000 poses, betas of standard deviation 0.8, the synthetic benchmark's) for the
    body's betas; ``seed`` is the run's ``--seed`` (``results.json`` holds it). Give it
    again, with that seed, to load one of the command's checkpoints to go on training
    with :meth:`~kornia_tpose.training.lightning.module.TexturePoseModule.load_from_checkpoint`.

    Args:
        body: the body model (its ``num_betas``).
        seed: the run's seed (the pool draws from ``10_000 + seed``).

    Returns:
        A :class:`~kornia_tpose.training.prior.real_poses.RealPoseSampler`, on the CPU.
    """
    return real_pose_pool(int(body.num_betas), seed=seed)


def group_loader(samples: list, groups_per_batch: int, seed: int) -> torch.utils.data.DataLoader:
    """The protocol's training loader: whole groups of ``samples``, shuffled per epoch.

    Batches of ``groups_per_batch`` whole groups (every frame of each) from a
    :class:`~kornia_tpose.training.data.sampler.GroupBatchSampler` seeded with ``seed``;
    the last incomplete batch of an epoch is dropped.

    Args:
        samples: the :class:`~kornia_tpose.training.data.dataset.PoseSample` to train on.
        groups_per_batch: whole groups per batch.
        seed: the sampler's seed.

    Returns:
        The data loader, collating with
        :func:`~kornia_tpose.training.data.dataset.collate_samples`.

    Raises:
        ValueError: naming the argument, on a ``groups_per_batch`` below 1, or no
            sample (naming ``groups``), from the sampler.
        TypeError: naming ``groups[i]``, on a sample whose group is neither an integer
            nor a string.
    """
    frames = [s.frame for s in samples]
    sampler = GroupBatchSampler([s.group for s in samples], frames, frames_per_group=None,
                                groups_per_batch=groups_per_batch, seed=seed, drop_last=True)
    return torch.utils.data.DataLoader(SampleListDataset(samples), batch_sampler=sampler,
                                       collate_fn=collate_samples)


def train_module(module: TexturePoseModule, loader: torch.utils.data.DataLoader, steps: int,
                 device: torch.device, progress: bool = False) -> float:
    """Train ``module`` for ``steps`` regressor updates as the protocol does; returns seconds.

    One device, no logger, checkpoints or validation loop (the protocol evaluates once,
    after training).

    Args:
        module: the module to train.
        loader: its training loader (:func:`group_loader`).
        steps: the regressor updates to make.
        device: where it trains (its type picks Lightning's accelerator).
        progress: show Lightning's progress bar.

    Returns:
        The training's wall-clock time, seconds.
    """
    trainer = pl.Trainer(
        max_epochs=-1, max_steps=module.trainer_steps(steps), logger=False,
        enable_checkpointing=False, enable_model_summary=False,
        enable_progress_bar=progress, accelerator=device.type, devices=1,
        num_sanity_val_steps=0,
    )
    start = time.perf_counter()
    with warnings.catch_warnings():
        # the protocol evaluates once, after training: no validation loop by design; the
        # body model is a fixed function, kept in eval mode
        warnings.filterwarnings("ignore", message=".*validation_step.*val_dataloader")
        warnings.filterwarnings("ignore", message=".*module\\(s\\) in eval mode")
        trainer.fit(module, train_dataloaders=loader)
    return time.perf_counter() - start


def evaluate_module(module: TexturePoseModule, body, data, grouping: str,
                    device: torch.device) -> dict[str, float]:
    """MPJPE and PA-MPJPE (mm) of ``module``'s predictions on ``data``'s test images.

    The joints are ``body``'s (pass the body model itself when the module's body adds
    outputs of its own).

    Args:
        module: the trained module; its regressor's output is read by
            :meth:`~kornia_tpose.training.lightning.module.TexturePoseModule.body_parameters`
            (``config.output``'s layout: the protocol's regressors' native
            :class:`~kornia_tpose.models.RegressorOutput`, or any other declared).
        body: the body model the joints are posed with.
        data: the :class:`~kornia_tpose.training.synthetic.benchmark.SyntheticBenchmark`.
        grouping: ``"clip"`` or ``"instant"``.
        device: where the predictions run (the module is moved there).

    Returns:
        ``{"mpjpe", "pa_mpjpe"}`` in millimetres, MPJPE centred on joint 0.

    Raises:
        ValueError: naming ``grouping``, on one other than ``"clip"`` and
            ``"instant"``; naming ``batch``, when the test samples lack the regressor's
            inputs.
        RegressorOutputError: the regressor's output does not hold what
            ``module.config.output`` says.
    """
    test = data.indices("test")
    batch = collate_samples(data.samples(test, grouping=grouping, labels="3d"))
    module = module.to(device).eval()
    with torch.no_grad():
        batch = batch.to(device)
        params = module.body_parameters(module.predict(batch))  # config.output's layout
        joints = on_device(body, device)(**params.body_kwargs()).joints
    return {"mpjpe": float(mpjpe(joints, batch.joints3d, root=0)),
            "pa_mpjpe": float(pa_mpjpe(joints, batch.joints3d))}


def _train_one(body, mapper, data, config: ProtocolConfig, run: str, seed: int,
               device: torch.device, progress: bool):
    weights = config.weights[run]
    if config.grouping == "clip":
        weights = replace(weights, mesh=0.0)
    labels = "3d" if run == "c" else "keypoints"
    samples = data.samples(data.indices("train"), grouping=config.grouping, labels=labels)
    loader = group_loader(samples, config.groups_per_batch, seed)
    pl.seed_everything(seed, workers=False, verbose=False)
    net, inputs = make_regressor(config.regressor, body)
    real = real_pose_pool(body.num_betas, config.real_poses, seed, data.config.beta_std)
    module = TexturePoseModule(
        net, body, mapper=mapper if weights.texture > 0 else None,
        discriminator=PoseShapeDiscriminator(body.num_joints - 1, body.num_betas)
        if weights.adversarial > 0 else None,
        real_poses=real if weights.adversarial > 0 else None,
        config=TexturePoseConfig(weights=weights, lr=config.lr,
                                 discriminator_lr=config.lr, regressor_inputs=inputs,
                                 texture_blur=config.texture_blur,
                                 texture_start=config.texture_start),
    )
    seconds = train_module(module, loader, config.steps, device, progress)
    scores = evaluate_module(module, module.body, data, config.grouping, device)
    return {**scores, "seconds": seconds, "steps": module.regressor_updates}


def run_protocol(
    body, layout: UVLayout, config: ProtocolConfig | None = None, *,
    device: str | torch.device = "cpu", progress: bool = False,
    log: Callable[[str], None] | None = None,
) -> dict:
    """Train and evaluate the runs of ``config`` over its seeds.

    Args:
        body: the body model (left where it is: the data are made with a CPU copy, the
            training runs on a copy on ``device``).
        layout: its :class:`~kornia_tpose.texture.obj.UVLayout`.
        config: the protocol; :class:`ProtocolConfig` defaults when ``None``.
        device: where the runs train.
        progress: show Lightning's progress bars.
        log: called with one line per seed and run (its scores), or ``None``.

    Returns:
        A dict with ``"config"``; ``"runs"``, per run its ``"label"`` and, one value
        per seed, ``"mpjpe"``, ``"pa_mpjpe"`` (millimetres), ``"seconds"`` and
        ``"steps"`` (the regressor updates made); and ``"summary"``: per run the mean
        PA-MPJPE, the share of the (a)-(c) gap (b) closes and whether (b) beats (a)
        on every seed.

    Raises:
        TypeError: naming ``layout``, when it is not a ``UVLayout``.
        ShapeError: when the body has another number of faces than ``layout`` (see
            :func:`make_mapper`).
    """
    config = ProtocolConfig() if config is None else config
    device = torch.device(device)
    mapper = make_mapper(body, layout, config.texture_resolution).to(device)
    # data made with a CPU body, training on the device; the caller's body stays put
    cpu_body, body = on_device(body, "cpu"), on_device(body, device)
    results = {run: {"label": PROTOCOL_RUNS[run], "mpjpe": [], "pa_mpjpe": [], "seconds": [],
                     "steps": []} for run in config.runs}
    for seed in range(config.seeds):
        data = make_synthetic_benchmark(replace(config.data, seed=config.data.seed + 1000 * seed),
                                        cpu_body, layout)
        for run in config.runs:
            scores = _train_one(body, mapper, data, config, run, seed, device, progress)
            for key in ("mpjpe", "pa_mpjpe", "seconds", "steps"):
                results[run][key].append(scores[key])
            if log is not None:
                log(f"seed {seed} run ({run}): MPJPE {scores['mpjpe']:.1f} mm, PA-MPJPE "
                    f"{scores['pa_mpjpe']:.1f} mm ({scores['seconds']:.0f} s)")
    summary = {run: statistics.fmean(r["pa_mpjpe"]) for run, r in results.items()}
    out = {"config": _as_dict(config), "runs": results, "summary": {"pa_mpjpe": summary}}
    if all(r in results for r in "abc"):
        a, b = results["a"]["pa_mpjpe"], results["b"]["pa_mpjpe"]
        out["summary"]["gap_closed"] = gap_closed(summary["a"], summary["b"], summary["c"])
        out["summary"]["b_beats_a_every_seed"] = all(x < y for x, y in zip(b, a, strict=True))
    return out


def _as_dict(config: ProtocolConfig) -> dict:
    data = asdict(config)
    data["weights"] = {k: asdict(v) for k, v in config.weights.items()}
    return data
