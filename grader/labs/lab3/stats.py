"""Lab 3's statistical decisions: a correct submission fails one of them less than once in a
million gradings.

One grading makes STATISTICAL_DECISIONS such decisions (Q2: the count of 1s and the count of
changed actions at p_random = 1, the count of changed actions at 0.5; Q4: the rate of random
actions in the collected data); each gets an equal share of the million-to-one budget.
"""

from __future__ import annotations

from grader.checks.stats import binomial_bounds, per_decision

FALSE_FAIL_RATE = 1e-6  # for one grading, all its statistical decisions together
STATISTICAL_DECISIONS = 4
PER_DECISION = per_decision(FALSE_FAIL_RATE, STATISTICAL_DECISIONS)


def bounds(n: int, p: float) -> tuple[int, int]:
    """The counts, of n draws at rate p, that a correct submission is allowed."""
    return binomial_bounds(n, p, PER_DECISION)
