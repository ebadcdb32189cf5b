import pytest

from kornia_tpose.reference.metrics import check_procrustes_vs_scipy, check_segmentation_vs_count
from kornia_tpose.reference.registry import registered_checks


@pytest.mark.parametrize("check", [check_procrustes_vs_scipy, check_segmentation_vs_count])
def test_metrics_reference_check_passes(check):
    result = check(seed=0, cases=12)
    print(f"{result.name}: {result.agreement:.3g} ({result.metric}), {result.tolerance}")
    assert result.cases == 12
    assert result.passed, result


def test_metrics_checks_are_registered():
    registry = registered_checks()
    assert registry["procrustes_vs_scipy"].func is check_procrustes_vs_scipy
    assert registry["segmentation_vs_count"].func is check_segmentation_vs_count
