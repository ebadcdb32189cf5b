"""``kornia-tpose fit``: fit every image of a data folder, write the parameters.

The fitting is the demo's run (b) (:data:`~kornia_tpose.training.commands.demo.RUNS`) on a data
folder (:mod:`~kornia_tpose.training.data.folder`), without its silhouette term (a data
folder has no person masks). A folder whose every group is a multi-view instant (its
entries give ``view``) is fitted with the multi-view run (b)
(:data:`~kornia_tpose.training.commands.demo.MULTIVIEW_RUNS`: mesh consistency across the
views, with the views' ``extrinsics`` where the folder has them); ``fit.json`` says which
(``"multiview"``, ``"extrinsics"``). A failure loses nothing:

* the options (``--smpl-path`` and ``--uv-obj`` existing files), the output folder
  (that a file can be created where it goes) and the whole data folder are checked
  before any fitting;
* an existing, non-empty output folder is replaced only with ``--overwrite``, and only
  when it holds nothing but the outputs of an earlier fit (``parameters.npz``,
  ``fit.json``, ``loss_curves.png``; any other file or folder in it is refused, never
  deleted: :func:`~kornia_tpose.training.commands.output.check_output`), and never
  when it holds (or is) an input of the run: the data folder's files, ``--smpl-path``,
  ``--uv-obj`` or the cache folder (``$KORNIA_TPOSE_CACHE``, the Anny cache), symbolic
  links resolved or not; nor one inside the data folder;
* another run that writes the same output folder meanwhile (``fit ... --out X &
  fit ... --out X``) keeps its outputs: without ``--overwrite`` the later run fails
  (exit status 2, naming ``--out``) rather than replacing them;
* a fit that goes non-finite stops with an error naming the frames (their images);
* the outputs (``parameters.npz``, ``fit.json``, ``loss_curves.png``) are written into
  a temporary folder and moved into the output folder only once all of them are
  complete (an existing output folder stays the same folder: ``--out .`` is safe);
  with ``--overwrite`` the old outputs go only then. Should they (moved aside into a
  hidden ``.OUT.<id>.old`` folder inside it) then resist deletion, the outputs are in
  place: the run succeeds (exit status 0) with a note on stderr naming the folder left
  behind;
* an interruption (Ctrl-C, SIGTERM: see ``kornia_tpose.cli.main``) leaves no
  temporary folder, and the previous outputs as they were;
* ``fit.json`` is strict JSON (no ``NaN`` literals).
"""

from __future__ import annotations

import io
import json
import math
import os
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from kornia_tpose.metrics.mpjpe import mpjpe, pa_mpjpe
from kornia_tpose.render.io import encode_image
from kornia_tpose.texture.mapper import TextureMapper
from kornia_tpose.training.bodies import load_body
from kornia_tpose.training.commands.demo import MULTIVIEW_RUNS, RUNS, body_options
from kornia_tpose.training.commands.figures import draw_loss_curves, require_matplotlib
from kornia_tpose.training.commands.output import (
    FIT_OUTPUTS,
    check_output,
    check_writable,
    write_outputs,
)
from kornia_tpose.training.commands.output import Leftover as Leftover  # moved; importable here
from kornia_tpose.training.data.folder import FolderData, load_folder
from kornia_tpose.training.fitting.fit import FitConfig, FitResult, fit_frames
from kornia_tpose.training.synthetic.motion import real_pose_pool

# Leftover and write_outputs moved to commands.output (shared with demo and train).
__all__ = ["check_outside_data", "parse_device", "run_fit"]

#: Resolution of the texture maps of the texture term.
TEXTURE_RESOLUTION = 64


