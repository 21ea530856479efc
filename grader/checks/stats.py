"""Acceptance bounds for the statistical checks, chosen so that a correct submission fails less
than once in a million gradings (two-sided, exact binomial tails).

One grading makes STATISTICAL_DECISIONS such decisions (Q2: the count of 1s and the count of
changed actions at p_random = 1, the count of changed actions at 0.5; Q4: the rate of random
actions in the collected data); each gets an equal share of the million-to-one budget, so by the
union bound all of them together fail a correct submission less than once in a million gradings.
"""

from __future__ import annotations

import math

FALSE_FAIL_RATE = 1e-6  # for one grading, all its statistical decisions together
STATISTICAL_DECISIONS = 4
PER_DECISION = FALSE_FAIL_RATE / STATISTICAL_DECISIONS


def _log_pmf(k: int, n: int, p: float) -> float:
    return (
        math.lgamma(n + 1)
        - math.lgamma(k + 1)
        - math.lgamma(n - k + 1)
        + k * math.log(p)
        + (n - k) * math.log1p(-p)
    )


def binomial_bounds(n: int, p: float, false_fail_rate: float = PER_DECISION) -> tuple[int, int]:
    """Smallest [low, high] such that P(X < low) + P(X > high) <= false_fail_rate for X~Bin(n, p)."""
    pmf = [math.exp(_log_pmf(k, n, p)) for k in range(n + 1)]
    low, tail = 0, 0.0
    while tail + pmf[low] <= false_fail_rate / 2:
        tail += pmf[low]
        low += 1
    high, tail = n, 0.0
    while tail + pmf[high] <= false_fail_rate / 2:
        tail += pmf[high]
        high -= 1
    return low, high


def false_fail_rate(n: int, p: float, low: int, high: int) -> float:
    """The exact probability that a correct answer falls outside [low, high]."""
    inside = sum(math.exp(_log_pmf(k, n, p)) for k in range(low, high + 1))
    return max(0.0, 1.0 - inside)
