"""The ``kornia-tpose`` command: ``demo``, ``fit``, ``train``, ``check`` and ``convert-smpl``.

Each subcommand imports what it needs when it runs, so ``kornia-tpose --help`` is
fast and a missing optional package only affects the subcommand that needs it.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib.metadata
import math
import os
import pickle
import platform
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path

import kornia_tpose

__all__ = ["build_parser", "main", "version_text"]


class _HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """``--help`` with every default: ``(default: X)`` after each option that has one.

    Options whose default is ``None`` (absent, or chosen at run time) or ``False``
    (flags) say what happens without them in their own help text instead.
    """

    def _get_help_string(self, action: argparse.Action) -> str | None:
        if action.default is None or action.default is False:
            return action.help
        return super()._get_help_string(action)


class _Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line on stderr (exit status 2)."""

    def __init__(self, *args, **kwargs) -> None:
        kwargs.setdefault("formatter_class", _HelpFormatter)
        super().__init__(*args, **kwargs)

    def error(self, message: str):  # noqa: D102 (argparse's)
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _distribution_version(name: str) -> str:
    try:
        return importlib.metadata.version(name)
    except importlib.metadata.PackageNotFoundError:
        return "not installed"


def version_text() -> str:
    """``kornia-tpose X (torch Y, kornia Z, Python W)``: what ``--version`` prints.

    Read from the package metadata, without importing torch (``--version`` stays fast).
    """
    return (f"kornia-tpose {kornia_tpose.__version__} (torch {_distribution_version('torch')}, "
            f"kornia {_distribution_version('kornia')}, Python {platform.python_version()})")


def _integer(minimum: int, maximum: int | None = None) -> Callable[[str], int]:
    """An argparse ``type=``: an integer in ``[minimum, maximum]``."""
    bounds = f">= {minimum}" if maximum is None else f"from {minimum} to {maximum}"

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer {bounds}, got {text!r}") \
                from None
        if value < minimum or (maximum is not None and value > maximum):
            raise argparse.ArgumentTypeError(f"expected an integer {bounds}, got {text!r}")
        return value

    parse.__name__ = "integer"
    return parse


def _threads(text: str) -> int:
    """An argparse ``type=``: a thread count from 1 to the CPUs of this machine.

    More threads than CPUs only make torch's OpenMP team wait for each other (slower,
    never faster): such a count is a typo, not a setting.
    """
    cpus = os.cpu_count()
    value = _integer(1)(text)
    if cpus is not None and value > cpus:
        raise argparse.ArgumentTypeError(
            f"expected an integer from 1 to {cpus} (the CPUs of this machine), got {text!r}")
    return value


def _weight(text: str) -> float:
    """An argparse ``type=``: a finite number ``>= 0``."""
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value >= 0):
        raise argparse.ArgumentTypeError(f"expected a finite number >= 0, got {text!r}")
    return value


def _window(text: str) -> int | str:
    """An argparse ``type=``: a window length ``>= 1``, or ``all`` (whole groups)."""
    if text == "all":
        return text
    try:
        return _integer(1)(text)
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(
            f"expected an integer >= 1 or 'all' (whole groups), got {text!r}") from None


def _device(text: str) -> str:
    """An argparse ``type=``: a torch device that exists here (kept as given)."""
    from kornia_tpose.training.commands.fit import parse_device

    try:
        parse_device(text)
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error).removeprefix("--device: ")) from None
    return text


def _add_body_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--body", choices=("auto", "anny", "synthetic", "smpl"), default="auto",
        help="body model: 'smpl' needs --smpl-path and --uv-obj; 'auto' uses Anny when "
        "it is usable here (the anny package installed, or its converted file in the "
        "cache), else the synthetic SMPL-layout body",
    )
    parser.add_argument("--smpl-path", help="an SMPL model file (.pkl or .npz)")
    parser.add_argument("--uv-obj", help="the UV layout (.obj with vt) of --smpl-path")
    parser.add_argument("--device", type=_device, default=None,
                        help="torch device (default: cuda when available, else cpu)")
    parser.add_argument("--threads", type=_threads, default=1,
                        help="CPU threads for torch, from 1 to the CPUs of this machine "
                        "(1 is the fastest on a shared machine)")


