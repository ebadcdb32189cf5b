"""The ``kornia-tpose`` command: ``demo``, ``fit``, ``train``, ``check`` and ``convert-smpl``.

Each subcommand imports what it needs when it runs, so ``kornia-tpose --help`` is
fast and a missing optional package only affects the subcommand that needs it.
"""

from __future__ import annotations

import argparse
import math
import pickle
import sys
from collections.abc import Callable, Sequence

__all__ = ["build_parser", "main"]


class _Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line on stderr (exit status 2)."""

    def error(self, message: str):  # noqa: D102 (argparse's)
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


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


def _weight(text: str) -> float:
    """An argparse ``type=``: a finite number ``>= 0``."""
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value >= 0):
        raise argparse.ArgumentTypeError(f"expected a finite number >= 0, got {text!r}")
    return value


def _device(text: str) -> str:
    """An argparse ``type=``: a torch device that exists here (kept as given)."""
    from kornia_tpose.training.fit_command import parse_device

    try:
        parse_device(text)
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error).removeprefix("--device: ")) from None
    return text


def _add_body_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--body", choices=("auto", "anny", "synthetic", "smpl"), default="auto",
        help="body model: 'smpl' needs --smpl-path and --uv-obj; 'auto' uses Anny when "
        "it is installed, else the synthetic SMPL-layout body (default: auto)",
    )
    parser.add_argument("--smpl-path", help="an SMPL model file (.pkl or .npz)")
    parser.add_argument("--uv-obj", help="the UV layout (.obj with vt) of --smpl-path")
    parser.add_argument("--device", type=_device, default=None,
                        help="torch device (default: cuda when available, else cpu)")
    parser.add_argument("--threads", type=_integer(1), default=1,
                        help="CPU threads for torch (default: 1, the fastest on a shared "
                        "machine)")


def _add_train_options(parser: argparse.ArgumentParser) -> None:
    """The options of ``kornia-tpose train``."""
    data = parser.add_argument_group("data (default: the synthetic benchmark)")
    data.add_argument("--data", help="a data folder (annotations.json + images)")
    data.add_argument("--npz", help="a SPIN annotation .npz (needs --image-root)")
    data.add_argument("--val-npz", help="a SPIN .npz to validate on (with 3D joints)")
    data.add_argument("--image-root", help="the folder SPIN's imgname is relative to")
    data.add_argument("--subjects", type=_integer(1), default=32,
                      help="synthetic training subjects (default 32)")
    data.add_argument("--views", type=_integer(1), default=1,
                      help="synthetic views per frame (default 1)")
    data.add_argument("--grouping", choices=("clip", "instant"), default="clip",
                      help="groups of the consistency terms: the frames of a clip, or the "
                      "views of an instant (multi-view)")
    data.add_argument("--image-size", type=_integer(8, 1024), default=64,
                      help="side of the images (default 64)")
    train = parser.add_argument_group("training")
    train.add_argument("--out", default="kornia_tpose_train", help="output folder")
    train.add_argument("--steps", type=_integer(1), default=1500,
                       help="regressor updates (default 1500)")
    train.add_argument("--groups-per-batch", type=_integer(1), default=4)
    train.add_argument("--lr", type=_weight, default=1e-3)
    train.add_argument("--regressor", choices=("keypoints", "image"), default="keypoints")
    train.add_argument("--checkpoint-every", type=_integer(1), default=500,
                       help="regressor updates between checkpoints (default 500)")
    train.add_argument("--resume", help="a checkpoint to go on from")
    train.add_argument("--seed", type=_integer(0), default=0)
    losses = parser.add_argument_group("loss weights")
    losses.add_argument("--keypoints-weight", type=_weight, default=1.0)
    losses.add_argument("--texture-weight", type=_weight, default=1.0)
    losses.add_argument("--shape-weight", type=_weight, default=0.1)
    losses.add_argument("--mesh-weight", type=_weight, default=0.0,
                        help="mesh consistency (calibrated multi-view groups)")
    losses.add_argument("--adversarial-weight", type=_weight, default=0.01)
    losses.add_argument("--joints3d-weight", type=_weight, default=0.0,
                        help="3D joints of the samples that have them")
    losses.add_argument("--smpl-weight", type=_weight, default=0.0,
                        help="SMPL pose and betas of the samples that have them")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``kornia-tpose`` command."""
    parser = _Parser(
        prog="kornia-tpose", description="TexturePose supervision for human mesh estimation."
    )
    sub = parser.add_subparsers(dest="command", required=True)

    demo = sub.add_parser(
        "demo", help="the Table 1 ablation of the paper on the synthetic benchmark",
        description="Fit held-out synthetic clips three ways: (a) 2D keypoints + "
        "adversarial prior, (b) + texture and shape consistency, (c) 3D supervision; "
        "print MPJPE / PA-MPJPE and write results, textures, overlays and loss curves.",
    )
    demo.add_argument("--out", default="kornia_tpose_demo", help="output folder")
    demo.add_argument("--steps", type=int, default=None, help="fitting steps per run")
    demo.add_argument("--seeds", type=int, default=3, help="number of seeds (default: 3)")
    demo.add_argument("--data", default=None,
                      help="a data folder (see docs/demo.rst) instead of the synthetic one")
    demo.add_argument("--protocol", choices=("both", "monocular", "multiview"), default="both",
                      help="the monocular clips (Table 1), the multi-view instants (Table 5) "
                      "or both (default; 'multiview' still runs the monocular table first)")
    demo.add_argument("--quick", action="store_true",
                      help="a tiny configuration (smoke test, about a minute)")
    _add_body_options(demo)

    fit = sub.add_parser("fit", help="fit body parameters to a folder of images + keypoints")
    fit.add_argument("data", help="data folder (see docs/demo.rst for the layout)")
    fit.add_argument("--out", default="kornia_tpose_fit",
                     help="output folder: written only when the fit succeeds, all at once "
                     "(a new or empty folder unless --overwrite)")
    fit.add_argument("--overwrite", action="store_true",
                     help="replace an existing, non-empty --out (once the new outputs are "
                     "complete)")
    fit.add_argument("--steps", type=_integer(1), default=150, help="Adam steps (>= 1)")
    fit.add_argument("--size", type=_integer(8, 4096), default=64,
                     help="image side the images are resized to (8 to 4096)")
    fit.add_argument("--texture-weight", type=_weight, default=None,
                     help="texture consistency weight, finite and >= 0 (default: the demo's)")
    _add_body_options(fit)

    train = sub.add_parser(
        "train", help="train a regressor with the TexturePose losses (Lightning)",
        description="Train a keypoint or image regressor with TexturePoseModule on the "
        "synthetic benchmark, a data folder or a SPIN .npz; checkpoints, --resume and "
        "OUT/results.json.",
    )
    _add_train_options(train)
    _add_body_options(train)

    check = sub.add_parser("check", help="run the reference-correctness checks")
    check.add_argument("--seed", type=int, default=0)
    check.add_argument("--cases", type=int, default=None, help="cases per check")
    check.add_argument("--json", default=None, help="also write the results as JSON here")
    check.add_argument("--only", nargs="*", default=None, help="names of checks to run")

    convert = sub.add_parser("convert-smpl", help="convert an SMPL .pkl into a clean .npz")
    convert.add_argument("src", help="the .pkl model file")
    convert.add_argument("dst", help="the .npz to write")
    return parser


