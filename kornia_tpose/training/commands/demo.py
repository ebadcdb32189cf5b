"""``kornia-tpose demo`` and ``kornia-tpose fit``: the paper's Table 1 ablation, offline.

The demo renders held-out synthetic subjects performing short clips (monocular
video, the person turning; :mod:`~kornia_tpose.training.synthetic.benchmark`) and fits
per-frame body parameters (:func:`~kornia_tpose.training.fitting.fit.fit_frames`) three
ways, with the same body model, data, initialisation and step budget:

* (a) 2D keypoints + adversarial prior (a discriminator learning from an
  independent pool of procedurally generated poses);
* (b) the same + texture consistency and shape consistency within each clip, and the
  silhouette term (the projected body inside the person masks and covering them);
* (c) full 3D supervision (3D joints), the reference.

It reports MPJPE and PA-MPJPE (reconstruction error) in millimetres over the 24 body
joints, pelvis-centred, as mean and spread over seeds (each seed draws new subjects,
clips and real poses), and writes ``results.json``, loss curves, mesh overlays and
texture maps to the output folder. See ``docs/demo.rst``.

The output folder is handled as ``kornia-tpose fit`` handles its own
(:mod:`~kornia_tpose.training.commands.output`): a new or empty ``--out``, or with
``--overwrite`` one holding only an earlier demo's outputs
(:data:`~kornia_tpose.training.commands.output.DEMO_OUTPUTS`); the options are checked
before any run; the outputs are written at the end, all at once (staged in a temporary
folder, then moved in; an existing ``--out`` stays the same folder), so that a failure
or an interruption (Ctrl-C, SIGTERM) writes nothing and leaves the previous outputs as
they were. ``results.json`` is strict JSON
(a non-finite number is written ``null``).
"""

from __future__ import annotations

import json
import math
import platform
import shutil
import statistics
import sys
import tempfile
import time
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import torch
from tqdm import tqdm

from kornia_tpose.core.check import check_choice, check_positive
from kornia_tpose.geometry.camera import WeakPerspectiveCamera
from kornia_tpose.losses.composite import LossWeights
from kornia_tpose.metrics.mpjpe import mpjpe, pa_mpjpe
from kornia_tpose.render.io import encode_image, image_to_uint8, save_image
from kornia_tpose.render.rasterize import rasterize
from kornia_tpose.texture.mapper import TextureMapper
from kornia_tpose.texture.obj import UVLayout
from kornia_tpose.training.bodies import load_body as load_body  # moved; importable here
from kornia_tpose.training.commands.figures import (
    draw_loss_curves,
    figure_to_image,
    overlays_figure,
    require_matplotlib,
    texture_maps_figure,
)
from kornia_tpose.training.commands.output import (
    DEMO_OUTPUTS,
    check_output,
    check_writable,
    option_names,
    write_outputs,
)
from kornia_tpose.training.data.folder import load_folder
from kornia_tpose.training.fitting.fit import FitConfig, fit_frames
from kornia_tpose.training.placement import on_device
from kornia_tpose.training.synthetic.benchmark import SyntheticConfig, make_synthetic_benchmark
from kornia_tpose.training.synthetic.motion import real_pose_pool

# load_body moved to kornia_tpose.training.bodies; importable here as before.
__all__ = [
    "BODY_OPTIONS", "MULTIVIEW_RUNS", "MULTIVIEW_TEXTURE_START", "QUICK_WARNING", "RUNS",
    "DemoConfig", "body_options", "format_results", "multiview_config", "run_ablation",
    "run_demo",
]