def parse_device(name: str | None) -> torch.device:
    """The torch device ``name`` (``None``: cuda when available, else cpu).

    Args:
        name: the ``--device`` option: ``"cpu"``, ``"cuda"``, ``"cuda:N"``, ``"mps"``,
            or ``None`` for the default.

    Returns:
        The ``torch.device``, available here.

    Raises:
        ValueError: naming ``--device``, when ``name`` is not a device, a device of
            another type than cpu, cuda and mps, or one not available here (no CUDA or
            MPS, or a CUDA index beyond the devices).
    """
    if name is None:
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        device = torch.device(name)
    except (RuntimeError, TypeError, ValueError):
        raise ValueError(f"--device: expected a torch device such as cpu, cuda or cuda:0, "
                         f"got {name!r}") from None
    if device.type == "cpu":
        return device
    if device.type == "cuda":
        if not torch.cuda.is_available():
            raise ValueError(f"--device: expected an available device, got {name!r}, but "
                             "CUDA is not available here (use --device cpu)")
        count = torch.cuda.device_count()
        if device.index is not None and device.index >= count:
            raise ValueError(f"--device: expected an available device, got {name!r}, but "
                             f"there {'is' if count == 1 else 'are'} {count} CUDA "
                             f"device{'' if count == 1 else 's'} (cuda:0 to cuda:{count - 1})")
        return device
    if device.type == "mps":
        mps = getattr(torch.backends, "mps", None)
        if mps is None or not mps.is_available():
            raise ValueError(f"--device: expected an available device, got {name!r}, but "
                             "MPS is not available here (use --device cpu)")
        return device
    raise ValueError(f"--device: expected cpu, cuda, cuda:N or mps, got {name!r}")


def _within(path: Path, folder: Path) -> bool:
    """Whether replacing ``folder`` would take ``path`` along.

    By the names as given (made absolute) or with the symbolic links resolved, of
    either.
    """
    paths = {Path(os.path.abspath(path)), path.resolve()}
    absolute = Path(os.path.abspath(folder))
    # the entry that is renamed (its parent's links resolved), and where it leads
    folders = {absolute, absolute.parent.resolve() / absolute.name, folder.resolve()}
    return any(p.is_relative_to(f) for p in paths for f in folders)


def _cache_folders() -> list[tuple[Path, str]]:
    """The cache folders a run may read (or write): the synthetic model's, Anny's."""
    from kornia_tpose.training.synthetic.benchmark import default_cache_dir

    where = " ($KORNIA_TPOSE_CACHE)" if os.environ.get("KORNIA_TPOSE_CACHE") else ""
    folders = [(default_cache_dir().parent, f"the cache folder{where}")]
    try:
        from kornia_tpose.body.anny.convert import cache_dir
    except ImportError:
        return folders
    folders.append((cache_dir(), f"the Anny cache folder{where}"))
    return folders


def _check_output_spares_inputs(out: Path, folder: Path, smpl_path: str | None,
                                uv_obj: str | None) -> None:
    """Refuse an ``--out`` whose replacement would delete an input of the run.

    Before the data folder is read: its ``annotations.json``, ``--smpl-path``,
    ``--uv-obj`` and the cache folders (see :func:`_check_output_spares_data` for the
    images).
    """
    if _within(folder / "annotations.json", out) or _within(folder, out):
        raise ValueError(f"--out: expected a folder that does not hold the data, got "
                         f"{out}, which holds the data folder {folder}")
    named = [(Path(p), f"the {option} file") for option, p in
             (("--smpl-path", smpl_path), ("--uv-obj", uv_obj)) if p]
    for path, what in named + _cache_folders():
        if _within(path, out):
            relation = "is" if _within(out, path) else "holds"
            raise ValueError(f"--out: expected a folder that does not hold the inputs of "
                             f"the run, got {out}, which {relation} {what} {path}; choose "
                             "another --out")


def check_outside_data(out: Path, folder: Path, what: str) -> None:
    """Refuse an ``--out`` inside the data folder ``folder`` (``what`` names it).

    The outputs would be mixed with the data (and a later run on the folder would
    find them there). By the names as given or with the symbolic links resolved.

    Args:
        out: the ``--out`` folder.
        folder: the data folder.
        what: the data folder in words, for the message (``"the data folder"``).

    Raises:
        ValueError: naming ``--out``, when ``out`` is ``folder`` or inside it.
    """
    if _within(out, folder):
        raise ValueError(f"--out: expected a folder outside {what}, got {out}, which is "
                         f"inside {what} {folder}; choose an --out outside it")


def _check_output_spares_data(out: Path, folder: Path, data: FolderData) -> None:
    """Refuse an ``--out`` whose replacement would delete files of the data folder."""
    inputs = [folder / "annotations.json"] + [folder / name for name in data.names]
    for file in inputs:
        if _within(file, out):
            raise ValueError(f"--out: expected a folder that does not hold the data, got "
                             f"{out}, which holds {file} of the data folder {folder}")


