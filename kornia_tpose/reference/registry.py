"""The registry of reference-correctness checks.

A reference check compares one piece of the library with an independent
implementation (smplx, open3d ray casting, OpenCV, scipy) on random cases drawn from a
seed and returns a :class:`CheckResult`. Checks live beside the layer they check
(``kornia_tpose/reference/<layer>.py``) and register themselves with
:func:`reference_check`. ``kornia-tpose check`` runs them all on random cases drawn
from a seed (0 unless ``--seed``): each check from :func:`check_seed` of that seed and
its own name, so a check run alone (``--only NAME``) draws the cases it draws in the
full run. The test suite runs the same functions on a fixed seed.
"""

from __future__ import annotations

import contextlib
import importlib
import importlib.util
import io
import json
import math
import os
import sys
import tempfile
import time
import traceback
import zlib
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field

__all__ = [
    "CheckResult",
    "ReferenceCheck",
    "check_seed",
    "reference_check",
    "registered_checks",
    "run_checks",
    "format_header",
    "format_row",
    "format_table",
    "results_to_json",
    "table_widths",
]

#: The modules that hold checks, imported on first use.
CHECK_MODULES = (
    "kornia_tpose.reference.body",
    "kornia_tpose.reference.geometry",
    "kornia_tpose.reference.render",
    "kornia_tpose.reference.texture",
    "kornia_tpose.reference.metrics",
    "kornia_tpose.reference.anny",
)


@dataclass
class CheckResult:
    """The outcome of one reference check.

    Attributes:
        name: the check's registered name.
        cases: how many random cases were compared.
        agreement: the measured figure: the worst error, or a fraction of agreeing
            items, as ``metric`` says (the table's ``measured`` column).
        tolerance: the bound the figure is held to, as text (``">= 0.995"``, ``"<= 1e-5"``).
        passed: whether the figure meets the bound in every case.
        metric: what ``agreement`` measures, with its unit (the table's last column).
        detail: optional extra information (worst case, seed).
        seconds: how long the check ran (set by :func:`run_checks`; NaN otherwise).
        output: what the check wrote to stdout and stderr while :func:`run_checks` ran
            it (third-party banners and warnings: smplx, warp), kept out of the
            terminal.
    """

    name: str
    cases: int
    agreement: float
    tolerance: str
    passed: bool
    metric: str = ""
    detail: str = ""
    seconds: float = math.nan
    output: str = ""

    @property
    def verdict(self) -> str:
        """``"PASS"``, ``"FAIL"`` or ``"SKIP"`` (a required package is missing)."""
        if self.passed:
            return "PASS"
        return "SKIP" if self.detail.startswith("skipped") else "FAIL"


@dataclass
class ReferenceCheck:
    """A registered check: ``func(seed, cases) -> CheckResult``."""

    name: str
    func: Callable[[int, int], CheckResult]
    cases: int
    requires: tuple[str, ...] = field(default_factory=tuple)

    def available(self) -> bool:
        """Whether every package the check needs is importable."""
        return all(importlib.util.find_spec(m) is not None for m in self.requires)


_REGISTRY: dict[str, ReferenceCheck] = {}


def reference_check(
    name: str, *, cases: int, requires: Sequence[str] = ()
) -> Callable[[Callable[[int, int], CheckResult]], Callable[[int, int], CheckResult]]:
    """Register ``func(seed, cases) -> CheckResult`` under ``name``.

    Args:
        name: a unique, descriptive name (``"rasterizer_vs_open3d"``).
        cases: the default number of random cases.
        requires: the modules the check imports (the check is skipped, and reported as
            skipped, when one is missing).
    """

    def decorate(func: Callable[[int, int], CheckResult]) -> Callable[[int, int], CheckResult]:
        if name in _REGISTRY and _REGISTRY[name].func is not func:
            raise ValueError(f"name: a reference check named {name!r} is already registered")
        _REGISTRY[name] = ReferenceCheck(name, func, cases, tuple(requires))
        return func

    return decorate


def registered_checks() -> dict[str, ReferenceCheck]:
    """Import every check module and return the registry (name -> check)."""
    for module in CHECK_MODULES:
        if importlib.util.find_spec(module) is not None:
            importlib.import_module(module)
    return dict(_REGISTRY)


def check_seed(seed: int, name: str) -> int:
    """The seed check ``name`` draws its cases from in a run on ``seed``.

    ``seed + zlib.crc32(name)``: it depends on the run's seed and the check's own name
    only, not on which other checks run or in what order, so that a check run alone
    (``kornia-tpose check --only NAME --seed N``) repeats the cases it had in the full
    run on seed ``N``, and adding a check changes no other check's cases.

    Example:
        >>> check_seed(0, "camera_vs_opencv") == check_seed(0, "camera_vs_opencv")
        True
        >>> check_seed(1, "camera_vs_opencv") - check_seed(0, "camera_vs_opencv")
        1
    """
    return seed + zlib.crc32(name.encode("utf-8"))