#: The three rows of the ablation, each a label and loss weights. (b)'s silhouette term
#: (weight 1) keeps texture consistency from being lowered by hiding a wrong limb; it
#: was chosen on the validation seeds (docs: the demo page, measurement 6), where (b)
#: with it beat (a) on every seed and (a) with it alone did not move.
#: A label that ends in ``" + silhouettes"`` loses it where the term is off (no masks).
RUNS: dict[str, tuple[str, LossWeights]] = {
    "a": ("2D keypoints + GAN prior", LossWeights(adversarial=0.01, betas_norm=1e-3)),
    "b": ("2D keypoints + GAN prior + texture (+ shape) consistency + silhouettes",
          LossWeights(adversarial=0.01, texture=1.0, shape=0.1, betas_norm=1e-3,
                      silhouette=1.0)),
    "c": ("3D ground truth", LossWeights(adversarial=0.01, joints3d=10.0, betas_norm=1e-3)),
}

#: The multi-view rows (paper Table 5), where (b) also compares the posed meshes of the
#: calibrated views of an instant (mesh consistency with the views' extrinsics). The
#: texture weight 0.3 and the silhouette weight 0.1 were chosen on the validation seeds
#: (docs: the demo page).
MULTIVIEW_RUNS: dict[str, tuple[str, LossWeights]] = {
    "a": RUNS["a"],
    "b": ("2D keypoints + GAN prior + texture, shape and mesh consistency across views "
          "+ silhouettes",
          LossWeights(adversarial=0.01, texture=0.3, shape=0.1, mesh=1.0, betas_norm=1e-3,
                      silhouette=0.1)),
    "c": RUNS["c"],
}


#: The end of the labels of the runs with the silhouette term.
_SILHOUETTES = " + silhouettes"


#: The multi-view fits count the texture term from this share of their steps on (the
#: keypoint, prior and mesh terms run alone before): chosen on the validation seeds,
#: where it gave (b) 52.1 mm against 53.9 from the start (docs: the demo page).
MULTIVIEW_TEXTURE_START = 0.5


@dataclass
class DemoConfig:
    """Settings of :func:`run_ablation` (the defaults are the demo's).

    Attributes:
        data: the held-out benchmark (its ``seed`` is offset per demo seed).
        fit: the fitting settings shared by the runs (weights come from :data:`RUNS`).
        seeds: the number of seeds.
        texture_resolution: resolution of the texture maps of the texture term.
        real_poses: size of the pool of real poses of the adversarial prior.
        runs: which rows of :data:`RUNS` to run.
        grouping: ``"clip"`` (monocular video: the frames of a clip are compared) or
            ``"instant"`` (multi-view: the views of a frame; needs ``data.views > 1``).
        person_masks: give the texture term the person masks, so that texels seen
            outside the person are not visible (paper §3.6), and the silhouette term
            its targets; without them the silhouette term is off.
        rows: the label and weights of each run (:data:`RUNS`, or
            :data:`MULTIVIEW_RUNS` for the multi-view ablation).

    Raises:
        TypeError: naming ``DemoConfig.<field>``, on a ``data`` that is not a
            :class:`~kornia_tpose.training.synthetic.benchmark.SyntheticConfig`, a
            ``fit`` that is not a :class:`~kornia_tpose.training.fitting.fit.FitConfig`,
            ``rows`` that are not a mapping, ``runs`` that are not a sequence of names or
            a ``person_masks`` that is not a bool.
        ValueError: naming ``DemoConfig.<field>``, on a ``seeds``, ``texture_resolution``
            or ``real_poses`` that is not an integer >= 1 (a Python or numpy integer,
            not a bool), ``runs`` empty or naming a run that ``rows`` lacks, and a
            ``grouping`` other than ``"clip"`` and ``"instant"``. Checked at
            construction (and by ``dataclasses.replace``), not when a field is set
            afterwards.
    """

    data: SyntheticConfig = field(default_factory=lambda: SyntheticConfig(
        train_subjects=0, test_subjects=2, clips_per_subject=2, frames_per_clip=5,
        image_size=64, texture_resolution=128))
    fit: FitConfig = field(default_factory=lambda: FitConfig(steps=100))
    seeds: int = 3
    texture_resolution: int = 64
    real_poses: int = 2000
    runs: tuple[str, ...] = ("a", "b", "c")
    grouping: str = "clip"
    person_masks: bool = True
    rows: dict[str, tuple[str, LossWeights]] = field(default_factory=lambda: dict(RUNS))

    def __post_init__(self) -> None:
        for name, kind in (("data", SyntheticConfig), ("fit", FitConfig)):
            value = getattr(self, name)
            if not isinstance(value, kind):
                raise TypeError(f"DemoConfig.{name}: expected a {kind.__name__}, got "
                                f"{type(value).__name__}")
        for name in ("seeds", "texture_resolution", "real_poses"):
            check_positive(getattr(self, name), f"DemoConfig.{name}", "an integer >= 1",
                           integer=True)
        if not isinstance(self.rows, Mapping):
            raise TypeError(f"DemoConfig.rows: expected a mapping of run names to (label, "
                            f"LossWeights), got {type(self.rows).__name__}")
        if isinstance(self.runs, str) or not isinstance(self.runs, (tuple, list)):
            raise TypeError(f"DemoConfig.runs: expected a tuple of run names among "
                            f"{sorted(self.rows)}, got {self.runs!r}")
        unknown = [run for run in self.runs if run not in self.rows]
        if not self.runs or unknown:
            raise ValueError(f"DemoConfig.runs: expected one or more run names among "
                             f"{sorted(self.rows)}, got {self.runs!r}")
        check_choice(self.grouping, ("clip", "instant"), "DemoConfig.grouping")
        if not isinstance(self.person_masks, bool):
            raise TypeError(f"DemoConfig.person_masks: expected a bool, got "
                            f"{self.person_masks!r}")


