import pytest

from kornia_tpose.reference.geometry import check_camera_vs_opencv, check_rotations_vs_scipy
from kornia_tpose.reference.registry import registered_checks


@pytest.mark.parametrize("check", [check_camera_vs_opencv, check_rotations_vs_scipy])
def test_geometry_reference_check_passes(check):
    result = check(seed=0, cases=6)
    print(f"{result.name}: {result.agreement:.3g} ({result.metric}), {result.tolerance}")
    assert result.cases == 6
    assert result.passed, result


def test_geometry_checks_are_registered():
    registry = registered_checks()
    assert registry["camera_vs_opencv"].func is check_camera_vs_opencv
    assert registry["rotations_vs_scipy"].func is check_rotations_vs_scipy
