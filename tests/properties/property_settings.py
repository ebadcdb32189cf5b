"""What the property tests share: hypothesis' settings, the dtypes and their epsilons.

Every property runs ``derandomize=True`` (the same examples on every run and machine, so
that CI is reproducible; a failure found once is replayed from hypothesis' example
database) with no deadline (the first call of a kernel pays its setup).
"""

from __future__ import annotations

import numpy as np
import torch
from hypothesis import HealthCheck, settings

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