def multiview_config(seeds: int = 3) -> DemoConfig:
    """The multi-view ablation: 4 calibrated views 90 degrees apart, grouped by instant.

    Args:
        seeds: the number of seeds (``DemoConfig.seeds``), an integer >= 1.

    Returns:
        The :class:`DemoConfig` of the multi-view rows (:data:`MULTIVIEW_RUNS`), the
        texture term counted from :data:`MULTIVIEW_TEXTURE_START` of the steps on.

    Raises:
        ValueError: naming ``DemoConfig.seeds``, when ``seeds`` is not an integer >= 1.
    """
    check_positive(seeds, "DemoConfig.seeds", "an integer >= 1", integer=True)
    data = SyntheticConfig(train_subjects=0, test_subjects=2, clips_per_subject=2,
                           frames_per_clip=5, views=4, image_size=64, texture_resolution=128)
    return DemoConfig(data=data, seeds=seeds, grouping="instant", rows=dict(MULTIVIEW_RUNS),
                      fit=FitConfig(steps=100,
                                    texture_start=round(MULTIVIEW_TEXTURE_START * 100)))


#: :func:`~kornia_tpose.training.bodies.load_body`'s arguments and the commands' options
#: for them: under :func:`body_options`, its errors name the options.
BODY_OPTIONS = {"kind": "--body", "smpl_path": "--smpl-path", "uv_obj": "--uv-obj"}


@contextmanager
def body_options() -> Iterator[None]:
    """Within the block, ``load_body``'s errors name the commands' options.

    :func:`~kornia_tpose.training.bodies.load_body`'s arguments become the options of
    :data:`BODY_OPTIONS`; ``kornia-tpose demo``, ``fit`` and ``train`` load their body under it.

    Raises:
        ValueError: an error of the block whose message starts with one of
            ``load_body``'s arguments (``"smpl_path: ..."``), again, starting with
            the option (``"--smpl-path: ..."``); see
            :func:`~kornia_tpose.training.commands.output.option_names`.
        ImportError: an ``ImportError`` of the block that starts with ``"kind: "``,
            again, starting with ``"--body: "``.

    Example:
        >>> with body_options():
        ...     load_body("smpl", smpl_path=None, uv_obj=None)  # doctest: +ELLIPSIS
        Traceback (most recent call last):
            ...
        ValueError: --smpl-path: expected an SMPL model file (.pkl or .npz) ..., got None
    """
    try:
        with option_names(BODY_OPTIONS):
            yield
    except ImportError as error:
        message = str(error)
        if not message.startswith("kind: "):
            raise
        raise ImportError(f"{BODY_OPTIONS['kind']}: {message[len('kind: '):]}") from error


