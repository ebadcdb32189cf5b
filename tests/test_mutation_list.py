"""The mutation check's list of planted bugs matches the code (``benchmarks.mutation``).

The mutation run itself is too slow for CI, but its list drifts when the code it
mutates moves: every mutant's snippet must still occur exactly once, or the next run
stops before it starts. Checked here so that a change that moves such code also moves
its mutant.
"""

from benchmarks.mutation import MUTANTS, check_mutants


def test_every_mutant_snippet_occurs_once_in_the_code():
    assert check_mutants(MUTANTS) == []


def test_the_check_sees_a_snippet_that_moved():
    from dataclasses import replace

    moved = replace(MUTANTS[0], old=MUTANTS[0].old + "# not in the code\n")
    problems = check_mutants([moved])
    assert len(problems) == 1 and "occurs 0 times" in problems[0]
