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


@pytest.mark.anny
def test_the_mean_bound_is_judged_from_16_cases_on(anny_cache, monkeypatch):
    """One drawn phenotype may exceed the distribution's mean bound (5.95 mm at seed 0)."""
    import kornia_tpose.reference.anny as module

    one = check_anny_shape_linearisation(seed=0, cases=1)
    assert one.passed and "not judged: fewer than 16 cases" in one.detail, one
    monkeypatch.setattr(module, "LINEARISATION_MEAN_TOLERANCE_MM", 0.1)  # any mean fails
    assert not check_anny_shape_linearisation(seed=0, cases=16).passed
    assert check_anny_shape_linearisation(seed=0, cases=1).passed