def _run_quietly(func: Callable[[], CheckResult]) -> tuple[CheckResult, str]:
    """Run ``func`` with stdout and stderr captured, Python and file-descriptor level.

    Third-party code inside the checks prints: smplx warns on every model it builds,
    warp prints a banner from Python and a CUDA warning from its native library. The
    text is returned instead of reaching the terminal.
    """
    buffer = io.StringIO()
    with tempfile.TemporaryFile() as native:
        saved = []
        for stream in (sys.stdout, sys.stderr, sys.__stdout__, sys.__stderr__):
            if stream is not None:
                stream.flush()
        for fd in (1, 2):
            try:
                saved.append((fd, os.dup(fd)))
            except OSError:  # no such descriptor (an embedded interpreter)
                continue
            os.dup2(native.fileno(), fd)
        try:
            with contextlib.redirect_stdout(buffer), contextlib.redirect_stderr(buffer):
                result = func()
        finally:
            for stream in (sys.__stdout__, sys.__stderr__):
                if stream is not None:
                    stream.flush()
            for fd, copy in saved:
                os.dup2(copy, fd)
                os.close(copy)
            native.seek(0)
            written = native.read().decode(errors="replace")
    return result, (buffer.getvalue() + written).strip("\n")


def run_checks(
    names: Sequence[str] | None = None,
    seed: int = 0,
    cases: int | None = None,
    progress: Callable[[str], None] | None = None,
    on_result: Callable[[CheckResult], None] | None = None,
) -> list[CheckResult]:
    """Run the named checks (all when ``None``) and return their results.

    A check whose required packages are missing gives a result with ``passed=False``
    and ``detail="skipped: ..."``, so that a missing reference never reads as a pass.
    A check that raises gives a failed result with the exception in ``detail`` and
    the traceback in ``output``; the other checks still run. What a check prints is
    kept in its result's ``output``, not shown.

    Args:
        names: the checks to run, or ``None`` for all, in name order.
        seed: the seed of the run; each check draws its cases from
            :func:`check_seed` of it and the check's name (whatever else runs).
        cases: cases per check, or ``None`` for each check's default.
        progress: called with a check's name before it runs.
        on_result: called with each result as soon as its check finishes.
    """
    registry = registered_checks()
    if names is None:
        names = sorted(registry)
    unknown = [n for n in names if n not in registry]
    if unknown:
        raise ValueError(f"names: unknown reference checks {unknown}; known: {sorted(registry)}")
    results = []
    for name in names:
        check = registry[name]
        if progress is not None:
            progress(name)
        start = time.perf_counter()
        if not check.available():
            missing = [m for m in check.requires if importlib.util.find_spec(m) is None]
            result = CheckResult(name, 0, float("nan"), "", False,
                                 detail=f"skipped: needs {missing}; pip install "
                                        f"{' '.join(missing)}")
        else:
            def call(check=check) -> CheckResult:
                try:
                    return check.func(check_seed(seed, check.name), cases or check.cases)
                except Exception as error:  # one broken check must not hide the others
                    print(traceback.format_exc(), file=sys.stderr)
                    return CheckResult(check.name, 0, float("nan"), "", False,
                                       detail=f"error: {type(error).__name__}: {error}")

            result, output = _run_quietly(call)
            result.output = output
        result.seconds = time.perf_counter() - start
        results.append(result)
        if on_result is not None:
            on_result(result)
    return results


_HEADER = ("check", "cases", "result", "seconds", "measured", "bound", "measured quantity")


def table_widths(names: Sequence[str]) -> list[int]:
    """Column widths for the table of the checks ``names`` (known before they run).

    The bound column is 24 wide; a longer bound widens its own row only.
    """
    return [max([len(_HEADER[0]), *map(len, names)]), 5, 6, 7, 11, 24]


def format_header(widths: Sequence[int]) -> str:
    """The table's header line and its rule, for :func:`format_row` rows."""
    cells = ["  ".join(h.ljust(w) for h, w in zip(_HEADER, widths)) + "  " + _HEADER[-1]]
    cells.append("  ".join("-" * w for w in widths) + "  " + "-" * len(_HEADER[-1]))
    return "\n".join(cells)


def format_row(result: CheckResult, widths: Sequence[int]) -> str:
    """One result as a table row (``widths`` from :func:`table_widths`).

    Columns: the check, the cases compared, PASS / FAIL / SKIP, the time it took, the
    measured figure (an error or a fraction, see the last column), the bound it is
    held to, and what the figure measures; a skipped or broken check shows why in
    the last column.
    """
    seconds = "" if math.isnan(result.seconds) else f"{result.seconds:.1f}"
    measured = "" if math.isnan(result.agreement) else f"{result.agreement:.6g}"
    last = result.metric if result.verdict == "PASS" or not result.detail else (
        f"{result.metric} ({result.detail})" if result.metric else result.detail)
    cells = (result.name, str(result.cases), result.verdict, seconds, measured,
             result.tolerance)
    return "  ".join(c.ljust(w) for c, w in zip(cells, widths)) + "  " + last


def format_table(results: Sequence[CheckResult]) -> str:
    """Format results as a plain-text table (see :func:`format_row` for the columns)."""
    widths = table_widths([r.name for r in results])
    widths[-1] = max([len(_HEADER[-2]), *(len(r.tolerance) for r in results)])
    return "\n".join([format_header(widths), *(format_row(r, widths) for r in results)])


def results_to_json(results: Sequence[CheckResult], seed: int) -> str:
    """Serialise results (and the seed) as JSON text."""
    return json.dumps({"seed": seed, "results": [asdict(r) for r in results]}, indent=2)
