"""What the mini lab's probes and judges exchange (plain dataclasses, importing nothing of the
grader: the probes import them as `.records`, the judges as `mini_lab.probes.records`)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any


@dataclass
class Q1Inputs:
    seed: int
    call_timeout: dict[str, float]
    cases: list[list[float]]  # standardise(x) for each x


@dataclass
class Q2Inputs:
    seed: int
    call_timeout: dict[str, float]
    cases: list[tuple[list[float], int]]  # moving_average(x, k) for each (x, k)
    long_cases: list[tuple[list[float], int]] | None = None  # k = len(x) (hidden)
    lent: dict[str, str] | None = None  # the reference standardise, when lent


@dataclass
class Returned:
    """Each call's return value as a list of floats (None where it was not numbers)."""

    errors: dict[str, dict[str, str]] = field(default_factory=dict)
    returned: list[Any] = field(default_factory=list)
    long_returned: list[Any] | None = None