def _check_input_files(args) -> None:
    """``--smpl-path`` and ``--uv-obj`` of ``--body smpl``: existing files."""
    if args.body != "smpl":
        return
    for option, path in (("--smpl-path", args.smpl_path), ("--uv-obj", args.uv_obj)):
        if not path:
            raise ValueError("--body smpl: needs --smpl-path and --uv-obj")
        if Path(path).is_dir():
            raise ValueError(f"{option}: expected a file, got {path}, which is a folder")
        if not Path(path).is_file():
            raise ValueError(f"{option}: expected an existing file, got {path}, which does "
                             "not exist")


def _frames(data: FolderData, frames: list[int], shown: int = 5) -> str:
    named = [f"entry {i} ({data.names[i]})" for i in frames[:shown]]
    more = f" and {len(frames) - shown} more" if len(frames) > shown else ""
    return ", ".join(named) + more


def _nonfinite(data: FolderData, step: int | None, frames: list[int],
               terms: list[str]) -> ValueError:
    at = f" at step {step}" if step is not None else ""
    parts = []
    if frames:
        parts.append(f"the parameters of {len(frames)} frame{'s' if len(frames) > 1 else ''}: "
                     f"{_frames(data, frames)}")
    if terms:
        parts.append(f"the loss term{'s' if len(terms) > 1 else ''} {', '.join(terms)}")
    return ValueError(f"the fit went non-finite{at} ({'; '.join(parts)}); nothing was "
                      "written: check those entries' keypoints, or lower --texture-weight")


def _check_finite(fitted: FitResult, data: FolderData) -> None:
    """Refuse parameters or a history with NaN or inf, naming the frames."""
    params = torch.cat([fitted.rot6d.flatten(1), fitted.betas.flatten(1),
                        fitted.camera.flatten(1)], 1)
    frames = torch.nonzero(~params.isfinite().all(1)).flatten().tolist()
    terms = [k for k, v in fitted.history.items() if not all(map(math.isfinite, v))]
    if frames or terms:
        raise _nonfinite(data, None, frames, terms)


def _mapper(body, layout) -> TextureMapper:
    return TextureMapper.from_layout(layout, TEXTURE_RESOLUTION, faces=body.faces)


def _evaluate(body, fitted: FitResult, target: torch.Tensor, index: Path) -> dict[str, float]:
    with torch.no_grad():
        joints = body(pose=fitted.rot6d, betas=fitted.betas, pose_type="rot6d").joints
        if target.shape[1] != joints.shape[1]:
            raise ValueError(f"{index}: field 'joints3d': expected {joints.shape[1]} rows (the "
                             f"body's joints), got {target.shape[1]}")
        scores = {"mpjpe": float(mpjpe(joints, target, root=0)),
                  "pa_mpjpe": float(pa_mpjpe(joints, target))}
    bad = [k for k, v in scores.items() if not math.isfinite(v)]
    if bad:
        raise ValueError(f"{index}: field 'joints3d': the evaluation against it is not finite "
                         f"({', '.join(f'{k} = {scores[k]}' for k in bad)}); expected joints "
                         "in metres")
    return scores


def _outputs(fitted: FitResult, data: FolderData, summary: dict) -> dict[str, bytes]:
    """The output files, as bytes, made before anything is written."""
    buffer = io.BytesIO()
    np.savez(buffer, rot6d=fitted.rot6d.numpy(), betas=fitted.betas.numpy(),
             camera=fitted.camera.numpy(), images=np.asarray(data.names, dtype=np.str_))
    return {
        "parameters.npz": buffer.getvalue(),
        "fit.json": (json.dumps(summary, indent=1, allow_nan=False) + "\n").encode(),
        "loss_curves.png": encode_image(draw_loss_curves({"fit": fitted.history})),
    }