def _add_train_options(parser: argparse.ArgumentParser) -> None:
    """The options of ``kornia-tpose train``."""
    data = parser.add_argument_group("data (default: the synthetic benchmark)")
    data.add_argument("--data", help="a data folder (annotations.json + images)")
    data.add_argument("--val-data", help="a data folder to validate on (with 3D joints); "
                      "without it a --data run has no validation")
    data.add_argument("--npz", help="a SPIN annotation .npz (needs --image-root)")
    data.add_argument("--val-npz", help="a SPIN .npz to validate on (with 3D joints)")
    data.add_argument("--image-root", help="the folder SPIN's imgname is relative to")
    data.add_argument("--subjects", type=_integer(1), default=32,
                      help="synthetic training subjects")
    data.add_argument("--views", type=_integer(1), default=1,
                      help="synthetic views per frame")
    data.add_argument("--grouping", choices=("clip", "instant"), default="clip",
                      help="groups of the synthetic benchmark's consistency terms: the "
                      "frames of a clip, or the views of an instant (multi-view, needs "
                      "--views >= 2); a data folder or an npz has its own groups")
    data.add_argument("--npz-groups", choices=("auto", "folder", "image"), default="auto",
                      help="the clips of --npz: its 'group' field, else Human3.6M's and "
                      "MPI-INF-3DHP's clips as SPIN names them and every other image alone "
                      "(auto); one clip per image folder (folder: one person per folder, "
                      "wrong for Human3.6M and photo collections); none (image)")
    data.add_argument("--frames-per-group", type=_window, default=None, metavar="K",
                      help="consecutive frames of a clip in one consistency window (default: "
                      "5, the paper's; the synthetic benchmark's --grouping instant whole), "
                      "or 'all' (whole groups); a data folder's multi-view instant (a group "
                      "whose entries give 'view') is always whole, and a group with fewer "
                      "frames is a window of its own")
    data.add_argument("--image-size", type=_integer(8, 1024), default=64,
                      help="side of the images, 8 to 1024")
    train = parser.add_argument_group("training")
    train.add_argument("--out", default="kornia_tpose_train",
                       help="output folder: a new or empty one, or with --resume the folder "
                       "of the run the checkpoint belongs to")
    train.add_argument("--steps", type=_integer(1), default=1500,
                       help="regressor updates")
    train.add_argument("--groups-per-batch", type=_integer(1), default=4,
                       help="consistency windows (see --frames-per-group) per batch")
    train.add_argument("--lr", type=_weight, default=1e-3,
                       help="Adam learning rate (of the regressor and the discriminator)")
    train.add_argument("--regressor", choices=("keypoints", "image"), default="keypoints",
                       help="the network: from 2D keypoints, or from the images")
    train.add_argument("--checkpoint-every", type=_integer(1), default=500,
                       help="regressor updates between checkpoints (OUT/checkpoints/"
                       "epoch=E-updates=U.ckpt after U updates, and last.ckpt) and between "
                       "validations (with validation data)")
    train.add_argument("--keep-checkpoints", type=_integer(1), default=None, metavar="N",
                       help="keep only the N newest periodic checkpoints of this run (and "
                       "last.ckpt); default: all of them")
    train.add_argument("--resume", help="a checkpoint to go on from (default: start afresh)")
    train.add_argument("--seed", type=_integer(0), default=0, help="random seed")
    train.add_argument("--devices", type=_integer(1), default=1,
                       help="processes of Lightning's DDP strategy, one per device: GPUs "
                       "with --device cuda, CPU processes (gloo) otherwise")
    losses = parser.add_argument_group("loss weights")
    losses.add_argument("--keypoints-weight", type=_weight, default=1.0,
                        help="2D keypoint reprojection")
    losses.add_argument("--texture-weight", type=_weight, default=1.0,
                        help="texture consistency")
    losses.add_argument("--shape-weight", type=_weight, default=0.1,
                        help="shape (betas) consistency")
    losses.add_argument("--mesh-weight", type=_weight, default=0.0,
                        help="mesh consistency (calibrated multi-view groups)")
    losses.add_argument("--adversarial-weight", type=_weight, default=0.01,
                        help="adversarial pose and shape prior")
    losses.add_argument("--joints3d-weight", type=_weight, default=0.0,
                        help="3D joints of the samples that have them")
    losses.add_argument("--smpl-weight", type=_weight, default=0.0,
                        help="SMPL pose and betas of the samples that have them")
    losses.add_argument("--silhouette-weight", type=_weight, default=0.0,
                        help="projected vertices inside the person masks and covering them "
                        "(samples with masks)")
    losses.add_argument("--texture-blur", type=_weight, default=0.0, metavar="SIGMA",
                        help="Gaussian blur (pixels) of the images the texture term samples")
    losses.add_argument("--texture-start", type=_integer(0), default=0, metavar="STEP",
                        help="the regressor update from which the texture term counts")
    losses.add_argument("--adversarial-iterations", choices=("final", "all"), default="final",
                        help="which of the regressor's estimates the adversarial prior "
                        "scores: the final one, or every refinement iteration's (as HMR)")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``kornia-tpose`` command."""
    parser = _Parser(
        prog="kornia-tpose", description="TexturePose supervision for human mesh estimation."
    )
    parser.add_argument("--version", action="version", version=version_text(),
                        help="print the versions of kornia-tpose, torch, kornia and Python")
    sub = parser.add_subparsers(dest="command", required=True)

    demo = sub.add_parser(
        "demo", help="the Table 1 ablation of the paper on the synthetic benchmark",
        description="Fit held-out synthetic clips three ways: (a) 2D keypoints + "
        "adversarial prior, (b) the same + texture and shape consistency + the silhouette "
        "term (multi-view: + mesh consistency), (c) 3D supervision; print MPJPE / "
        "PA-MPJPE and write results, textures, overlays and loss curves to --out, all at "
        "once when the demo succeeds (with --data: the frames of a data folder, without "
        "the silhouette term, (c) only when it has 3D joints; results and loss curves). "
        "Exit status 0 on success, 2 on an error (one line, nothing written), 130 on "
        "Ctrl-C and 143 on SIGTERM (nothing written).",
    )
    demo.add_argument("--out", default="kornia_tpose_demo",
                      help="output folder: written only when the demo succeeds, all at once "
                      "(a new or empty folder unless --overwrite)")
    demo.add_argument("--overwrite", action="store_true",
                      help="replace the outputs of an earlier demo in --out (results.json, "
                      "loss_curves.png, overlays.png, texture_maps.png), once the new ones "
                      "are complete; an --out that holds anything else is refused, never "
                      "emptied")
    demo.add_argument("--steps", type=_integer(1), default=None,
                      help="fitting steps per run (default: 100, 5 with --quick)")
    demo.add_argument("--seeds", type=_integer(1), default=3,
                      help="number of seeds, the table's mean and spread are over them: each "
                      "draws new subjects, clips and real poses; with --data the same frames "
                      "are fitted once per seed, with its real poses and random stream (the "
                      "discriminator's initialisation)")
    demo.add_argument("--data", default=None,
                      help="a data folder (layout: the kornia_tpose.training.data.folder "
                      "module) instead of the synthetic benchmark")
    demo.add_argument("--protocol", choices=("both", "monocular", "multiview"), default="both",
                      help="the monocular clips (Table 1), the multi-view instants (Table 5) "
                      "or both ('multiview' still runs the monocular table first); ignored "
                      "with --data")
    demo.add_argument("--quick", action="store_true",
                      help="a tiny configuration (smoke test, about a minute)")
    _add_body_options(demo)

    fit = sub.add_parser(
        "fit", help="fit body parameters to a folder of images + keypoints",
        description="Fit body parameters to a folder of images + keypoints and write "
        "parameters.npz, fit.json and loss_curves.png to --out, all at once when the fit "
        "succeeds. Exit status 0 on success, 2 on an error (one line, nothing written), "
        "130 on Ctrl-C and 143 on SIGTERM (nothing written, unless the line says what "
        "was).",
    )
    fit.add_argument("data", help="data folder (layout: the kornia_tpose.training.data.folder "
                     "module)")
    fit.add_argument("--out", default="kornia_tpose_fit",
                     help="output folder: written only when the fit succeeds, all at once "
                     "(a new or empty folder unless --overwrite; never one that holds the "
                     "data, --smpl-path, --uv-obj or the cache folder)")
    fit.add_argument("--overwrite", action="store_true",
                     help="replace the outputs of an earlier fit in --out (parameters.npz, "
                     "fit.json, loss_curves.png), once the new ones are complete; an --out "
                     "that holds anything else is refused, never emptied (should the "
                     "previous folder, moved aside, then resist deletion, the run still "
                     "succeeds and names what is left)")
    fit.add_argument("--steps", type=_integer(1), default=150, help="Adam steps, >= 1")
    fit.add_argument("--size", type=_integer(8, 4096), default=64,
                     help="side of the square the images are resized to, a non-square one "
                     "padded first (8 to 4096)")
    fit.add_argument("--texture-weight", type=_weight, default=None,
                     help="texture consistency weight, finite and >= 0 (default: that of the "
                     "demo's run (b), 1; 0.3 for a folder of multi-view instants)")
    fit.add_argument("--adversarial-weight", type=_weight, default=None,
                     help="weight of the pose and shape prior (the discriminator's), finite "
                     "and >= 0 (default: the demo's, 0.01); lower it, or 0, for exact "
                     "keypoints of poses unlike everyday ones (a T-pose)")
    _add_body_options(fit)

    train = sub.add_parser(
        "train", help="train a regressor with the TexturePose losses (Lightning)",
        description="Train a keypoint or image regressor with TexturePoseModule on the "
        "synthetic benchmark, a data folder or a SPIN .npz; checkpoints, --resume and "
        "OUT/results.json.",
    )
    _add_train_options(train)
    _add_body_options(train)

    check = sub.add_parser(
        "check", help="run the reference-correctness checks",
        description="Compare each layer with an independent implementation (smplx, open3d, "
        "OpenCV, scipy) on random cases drawn from a seed (0 unless --seed; each check's "
        "cases depend on the seed and its name only, so --only NAME with the same seed "
        "repeats them); one line per check as it finishes. Exit status 1 when a check "
        "fails, or when a check named by --only is skipped (a package it needs is "
        "missing); a skipped check of the default set (all) leaves it 0.",
    )
    check.add_argument("--seed", type=_integer(0), default=0,
                       help="seed of the random cases (a new seed gives new cases)")
    check.add_argument("--cases", type=_integer(1), default=None,
                       help="cases per check (default: each check's own, see --list)")
    check.add_argument("--json", default=None,
                       help="also write the results as JSON here (a new file unless "
                       "--overwrite)")
    check.add_argument("--overwrite", action="store_true",
                       help="replace an existing --json file (once the new one is complete)")
    check.add_argument("--only", nargs="+", default=None, metavar="NAME",
                       help="names of the checks to run (default: all)")
    check.add_argument("--list", action="store_true",
                       help="list the checks (name, default cases, packages, what each "
                       "compares) and exit")
    check.add_argument("--verbose", action="store_true",
                       help="also print what each check wrote (third-party banners and "
                       "warnings, shown anyway for a check that fails)")

    convert = sub.add_parser(
        "convert-smpl", help="convert an SMPL .pkl into a clean .npz",
        description="Convert an SMPL model file (.pkl) into a clean .npz (plain arrays, "
        "dense J_regressor), written through a temporary file next to DST and renamed "
        "into place: an error (exit status 2), Ctrl-C (130) or SIGTERM (143) leaves "
        "nothing behind. DST's folder must exist (none is created); an existing DST is kept "
        "unless --overwrite.",
    )
    convert.add_argument("src", help="the .pkl model file")
    convert.add_argument("dst", help="the .npz to write, in an existing folder (a new file "
                         "unless --overwrite)")
    convert.add_argument("--overwrite", action="store_true",
                         help="replace an existing DST (once the new file is complete)")
    return parser


def _list_checks() -> int:
    from kornia_tpose.reference import registry

    checks = registry.registered_checks()
    rows = [("check", "cases", "needs", "available", "compares")]
    for name in sorted(checks):
        check = checks[name]
        doc = (check.func.__doc__ or "").strip()
        summary = doc.splitlines()[0].replace("``", "") if doc else ""
        rows.append((name, str(check.cases), ", ".join(check.requires) or "-",
                     "yes" if check.available() else "no", summary))
    widths = [max(len(row[k]) for row in rows) for k in range(4)]
    for row in rows:
        print("  ".join(cell.ljust(w) for cell, w in zip(row[:4], widths)) + "  " + row[4])
    return 0


def _check_json_target(path: str, overwrite: bool) -> None:
    """Refuse a ``check --json`` path that cannot take the file, before any check runs.

    An existing file is replaced only with ``--overwrite``, as ``convert-smpl``'s DST.
    """
    target = Path(path)
    if not path or target.is_dir():
        raise ValueError(f"--json: expected the path of a file to write, got {path!r}"
                         + (", which is a folder" if path else ""))
    if (target.exists() or target.is_symlink()) and not overwrite:
        raise ValueError(f"--json: expected a new file, got {path}, which exists; pass "
                         "--overwrite to replace it")
    parent = Path(os.path.abspath(target)).parent
    if not parent.is_dir():
        raise ValueError(f"--json: expected a file in an existing folder, got {path!r}, "
                         f"but {parent} is not a folder")
    if not os.access(parent, os.W_OK | os.X_OK) or (
            target.exists() and not os.access(target, os.W_OK)):
        raise ValueError(f"--json: expected a file that can be written, got {path!r}, but "
                         "permission is denied")


def _run_check(args: argparse.Namespace) -> int:
    from kornia_tpose.reference import registry

    if args.list:
        return _list_checks()
    known = registry.registered_checks()
    if args.only is not None:
        unknown = [name for name in args.only if name not in known]
        if unknown:
            raise ValueError(f"--only: expected names of checks (see --list), got unknown "
                             f"reference checks {unknown}; known: {sorted(known)}")
    if args.json is not None:
        _check_json_target(args.json, args.overwrite)
    names = args.only if args.only is not None else sorted(known)
    widths = registry.table_widths(names)
    print(registry.format_header(widths), flush=True)
    interactive = sys.stderr.isatty()
    start = time.perf_counter()

    def progress(name: str) -> None:
        if interactive:  # a transient line, overwritten by the result
            print(f"running {name} ...", end="\r", file=sys.stderr, flush=True)

    def report(result: registry.CheckResult) -> None:
        if interactive:
            print("\x1b[2K", end="", file=sys.stderr, flush=True)
        print(registry.format_row(result, widths), flush=True)
        if result.output and (args.verbose or result.verdict == "FAIL"):
            print("\n".join(f"    | {line}" for line in result.output.splitlines()),
                  flush=True)

    results = registry.run_checks(names, seed=args.seed, cases=args.cases,
                                  progress=progress, on_result=report)
    counts = {v: sum(r.verdict == v for r in results) for v in ("PASS", "FAIL", "SKIP")}
    print(f"{counts['PASS']} passed, {counts['FAIL']} failed, {counts['SKIP']} skipped "
          f"in {time.perf_counter() - start:.1f} s (seed {args.seed})")
    if args.json is not None:
        from kornia_tpose.training.commands.output import write_file

        try:  # without --overwrite, a file that appeared during the checks is kept
            write_file(Path(args.json), registry.results_to_json(results, args.seed).encode(),
                       overwrite=args.overwrite)
        except FileExistsError:
            raise FileExistsError(f"--json: expected a new file, got {args.json}, which did "
                                  "not exist when the checks started but does now (another "
                                  "run wrote it?); it was kept and the results were not "
                                  "written: pass --overwrite to replace it") from None
    skipped = [r for r in results if r.verdict == "SKIP"]
    if args.only is not None and skipped:  # asked for by name: not run is not passed
        print(f"kornia-tpose check: --only: {len(skipped)} of the {len(names)} check(s) "
              "named did not run: "
              + ", ".join(f"{r.name} skipped ({r.detail.removeprefix('skipped: ')})"
                          for r in skipped)
              + "; install the missing packages (see --list)", file=sys.stderr)
        return 1
    return 1 if counts["FAIL"] else 0


def _check_convert_target(dst: str) -> None:
    """Refuse a ``convert-smpl`` DST whose folder does not exist (nothing is created).

    As ``check --json``: the command writes into an existing folder, it makes none
    (:func:`~kornia_tpose.body.io.convert_pkl_to_npz` itself, for its callers, creates
    the missing ones). An empty DST, and a file on the path, are the library's to name.
    """
    parent = Path(os.path.abspath(dst)).parent
    if not dst or parent.is_dir():
        return
    nearest = parent
    while not (nearest.exists() or nearest.is_symlink()):
        nearest = nearest.parent
    if nearest.is_dir():  # missing folders on the way, not a file
        raise ValueError(f"dst: expected a file in an existing folder, got {dst}, but "
                         f"{parent} does not exist")


def _run_convert(args: argparse.Namespace) -> int:
    from kornia_tpose.body.io import SMPLFileError, convert_pkl_to_npz

    _check_convert_target(args.dst)
    try:
        convert_pkl_to_npz(args.src, args.dst, overwrite=bool(args.overwrite))
    except (ValueError, OSError, pickle.UnpicklingError) as error:
        # the library names its arguments (src, dst), and load_smpl_arrays its ``path``:
        # SRC; so do the model's own errors (its arrays), which name no argument
        if isinstance(error, SMPLFileError) and not str(error).startswith("path: "):
            raise ValueError(f"src: {error}") from error
        # imported on an error only: it imports kornia_tpose.training (seconds)
        from kornia_tpose.training.commands.output import option_names

        with option_names({"path": "src"}):
            raise
    print(f"wrote {args.dst}")
    return 0


#: The subcommands whose interruption (Ctrl-C, SIGTERM) is a clean exit: their outputs
#: are written through temporary files, removed by the clean-ups an interruption runs
#: (``train`` names its last checkpoint).
_INTERRUPTIBLE = ("convert-smpl", "demo", "fit", "train")

#: Exit statuses of an interrupted subcommand (the shell's 128 + signal number).
EXIT_INTERRUPTED = 128 + signal.SIGINT
EXIT_TERMINATED = 128 + signal.SIGTERM


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised in the main thread.

    A ``KeyboardInterrupt``, so that the same clean-ups run as for Ctrl-C, and
    ``except Exception`` does not swallow it.
    """


