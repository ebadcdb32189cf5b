"""The Anny reference checks on a fixed seed (see kornia_tpose/reference/anny.py)."""

import pytest

from kornia_tpose.reference.anny import (
    FORWARD_TOLERANCE,
    check_anny_shape_linearisation,
    check_anny_vs_anny_forward,
)
from kornia_tpose.reference.registry import registered_checks


@pytest.mark.anny
@pytest.mark.parametrize(
    ("check", "cases"),
    [(check_anny_vs_anny_forward, 6), (check_anny_shape_linearisation, 16)],
)
def test_anny_reference_check_passes(anny_cache, check, cases):
    result = check(seed=0, cases=cases)
    print(f"{result.name}: {result.agreement:.3g} ({result.metric}), {result.tolerance}; "
          f"{result.detail}")
    assert result.cases == cases
    assert result.passed, result


def test_anny_checks_are_registered():
    registry = registered_checks()
    assert registry["anny_vs_anny_forward"].func is check_anny_vs_anny_forward
    assert registry["anny_vs_anny_forward"].requires == ("anny",)
    assert registry["anny_shape_linearisation"].func is check_anny_shape_linearisation
    assert FORWARD_TOLERANCE <= 1e-9
