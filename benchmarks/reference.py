"""Run every reference-correctness check on fresh random cases and print a table.

    python -m benchmarks.reference [--seed N] [--cases K] [--json out.json] [--only name ...]

Without ``--seed`` a fresh random seed is drawn (and printed, so a run can be
repeated). The exit status is 0 when every check passed, 1 otherwise.
"""

from __future__ import annotations

import argparse
import secrets
import sys
from collections.abc import Sequence
from pathlib import Path

from kornia_tpose.reference import format_table, registered_checks, results_to_json, run_checks


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m benchmarks.reference",
        description="Compare kornia-tpose with independent implementations on random cases.",
    )
    parser.add_argument("--seed", type=int, default=None, help="random seed (default: fresh)")
    parser.add_argument("--cases", type=int, default=None, help="cases per check")
    parser.add_argument("--json", default=None, help="also write the results as JSON here")
    parser.add_argument("--only", nargs="+", default=None, metavar="NAME",
                        help="run only these checks")
    parser.add_argument("--list", action="store_true", help="list the checks and exit")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.list:
        for name, check in sorted(registered_checks().items()):
            print(f"{name}  (cases={check.cases}, needs {list(check.requires) or 'nothing'})")
        return 0
    if args.cases is not None and args.cases < 1:
        raise SystemExit("--cases: expected a positive int")
    seed = secrets.randbelow(2**31) if args.seed is None else args.seed
    print(f"seed: {seed}", flush=True)
    results = run_checks(
        args.only, seed=seed, cases=args.cases,
        progress=lambda name: print(f"running {name} ...", file=sys.stderr, flush=True),
    )
    print(format_table(results))
    if args.json:
        path = Path(args.json)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(results_to_json(results, seed))
        print(f"wrote {path}")
    return 0 if all(r.passed for r in results) else 1


if __name__ == "__main__":
    raise SystemExit(main())