@contextlib.contextmanager
def _sigterm_raises() -> Iterator[None]:
    """Within the block, SIGTERM raises :class:`Terminated` in the main thread.

    A second SIGTERM, during the clean-ups, is ignored. The previous handler is back
    afterwards. Outside the main thread (where handlers cannot be set) nothing changes.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, frame: object) -> None:
        signal.signal(signal.SIGTERM, signal.SIG_IGN)  # let the clean-ups finish
        raise Terminated()

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, signal.SIG_DFL if previous is None else previous)


class _Stdout:
    """Standard output that, once writing to it fails, records the error and goes on.

    The commands' products are their files; what they print is a report of them. A
    report that cannot be written (``> /dev/full``, a closed pipe) does not throw the
    work away: the command finishes (its outputs complete, as without the failure),
    and :func:`main` then says that writing to standard output failed, with a nonzero
    exit status. After the failure, what is printed is dropped (and the file
    descriptor pointed at ``/dev/null``, so that the interpreter's last flush does not
    fail again).
    """

    def __init__(self, stream) -> None:
        self._stream = stream
        self.error: OSError | None = None

    def _failed(self, error: OSError) -> None:
        self.error = error
        if self._stream is sys.__stdout__:
            with contextlib.suppress(OSError, ValueError, AttributeError):
                devnull = os.open(os.devnull, os.O_WRONLY)
                os.dup2(devnull, self._stream.fileno())
                os.close(devnull)

    def write(self, text: str) -> int:
        if self.error is None:
            try:
                return self._stream.write(text)
            except OSError as error:
                self._failed(error)
        return len(text)

    def flush(self) -> None:
        if self.error is None:
            try:
                self._stream.flush()
            except OSError as error:
                self._failed(error)

    def __getattr__(self, name: str):
        return getattr(self._stream, name)


def _stdout_failed(args: argparse.Namespace, error: OSError) -> str:
    """The line saying that writing to standard output failed, and what was written."""
    written = {"convert-smpl": f"{getattr(args, 'dst', '')} is written",
               "fit": f"the outputs are written to {getattr(args, 'out', '')}",
               "demo": f"the outputs are written to {getattr(args, 'out', '')}",
               "train": f"the outputs are in {getattr(args, 'out', '')}",
               "check": f"the results are written to {getattr(args, 'json', None)}"
               if getattr(args, "json", None) else "the checks ran"}.get(args.command)
    return (f"kornia-tpose {args.command}: error: writing to standard output failed "
            f"({error.strerror or error}), so what the command printed is incomplete"
            + (f"; otherwise it succeeded: {written}" if written else ""))


def _check_cache_variable(command: str) -> None:
    """Refuse a ``$KORNIA_TPOSE_CACHE`` that cannot be a folder, naming the variable.

    ``demo``, ``fit`` and ``train`` keep the synthetic model (and Anny's files) there;
    it is made where missing, so a file on its path would fail deep in the run.
    """
    value = os.environ.get("KORNIA_TPOSE_CACHE")
    if command not in ("demo", "fit", "train") or not value:
        return
    path = Path(value)
    nearest = path
    while not (nearest.exists() or nearest.is_symlink()) and nearest != nearest.parent:
        nearest = nearest.parent
    if nearest.exists() and not nearest.is_dir():
        where = "which is a file" if nearest == path else f"but {nearest} is a file"
        raise ValueError(f"KORNIA_TPOSE_CACHE: expected a folder (or a path where one can be "
                         f"made) for the cache, got {value}, {where}; point the variable "
                         "at a folder, or unset it")


def _dispatch(args: argparse.Namespace) -> int:
    if args.command == "check":
        return _run_check(args)
    if args.command == "convert-smpl":
        return _run_convert(args)
    if args.command == "demo":
        from kornia_tpose.training.commands import demo

        return demo.run_demo(args)
    if args.command == "train":
        try:
            import pytorch_lightning  # noqa: F401 (the train extra's)
        except ImportError as error:
            if error.name != "pytorch_lightning":
                raise
            raise ImportError("train: needs PyTorch Lightning, which is not installed: "
                              "pip install 'kornia-tpose[train]' (fit, demo and check run "
                              "without it)") from None
        from kornia_tpose.training.commands import train

        return train.run_train(args)
    from kornia_tpose.training.commands import fit

    return fit.run_fit(args)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``kornia-tpose``; returns the exit status.

    0: success; 1: ``check`` found a failing check, or a check named by ``--only`` was
    skipped (a package it needs is missing); 2: an error (one line on stderr), writing
    to standard output failing included (the command runs to its end all the same and
    the line says what it wrote: see ``_Stdout``);
    for ``demo``, ``fit``, ``train`` and ``convert-smpl``, 130 on Ctrl-C and 143 on
    SIGTERM (one line saying what was written: nothing, unless the line says
    otherwise; ``train`` names its last checkpoint).
    """
    args = build_parser().parse_args(argv)
    interruptible = args.command in _INTERRUPTIBLE
    stdout = sys.stdout = _Stdout(sys.stdout)
    try:
        _check_cache_variable(args.command)
        with _sigterm_raises() if interruptible else contextlib.nullcontext():
            status = _dispatch(args)
        stdout.flush()
        if stdout.error is not None:
            print(_stdout_failed(args, stdout.error), file=sys.stderr)
            return status or 2
        return status
    except (ValueError, OSError, ImportError, pickle.UnpicklingError) as error:
        also = "" if stdout.error is None else (
            f" (writing to standard output failed too: "
            f"{stdout.error.strerror or stdout.error})")
        print(f"kornia-tpose {args.command}: error: {error}{also}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as interrupt:
        if not interruptible:
            raise
        terminated = isinstance(interrupt, Terminated)
        kept = interrupt.args[0] if interrupt.args and isinstance(interrupt.args[0], str) \
            else "nothing written"
        print(f"kornia-tpose {args.command}: {'terminated' if terminated else 'interrupted'}"
              f"; {kept}", file=sys.stderr)
        return EXIT_TERMINATED if terminated else EXIT_INTERRUPTED
    finally:
        sys.stdout = stdout._stream


if __name__ == "__main__":
    sys.exit(main())