def run_fit(args) -> int:
    """The ``fit`` subcommand (see ``kornia_tpose.cli.build_parser``).

    Every check of the options and inputs runs before the fit; nothing is written
    unless the fit succeeds.

    Args:
        args: the parsed ``argparse.Namespace`` of ``kornia-tpose fit``.

    Returns:
        The exit status, ``0``.

    Raises:
        ValueError: naming the option, on a ``--device`` that is not available (see
            :func:`parse_device`); for ``--body smpl`` without ``--smpl-path`` and
            ``--uv-obj``, or when either is missing or a folder; on an ``--out`` that
            holds the inputs, the data folder or its files, is inside the data
            folder, cannot be written, or is a non-empty folder without
            ``--overwrite`` (see
            :func:`~kornia_tpose.training.commands.output.check_output`); on a body
            or data folder that :func:`~kornia_tpose.training.bodies.load_body` or
            :func:`~kornia_tpose.training.data.folder.load_folder` refuses; when the
            fit goes non-finite (naming the frames or terms), and when the
            ``joints3d`` of the data do not match the body's joints or give a
            non-finite evaluation.
        FileNotFoundError: when the data folder, its ``annotations.json`` or an
            image is missing.
        FileExistsError: naming ``--out``, without ``--overwrite``, when another
            process wrote to ``--out`` during the fit (nothing is written).
        ImportError: without matplotlib (checked before the fit), or for
            ``--body anny`` without the Anny body.
    """
    torch.set_num_threads(args.threads)
    device = parse_device(args.device)
    require_matplotlib()  # the loss curves: fail now, not after the fit
    out, folder = Path(args.out), Path(args.data)
    overwrite = args.overwrite
    _check_input_files(args)
    _check_output_spares_inputs(out, folder, args.smpl_path, args.uv_obj)
    check_writable(out)
    with body_options():
        body, layout, body_name = load_body(args.body, args.smpl_path, args.uv_obj)
    data = load_folder(folder, args.size, num_joints=body.num_joints)
    _check_output_spares_data(out, folder, data)
    check_outside_data(out, folder, "the data folder")  # after: "holds the data" says more
    # after the more specific checks of the inputs; before any fitting
    check_output(out, overwrite, FIT_OUTPUTS, "fit")
    # the views of instants only: mesh consistency across them (a clip's frames differ)
    multiview = data.multiview()
    if data.view is not None and not multiview:
        print(f"kornia-tpose fit: note: {len(data.instants())} of the groups of {folder} are "
              "multi-view instants and the others clips: the folder is fitted with the "
              "monocular run (b), without mesh consistency across the instants' views",
              file=sys.stderr)
    weights = replace((MULTIVIEW_RUNS if multiview else RUNS)["b"][1],
                      silhouette=0.0)  # a data folder has no person masks
    if args.texture_weight is not None:
        weights = replace(weights, texture=float(args.texture_weight))
    if args.adversarial_weight is not None:
        weights = replace(weights, adversarial=float(args.adversarial_weight))
    extrinsics = None  # the calibrated views' (mesh consistency in the first view's frame)
    if multiview and data.extrinsics is not None:
        extrinsics = data.extrinsics.to(device)
    mapper = _mapper(body, layout).to(device)
    body = body.to(device)
    bar = tqdm(total=args.steps, desc="fit", disable=None, leave=False)
    try:
        fitted = fit_frames(body, data.images.to(device), data.keypoints.to(device),
                            data.confidence.to(device), data.group.to(device),
                            list(range(body.num_joints)),
                            config=FitConfig(steps=args.steps, weights=weights),
                            mapper=mapper, real=real_pose_pool(body.num_betas),
                            extrinsics=extrinsics, progress=lambda step, terms: bar.update(1))
    except FloatingPointError as error:
        raise _nonfinite(data, getattr(error, "step", None), getattr(error, "frames", []),
                         getattr(error, "terms", [])) from None
    finally:
        bar.close()
    fitted = replace(fitted, rot6d=fitted.rot6d.cpu(), betas=fitted.betas.cpu(),
                     camera=fitted.camera.cpu())
    _check_finite(fitted, data)
    summary = {"body": body_name, "images": len(data.names), "device": str(device),
               "multiview": multiview, "extrinsics": extrinsics is not None,
               "weights": {k: v for k, v in weights.as_dict().items() if v},
               "final": {k: v[-1] for k, v in fitted.history.items()}}
    if data.joints3d is not None:
        summary.update(_evaluate(body.cpu(), fitted, data.joints3d,
                                 folder / "annotations.json"))
    files = _outputs(fitted, data, summary)
    if overwrite:  # again: another command may have written there since the start
        check_output(out, overwrite, FIT_OUTPUTS, "fit")
    # without --overwrite, outputs another run wrote there since the start are kept
    leftover = write_outputs(out, files, overwrite=overwrite)
    print(json.dumps(summary, indent=1, allow_nan=False))
    if leftover is not None:
        print(f"kornia-tpose fit: note: the outputs are written to {out}, but the previous "
              f"outputs, moved aside to {leftover.path}, could not all be deleted "
              f"({leftover.reason}); delete that folder by hand", file=sys.stderr)
    return 0
