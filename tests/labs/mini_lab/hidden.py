"""The mini lab's hidden test (never in the student kit): windows as long as the series."""

from __future__ import annotations

from typing import Any

import numpy as np

from grader.checks.common import Judges
from mini_lab.questions.q2 import LONGEST, verdict


def make_inputs(rng: np.random.Generator, reference: Any, public: dict[str, Any]) -> dict[str, Any]:
    series = [rng.normal(size=int(n)).tolist() for n in rng.integers(3, 8, size=2)]
    return {"long_cases": [(x, len(x)) for x in series]}


def judges(inputs: dict[str, Any]) -> Judges:
    return {
        "moving_average": lambda out: [
            verdict(LONGEST, inputs["long_cases"], out.get("long_returned", []))
        ]
    }