def _mapper(body, layout: UVLayout, resolution: int) -> TextureMapper:
    return TextureMapper.from_layout(layout, resolution, faces=body.faces)


def _face_uv(layout: UVLayout) -> torch.Tensor:
    """``(F, 3, 2)`` the UV of every face corner of a layout."""
    return torch.from_numpy(layout.uv[layout.uv_faces]).to(torch.float32)


def _evaluate(body, result, target) -> dict[str, float]:
    with torch.no_grad():
        joints = body(pose=result.rot6d, betas=result.betas, pose_type="rot6d").joints
    return {"mpjpe": float(mpjpe(joints, target, root=0)),
            "pa_mpjpe": float(pa_mpjpe(joints, target))}


def _row(config: DemoConfig, run: str, masks: bool) -> tuple[str, LossWeights]:
    """The label and loss weights ``run`` fits with, with person masks or without.

    Without masks there is no silhouette term (it compares with them), and the label
    does not name it.
    """
    label, weights = config.rows[run]
    if not masks:
        weights = replace(weights, silhouette=0.0)
    if weights.silhouette == 0:
        label = label.removesuffix(_SILHOUETTES)
    return label, weights


def run_ablation(body, layout: UVLayout, config: DemoConfig, out: Path | None = None,
                 progress: bool = True, device: str | torch.device = "cpu") -> dict:
    """Run the ablation of :data:`RUNS` over ``config.seeds`` seeds; returns the results.

    The data are generated on the CPU (with a CPU copy of ``body`` where it is
    elsewhere) and moved to ``device``, where the fits run on a copy of ``body``:
    ``body`` itself is not moved.

    Args:
        body: the body model (a :class:`~kornia_tpose.training.bodies.LoadedBody`'s
            ``body``, as :func:`~kornia_tpose.training.bodies.load_body` gives it).
        layout: its UV layout.
        config: the ablation's settings.
        out: the folder for the overlays and texture maps of seed 0, or ``None`` for
            no pictures.
        progress: show progress bars and per-run scores.
        device: where the fits run.

    Returns:
        A dict with ``"runs"`` (per run: its ``"label"`` and lists, one value per
        seed, of ``"mpjpe"``, ``"pa_mpjpe"`` and ``"seconds"``) and ``"histories"``
        (per seed, per run, per term: the value at every step).

    Raises:
        ValueError: naming ``grouping``, on a ``config.grouping`` other than
            ``"clip"`` and ``"instant"`` set after the config was built (which refuses
            it; here after the first seed's data are generated); errors of
            :func:`~kornia_tpose.training.synthetic.benchmark.make_synthetic_benchmark`
            and :func:`~kornia_tpose.training.fitting.fit.fit_frames` for settings
            they refuse propagate.
    """
    cpu_body = on_device(body, "cpu")
    cpu_mapper = _mapper(cpu_body, layout, config.texture_resolution)
    body, mapper = on_device(body, device), on_device(cpu_mapper, device)
    face_uv = _face_uv(layout).to(device)
    results = {run: {"label": _row(config, run, config.person_masks)[0],
                     "mpjpe": [], "pa_mpjpe": [], "seconds": []} for run in config.runs}
    histories: dict[int, dict] = {}
    pictures = {}
    for seed in range(config.seeds):
        data_cfg = replace(config.data, seed=config.data.seed + 1000 * seed)
        t0 = time.perf_counter()
        data = make_synthetic_benchmark(data_cfg, cpu_body, layout)
        if progress:
            tqdm.write(f"seed {seed}: {len(data)} images ready ({time.perf_counter() - t0:.1f} s)")
        test = data.indices("test")
        images, joints = data.images[test].to(device), data.joints3d[test].to(device)
        kp, conf = data.keypoints[test].to(device), data.confidence[test].to(device)
        group = data.groups(config.grouping)[test].to(device)
        masks = data.masks[test][:, None].to(device) if config.person_masks else None
        extrinsics = None
        if config.grouping == "instant":  # calibrated views: posed meshes compared
            extrinsics = data.extrinsics[test].to(device)
        real = real_pose_pool(body.num_betas, config.real_poses, seed, data_cfg.beta_std)
        histories[seed] = {}
        for run in config.runs:
            cfg = replace(config.fit, weights=_row(config, run, masks is not None)[1])
            bar = tqdm(total=cfg.steps, desc=f"seed {seed} run ({run})", disable=not progress,
                       leave=False)

            def tick(step, terms, bar=bar):
                bar.update(1)
                bar.set_postfix(total=f"{terms['total']:.4f}", refresh=False)

            start = time.perf_counter()
            fitted = fit_frames(body, images, kp, conf, group, list(range(body.num_joints)),
                                config=cfg, mapper=mapper, real=real, target_joints=joints,
                                person_mask=masks, face_uv=face_uv, extrinsics=extrinsics,
                                generator=torch.Generator().manual_seed(seed), progress=tick)
            bar.close()
            scores = _evaluate(body, fitted, joints)
            results[run]["mpjpe"].append(scores["mpjpe"])
            results[run]["pa_mpjpe"].append(scores["pa_mpjpe"])
            results[run]["seconds"].append(time.perf_counter() - start)
            histories[seed][run] = fitted.history
            if progress:
                tqdm.write(f"seed {seed} run ({run}): MPJPE {scores['mpjpe']:.1f} mm, "
                           f"PA-MPJPE {scores['pa_mpjpe']:.1f} mm")
            if seed == 0:
                pictures[run] = fitted
        if seed == 0 and out is not None:
            cpu = {run: replace(f, rot6d=f.rot6d.cpu(), betas=f.betas.cpu(),
                                camera=f.camera.cpu()) for run, f in pictures.items()}
            _write_pictures(out, cpu_body, cpu_mapper, images.cpu(), group.cpu(), cpu,
                            data, test)
    return {"runs": results, "histories": histories}