def _run_check(args: argparse.Namespace) -> int:
    from kornia_tpose.reference import registry

    results = registry.run_checks(
        args.only, seed=args.seed, cases=args.cases,
        progress=lambda name: print(f"running {name} ...", file=sys.stderr),
    )
    print(registry.format_table(results))
    if args.json:
        with open(args.json, "w") as handle:
            handle.write(registry.results_to_json(results, args.seed))
    failed = [r for r in results if not r.passed and not r.detail.startswith("skipped")]
    return 1 if failed else 0


def _run_convert(args: argparse.Namespace) -> int:
    from kornia_tpose.body.io import convert_pkl_to_npz

    convert_pkl_to_npz(args.src, args.dst)
    print(f"wrote {args.dst}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``kornia-tpose``; returns the exit status."""
    args = build_parser().parse_args(argv)
    try:
        if args.command == "check":
            return _run_check(args)
        if args.command == "convert-smpl":
            return _run_convert(args)
        if args.command == "demo":
            from kornia_tpose.training import demo

            return demo.run_demo(args)
        if args.command == "train":
            from kornia_tpose.training import train_command

            return train_command.run_train(args)
        from kornia_tpose.training import fit_command

        return fit_command.run_fit(args)
    except (ValueError, OSError, ImportError, pickle.UnpicklingError) as error:
        print(f"kornia-tpose {args.command}: error: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
