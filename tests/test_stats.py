"""The statistical checks' bounds: a correct submission fails less than once in a million
gradings, and the wrong answers they are there for do not pass."""

from __future__ import annotations

import numpy as np
import pytest

from grader.checks.stats import false_fail_rate
from grader.labs.lab3.questions import q2, q4
from grader.labs.lab3.stats import FALSE_FAIL_RATE, PER_DECISION, STATISTICAL_DECISIONS, bounds

# (rows, the rate a correct answer has, rates that wrong answers have), as the checks use them
DECISIONS = {
    "Q2 p_random=1: share of 1s": (q2.NUM_RANDOM_CALLS, 0.5, [0.0, 1.0, 0.4, 0.6]),
    # against the contract's sensible action: never random (0), random with the wrong rate, or
    # always the opposite action (1)
    "Q2 p_random=1: changed actions": (q2.NUM_RANDOM_CALLS, 0.5, [0.0, 0.25, 0.4, 1.0]),
    # p_random/2 of the actions differ from the sensible one; forgetting the /2 or using p twice
    "Q2 p_random=0.5: changed actions": (q2.NUM_RANDOM_CALLS, 0.25, [0.0, 0.125, 0.5]),
    "Q4 p_random=0.5: random actions": (q4.MAX_POLICY_ROWS, 0.25, [0.0, 0.125, 0.5]),
}


def pass_rate(n: int, rate: float, low: int, high: int) -> float:
    if rate in (0.0, 1.0):
        count = round(rate * n)
        return float(low <= count <= high)
    return 1.0 - false_fail_rate(n, rate, low, high)


def test_one_grading_fails_a_correct_submission_less_than_once_in_a_million():
    assert len(DECISIONS) == STATISTICAL_DECISIONS
    total = 0.0
    for n, p, _ in DECISIONS.values():
        low, high = bounds(n, p)
        assert false_fail_rate(n, p, low, high) <= PER_DECISION
        total += false_fail_rate(n, p, low, high)
    assert total < FALSE_FAIL_RATE


@pytest.mark.parametrize("name", sorted(DECISIONS))
def test_the_wrong_rates_are_caught(name):
    n, p, wrong_rates = DECISIONS[name]
    low, high = bounds(n, p)
    for rate in wrong_rates:
        limit = 0.2 if abs(rate - p) < 0.15 else 1e-6  # near misses are caught most of the time
        assert pass_rate(n, rate, low, high) < limit, (name, rate)


def test_two_episodes_of_a_correct_collect_data_start_alike_less_than_once_in_a_billion():
    # Q4's seeded-reset check fails a run whose episodes (or two calls' first episodes) start from
    # the same state, to the replay's tolerance. A correct run's starts are independent uniform
    # draws in [-RESET_BOUND, RESET_BOUND]^4: a pair matches in one variable with probability at
    # most 2 * tolerance / (2 * RESET_BOUND).
    rng = np.random.default_rng(0)
    inputs = [q4.make_inputs(rng, None) for _ in range(50)]
    most = max(sum(run["num_episodes"] for run in i["runs"]) for i in inputs)
    tolerance = q4.TOLERANCE["atol"] + q4.TOLERANCE["rtol"] * q4.RESET_BOUND
    per_pair = (2 * tolerance / (2 * q4.RESET_BOUND)) ** 4
    pairs = most * (most - 1) / 2
    assert pairs * per_pair < 1e-9 < FALSE_FAIL_RATE