def _write_pictures(out: Path, body, mapper, images, group, fitted, data, test) -> None:
    """Overlays with each frame's error, and texture maps, of the first clip (seed 0)."""
    size = tuple(images.shape[-2:])
    first = torch.nonzero(group == group[0]).flatten()
    target = data.joints3d[test][first].to(images.dtype)
    frames = [image_to_uint8(images[i]) for i in first.tolist()]
    masks, errors, maps = {}, {}, {}
    with torch.no_grad():
        for run, result in fitted.items():
            out_run = body(pose=result.rot6d[first], betas=result.betas[first],
                           pose_type="rot6d")
            cam = WeakPerspectiveCamera.from_vector(result.camera[first])
            frags = rasterize(cam.to_screen(out_run.vertices, size), body.faces, size)
            masks[run] = list((frags.pix_to_face >= 0).numpy())
            errors[run] = pa_mpjpe(out_run.joints, target, reduction="none").tolist()
            if run in ("a", "b"):
                texture = mapper(images[first], out_run.vertices, cam)
                maps[f"({run})"] = [image_to_uint8(t * v) for t, v in
                                    zip(texture.texture, texture.visibility)]
    save_image(out / "overlays.png", figure_to_image(overlays_figure(frames, masks, errors)))
    subject = int(data.subject[test][0])
    truth = image_to_uint8(data.textures[subject])
    save_image(out / "texture_maps.png", figure_to_image(texture_maps_figure(maps, truth)))


def _summary(values: list[float]) -> tuple[float, float]:
    mean = statistics.fmean(values)
    spread = statistics.stdev(values) if len(values) > 1 else 0.0
    return mean, spread


#: The line under every table of a ``--quick`` run.
QUICK_WARNING = ("warning: --quick is a smoke test of the pipeline (a few steps on tiny "
                 "images): these numbers measure nothing")


