"""Acceptance bounds for statistical checks: how many of n random draws may come out one way
before a correct answer is failed, with two-sided, exact binomial tails.

A lab gives each of its statistical decisions a share of the false-fail rate it allows one grading
(`per_decision`): by the union bound, all of them together then fail a correct submission no more
often than that.

The bounds are made once a process for each (n, p, rate) (`binomial_bounds` is cached): a lab that
asks for them as its question modules are imported has them made once a batch, by the batch's
forkserver, for every worker it forks.
"""

from __future__ import annotations

import functools
import math


def per_decision(false_fail_rate: float, decisions: int) -> float:
    """Each decision's share of one grading's false-fail rate."""
    return false_fail_rate / decisions


def _log_pmf(k: int, n: int, p: float) -> float:
    return (
        math.lgamma(n + 1)
        - math.lgamma(k + 1)
        - math.lgamma(n - k + 1)
        + k * math.log(p)
        + (n - k) * math.log1p(-p)
    )


@functools.cache
def binomial_bounds(n: int, p: float, false_fail_rate: float) -> tuple[int, int]:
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
