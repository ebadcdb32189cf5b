"""What the property tests share: hypothesis' settings, the dtypes and their epsilons.

Every property runs ``derandomize=True`` (the same examples on every run and machine, so
that CI is reproducible; a failure found once is replayed from hypothesis' example
database) with no deadline (the first call of a kernel pays its setup).
"""

from __future__ import annotations

import numpy as np
import torch
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st

#: The dtypes each property is checked in; float32 results are compared with the float64
#: reference of the same float32 inputs.
DTYPES = [torch.float64, torch.float32]

#: Machine epsilon per dtype: the unit the tolerances are derived in.
EPS = {torch.float64: float(np.finfo(np.float64).eps),
       torch.float32: float(np.finfo(np.float32).eps)}


def property_settings(max_examples: int, *extra_checks: HealthCheck) -> settings:
    """The settings of one file's properties: ``max_examples`` each, reproducible."""
    return settings(max_examples=max_examples, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.too_slow, *extra_checks])


#: Magnitudes below this are drawn as 0 by :func:`normal_floats`.
FLUSH_BELOW = 1e-18


def _flush(value: float) -> float:
    return 0.0 if abs(value) < FLUSH_BELOW else value


def normal_floats(low: float, high: float) -> st.SearchStrategy[float]:
    """Finite floats in ``[low, high]``, those below 1e-18 in magnitude drawn as 0.

    Their float32 casts (below 1.2e-38) or squares (below 1e-19) would be subnormal,
    where a tolerance relative to the dtype's epsilon means nothing (a subnormal keeps
    fewer significant bits); zero, and every magnitude above, is still drawn. The
    benchmarks flush their synthetic arrays the same way.
    """
    return st.floats(low, high, allow_nan=False, allow_infinity=False).map(_flush)