def format_results(results: dict, quick: bool = False) -> str:
    """The results table, like the paper's Table 1 (mean ± std over seeds, mm).

    A warning line follows when (c), the 3D-supervised reference, is not better than
    (a): the fits have then not converged and the comparison means nothing. It is
    printed under ``quick`` too, where it says that the smoke-test configuration is too
    small to mean anything, and :data:`QUICK_WARNING` follows every ``quick`` table.

    Args:
        results: what :func:`run_ablation` returns (its ``"runs"`` are read).
        quick: whether the runs were ``--quick`` (the smoke test).

    Returns:
        The table, one line per run, with the gap line and the warnings under it.
    """
    rows = [("", "MPJPE", "PA-MPJPE", "per seed (PA-MPJPE)")]
    for run, r in results["runs"].items():
        if not all(map(math.isfinite, r["mpjpe"] + r["pa_mpjpe"])):  # not scored
            rows.append((f"({run}) {r['label']}", "n/a", "n/a", "n/a (no 3D joints)"))
            continue
        m, ms = _summary(r["mpjpe"])
        p, ps = _summary(r["pa_mpjpe"])
        rows.append((f"({run}) {r['label']}", f"{m:.1f} ± {ms:.1f}", f"{p:.1f} ± {ps:.1f}",
                     " ".join(f"{v:.1f}" for v in r["pa_mpjpe"])))
    widths = [max(len(row[k]) for row in rows) for k in range(4)]
    lines = ["  ".join(c.ljust(w) for c, w in zip(row, widths)) for row in rows]
    lines.insert(1, "-" * len(lines[0]))
    runs = results["runs"]
    if all(r in runs for r in "abc"):
        a, b, c = (statistics.fmean(runs[r]["pa_mpjpe"]) for r in "abc")
        every = all(x < y for x, y in zip(runs["b"]["pa_mpjpe"], runs["a"]["pa_mpjpe"]))
        if c < a:  # a gap to close: (c) better than (a)
            lines.append(f"(b) closes {100 * (a - b) / (a - c):.1f}% of the (a)-(c) gap in "
                         f"PA-MPJPE; beats (a) on every seed: {'yes' if every else 'no'}")
        else:  # no gap: a share of it would be a number without meaning
            lines.append(f"(b) beats (a) on every seed: {'yes' if every else 'no'} (no share "
                         "of the (a)-(c) gap: there is none)")
        if c >= a:
            lines.append("warning: (c) 3D supervision is not better than (a): " + (
                "under --quick the configuration is too small for the comparison to mean "
                "anything" if quick else "the fits have not converged (more --steps?), so the "
                "comparison means nothing"))
    if quick:
        lines.append(QUICK_WARNING)
    return "\n".join(lines)


def _device(name: str | None) -> torch.device:
    if name:
        return torch.device(name)
    return torch.device("cuda" if torch.cuda.is_available() else "cpu")


