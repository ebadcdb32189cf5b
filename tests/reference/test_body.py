import pytest

from kornia_tpose.reference.registry import registered_checks

pytest.importorskip("smplx")
from kornia_tpose.reference.body import check_smpl_vs_smplx  # noqa: E402


def test_smpl_vs_smplx_passes():
    result = check_smpl_vs_smplx(seed=0, cases=3)  # the three genders
    print(f"{result.name}: {result.agreement:.3g} ({result.metric}), {result.tolerance}; "
          f"{result.detail}")
    assert result.cases == 3
    assert result.passed, result
    assert result.agreement > 0  # a real comparison happened (not an identical code path)


def test_body_check_is_registered():
    assert registered_checks()["smpl_vs_smplx"].func is check_smpl_vs_smplx
