"""A check draws the same cases whatever else runs (``kornia-tpose check --only NAME``)."""

import zlib

import pytest

from kornia_tpose.reference import registry
from kornia_tpose.reference.registry import CheckResult, ReferenceCheck, check_seed, run_checks


@pytest.fixture
def probes(monkeypatch):
    """Two registered checks that report the seed they were given (in ``detail``)."""
    registry.registered_checks()  # the real checks first, as a run has them

    def probe(name):
        def func(seed: int, cases: int) -> CheckResult:
            return CheckResult(name, cases, 0.0, "", True, detail=f"seed={seed}")

        return func

    for name in ("zz_probe_one", "zz_probe_two"):
        monkeypatch.setitem(registry._REGISTRY, name, ReferenceCheck(name, probe(name), 1))
    return "zz_probe_one", "zz_probe_two"


def test_check_seed_depends_on_the_seed_and_the_name_only():
    assert check_seed(0, "camera_vs_opencv") == zlib.crc32(b"camera_vs_opencv")
    assert check_seed(7, "camera_vs_opencv") == 7 + zlib.crc32(b"camera_vs_opencv")
    assert check_seed(0, "camera_vs_opencv") != check_seed(0, "rotations_vs_scipy")


def test_a_check_gets_its_own_seed_alone_in_any_selection_and_order(probes):
    one, two = probes
    alone = run_checks([two], seed=5)
    after = run_checks([one, "segmentation_vs_count", two], seed=5, cases=1)
    before = run_checks([two, one], seed=5)
    expected = f"seed={check_seed(5, two)}"
    assert alone[0].detail == after[-1].detail == before[0].detail == expected
    assert after[0].detail == before[1].detail == f"seed={check_seed(5, one)}"


def test_a_real_check_alone_repeats_its_cases_in_a_larger_run():
    # camera_vs_opencv's result names the worst case and its random image size
    alone = run_checks(["camera_vs_opencv"], seed=3, cases=3)[0]
    within = run_checks(["rotations_vs_scipy", "camera_vs_opencv"], seed=3, cases=3)[1]
    assert alone.passed and within.passed
    assert (alone.cases, alone.agreement, alone.detail) == (
        within.cases, within.agreement, within.detail)
    direct = registry.registered_checks()["camera_vs_opencv"].func(
        check_seed(3, "camera_vs_opencv"), 3)
    assert (direct.agreement, direct.detail) == (alone.agreement, alone.detail)
