"""The demo's results table: its warnings, with and without ``--quick``."""

from kornia_tpose.training.commands.demo import QUICK_WARNING, format_results

NOT_BETTER = "warning: (c) 3D supervision is not better than (a)"


def _runs(c: float) -> dict:
    return {"runs": {r: {"label": r, "mpjpe": [v], "pa_mpjpe": [v]}
                     for r, v in (("a", 50.0), ("b", 40.0), ("c", c))}}


def test_quick_tables_warn_when_3d_supervision_is_not_better():
    lines = format_results(_runs(60.0), quick=True).splitlines()
    (warning,) = [line for line in lines if line.startswith(NOT_BETTER)]
    assert "--quick" in warning and "too small" in warning
    assert lines[-1] == QUICK_WARNING


def test_full_tables_warn_that_the_fits_have_not_converged():
    lines = format_results(_runs(60.0)).splitlines()
    (warning,) = [line for line in lines if line.startswith(NOT_BETTER)]
    assert "not converged" in warning and "--quick" not in warning
    assert QUICK_WARNING not in lines


def test_no_comparison_warning_when_3d_supervision_is_better():
    for quick in (False, True):
        assert NOT_BETTER not in format_results(_runs(5.0), quick=quick)


def test_a_table_without_row_c_has_no_comparison_warning():
    runs = _runs(60.0)
    del runs["runs"]["c"]
    assert NOT_BETTER not in format_results(runs, quick=True)


def test_the_share_of_the_gap_only_where_there_is_a_gap():
    """With (c) worse than (a) the table printed "(b) closes -150.6% of the (a)-(c) gap",
    a number without meaning; with (c) better it is (a - b) / (a - c)."""
    worse = format_results(_runs(60.0))
    assert "% of the (a)-(c) gap" not in worse
    assert "(b) beats (a) on every seed: yes (no share of the (a)-(c) gap: there is none)" \
        in worse
    better = format_results(_runs(10.0))  # (50 - 40) / (50 - 10)
    assert "(b) closes 25.0% of the (a)-(c) gap in PA-MPJPE; beats (a) on every seed: yes" \
        in better
