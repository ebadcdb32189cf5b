"""The registry of reference-correctness checks.

A reference check compares one piece of the library with an independent
implementation (smplx, open3d ray casting, OpenCV, scipy) on fresh random cases and
returns a :class:`CheckResult`. Checks live beside the layer they check
(``kornia_tpose/reference/<layer>.py``) and register themselves with
:func:`reference_check`. ``kornia-tpose check`` (or ``python -m benchmarks.reference``)
runs them all on a fresh seed; the test suite runs the same functions on a fixed seed.
"""

from __future__ import annotations

import importlib
import importlib.util
import json
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field

__all__ = [
    "CheckResult",
    "ReferenceCheck",
    "reference_check",
    "registered_checks",
    "run_checks",
    "format_table",
    "results_to_json",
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
        agreement: the measured figure (a fraction of agreeing items, or the worst
            error, as ``metric`` says).
        tolerance: the bound the figure is held to, as text (``">= 0.995"``, ``"<= 1e-5"``).
        passed: whether the figure meets the bound in every case.
        metric: what ``agreement`` measures.
        detail: optional extra information (worst case, seed).
    """

    name: str
    cases: int
    agreement: float
    tolerance: str
    passed: bool
    metric: str = ""
    detail: str = ""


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


def run_checks(
    names: Sequence[str] | None = None,
    seed: int = 0,
    cases: int | None = None,
    progress: Callable[[str], None] | None = None,
) -> list[CheckResult]:
    """Run the named checks (all when ``None``) and return their results.

    A check whose required packages are missing gives a result with ``passed=False``
    and ``detail="skipped: ..."``, so that a missing reference never reads as a pass.
    """
    registry = registered_checks()
    if names is None:
        names = sorted(registry)
    unknown = [n for n in names if n not in registry]
    if unknown:
        raise ValueError(f"names: unknown reference checks {unknown}; known: {sorted(registry)}")
    results = []
    for i, name in enumerate(names):
        check = registry[name]
        if progress is not None:
            progress(name)
        if not check.available():
            missing = [m for m in check.requires if importlib.util.find_spec(m) is None]
            results.append(
                CheckResult(name, 0, float("nan"), "", False, detail=f"skipped: needs {missing}")
            )
            continue
        results.append(check.func(seed + 1000 * i, cases or check.cases))
    return results


def format_table(results: Sequence[CheckResult]) -> str:
    """Format results as a plain-text table: check, cases, agreement, tolerance, result."""
    header = ("check", "cases", "agreement", "metric", "tolerance", "result")
    rows = [header]
    for r in results:
        verdict = "PASS" if r.passed else ("SKIP" if r.detail.startswith("skipped") else "FAIL")
        rows.append(
            (r.name, str(r.cases), f"{r.agreement:.6g}", r.metric, r.tolerance, verdict)
        )
    widths = [max(len(row[k]) for row in rows) for k in range(len(header))]
    lines = ["  ".join(cell.ljust(w) for cell, w in zip(row, widths)) for row in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def results_to_json(results: Sequence[CheckResult], seed: int) -> str:
    """Serialise results (and the seed) as JSON text."""
    return json.dumps({"seed": seed, "results": [asdict(r) for r in results]}, indent=2)