def _strict(value):
    """``value`` with every non-finite float replaced by ``None`` (strict JSON's null)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _strict(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_strict(v) for v in value]
    return value


def run_demo(args) -> int:
    """The ``demo`` subcommand (see ``kornia_tpose.cli.build_parser``).

    Args:
        args: the parsed ``argparse.Namespace`` of ``kornia-tpose demo``.

    Returns:
        The exit status, ``0``.

    Raises:
        ValueError: naming the option, for an ``--out`` that is a file or a folder it
            may not replace (see :mod:`~kornia_tpose.training.commands.output`), that
            cannot be written or is inside the ``--data`` folder; a missing or bad
            ``--body`` / ``--smpl-path`` / ``--uv-obj`` / ``--data``; all before any
            run.
        FileNotFoundError: when the ``--data`` folder, its ``annotations.json`` or an
            image is missing.
        FileExistsError: naming ``--out``, without ``--overwrite``, when another
            process wrote to ``--out`` during the runs (nothing is written).
        ImportError: without matplotlib (checked before the runs), or for
            ``--body anny`` without the Anny body.
    """
    from kornia_tpose.training.commands.fit import _check_input_files, check_outside_data

    torch.set_num_threads(args.threads)
    require_matplotlib()  # the loss curves: fail now, not after the runs
    device = _device(args.device)
    start, cpu_start = time.perf_counter(), time.process_time()
    out = Path(args.out)
    check_output(out, args.overwrite, DEMO_OUTPUTS, "demo")
    _check_input_files(args)
    check_writable(out)
    with body_options():
        body, layout, body_name = load_body(args.body, args.smpl_path, args.uv_obj)
    config = DemoConfig(seeds=args.seeds)
    if args.quick:
        config = DemoConfig(
            data=SyntheticConfig(train_subjects=0, test_subjects=1, clips_per_subject=1,
                                 frames_per_clip=3, image_size=32, texture_resolution=32),
            fit=FitConfig(steps=5, discriminator_warmup=2, real_batch=16),
            seeds=args.seeds, texture_resolution=16, real_poses=64,
        )
    if args.steps is not None:
        config.fit = replace(config.fit, steps=args.steps)
    folder = None
    if args.data:
        check_outside_data(out, Path(args.data), "the --data folder")
        folder = _load_data_folder(Path(args.data), config.data.image_size)
        if folder.multiview():  # the views of instants: the multi-view rows (Table 5)
            config.rows = dict(MULTIVIEW_RUNS)
            config.fit = replace(config.fit, texture_start=round(
                MULTIVIEW_TEXTURE_START * config.fit.steps))
    if folder is None:
        tqdm.write(f"body: {body_name}; {config.seeds} seed(s) x runs {config.runs}, "
                   f"{config.fit.steps} steps each")
    else:  # per seed, one fit per run of the folder's frames, without person masks
        tqdm.write(f"body: {body_name}; runs {_folder_runs(config, folder)} on --data "
                   f"{args.data}, {config.seeds} seed(s) each (a seed draws the prior's real "
                   f"poses and the discriminator's initialisation; the frames stay the same), "
                   f"{config.fit.steps} steps each: " + "; ".join(
                       f"({run}) {_row(config, run, masks=False)[0]}"
                       for run in _folder_runs(config, folder)))
    multiview, views = None, 0
    pictures = Path(tempfile.mkdtemp(prefix="kornia_tpose_demo."))  # renamed at the end
    try:
        if folder is not None:
            results = _ablation_on_folder(body, layout, config, folder, device)
        else:
            tqdm.write("monocular clips (paper Table 1): the frames of a clip are compared")
            results = run_ablation(body, layout, config, pictures, device=device)
            if args.protocol in ("both", "multiview"):
                mv = multiview_config(config.seeds)
                mv.fit = replace(config.fit, texture_start=round(
                    MULTIVIEW_TEXTURE_START * config.fit.steps))
                mv.real_poses = config.real_poses
                mv.texture_resolution = config.texture_resolution
                if args.quick:
                    mv.data = replace(config.data, views=2)
                tqdm.write("multi-view (paper Table 5): the calibrated views of an instant")
                multiview = run_ablation(body, layout, mv, None, device=device)
                views = mv.data.views
        files = {p.name: p.read_bytes() for p in sorted(pictures.iterdir())}
    finally:
        shutil.rmtree(pictures, ignore_errors=True)
    elapsed = time.perf_counter() - start
    cpu = time.process_time() - cpu_start
    quick = args.quick
    table = format_results(results, quick)
    files["loss_curves.png"] = encode_image(draw_loss_curves(results["histories"][0]))
    payload = {
        "body": body_name, "seconds": elapsed, "cpu_seconds": cpu, "table": table,
        "config": json.loads(json.dumps(asdict(config), default=str)),
        "runs": results["runs"], "histories": results["histories"],
        "multiview": None if multiview is None else {
            "table": format_results(multiview, quick), "runs": multiview["runs"]},
        "machine": {"python": platform.python_version(), "torch": torch.__version__,
                    "platform": platform.platform(), "threads": torch.get_num_threads()},
    }
    files["results.json"] = json.dumps(_strict(payload), indent=1, allow_nan=False).encode()
    if args.overwrite:  # again: another command may have written there since the start
        check_output(out, args.overwrite, DEMO_OUTPUTS, "demo")
    # without --overwrite, outputs another run wrote there since the start are kept
    leftover = write_outputs(out, files, overwrite=args.overwrite)
    print("monocular clips (paper Table 1)\n" + table if multiview is not None else table)
    if multiview is not None:
        print(f"\nmulti-view, {views} calibrated views (paper Table 5)\n"
              + format_results(multiview, quick))
    print(f"total time {elapsed:.0f} s (CPU time of this process {cpu:.0f} s)")
    if leftover is not None:
        print(f"kornia-tpose demo: note: the outputs are written to {out}, but the previous "
              f"outputs, moved aside to {leftover.path}, could not all be deleted "
              f"({leftover.reason}); delete that folder by hand", file=sys.stderr)
    return 0


def _load_data_folder(folder: Path, image_size: int):
    """The ``--data`` folder, read before any run.

    Raises:
        ValueError: naming ``--data``, when the folder is not a data folder.
    """
    with option_names({"data": "--data"}):
        data = load_folder(folder, image_size)
    if data.joints3d is None:
        tqdm.write(f"note: --data {folder} has no joints3d: runs (a) and (b) are fitted but "
                   "not scored (n/a in the table, null in results.json), (c) is left out")
    return data


def _folder_runs(config: DemoConfig, data) -> tuple[str, ...]:
    """The runs of ``config`` on a data folder: (c) needs its 3D joints."""
    return tuple(r for r in config.runs if r != "c" or data.joints3d is not None)


def _ablation_on_folder(body, layout, config: DemoConfig, data,
                        device: str | torch.device = "cpu") -> dict:
    """The runs of ``config`` fitted on ``device`` to a data folder (``--data``), per seed.

    ``data`` is the folder loaded by :func:`_load_data_folder`. Each of the
    ``config.seeds`` seeds fits every run to the same frames, with that seed's pool of
    real poses for the adversarial prior and its random stream (the discriminator's
    initialisation, the real batches), as the synthetic ablation's seed does; the
    spread over seeds is the fit's sensitivity to them. Without the folder's 3D joints,
    (c) is left out and the scores of (a) and (b) are NaN (``null`` in
    ``results.json``). A folder of multi-view instants is fitted with their extrinsics
    where it has them (``run_demo`` then gives ``config`` the multi-view rows).
    """
    mapper = on_device(_mapper(body, layout, config.texture_resolution), device)
    body = on_device(body, device)
    images, keypoints = data.images.to(device), data.keypoints.to(device)
    confidence, group = data.confidence.to(device), data.group.to(device)
    joints = None if data.joints3d is None else data.joints3d.to(device)
    # the calibrated views of instants: mesh consistency in the first view's frame
    extrinsics = data.extrinsics.to(device) if (
        data.multiview() and data.extrinsics is not None) else None
    runs = _folder_runs(config, data)
    results = {"runs": {run: {"label": _row(config, run, masks=False)[0], "mpjpe": [],
                              "pa_mpjpe": [], "seconds": []} for run in runs},
               "histories": {}}
    for seed in range(config.seeds):
        real = real_pose_pool(body.num_betas, config.real_poses, seed, config.data.beta_std)
        results["histories"][seed] = {}
        for run in runs:
            # a data folder has no person masks: no silhouette term
            weights = _row(config, run, masks=False)[1]
            start = time.perf_counter()
            fitted = fit_frames(body, images, keypoints, confidence, group,
                                list(range(body.num_joints)),
                                config=replace(config.fit, weights=weights), mapper=mapper,
                                real=real, target_joints=joints, extrinsics=extrinsics,
                                generator=torch.Generator().manual_seed(seed))
            scores = _evaluate(body, fitted, joints) if joints is not None else {
                "mpjpe": math.nan, "pa_mpjpe": math.nan}
            for key in ("mpjpe", "pa_mpjpe"):
                results["runs"][run][key].append(scores[key])
            results["runs"][run]["seconds"].append(time.perf_counter() - start)
            results["histories"][seed][run] = fitted.history
    return results
