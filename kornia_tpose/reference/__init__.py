"""Reference-correctness checks against independent implementations."""

from kornia_tpose.reference.registry import (
    CheckResult,
    ReferenceCheck,
    format_table,
    reference_check,
    registered_checks,
    results_to_json,
    run_checks,
)

__all__ = [
    "CheckResult",
    "ReferenceCheck",
    "format_table",
    "reference_check",
    "registered_checks",
    "results_to_json",
    "run_checks",
]
