"""The mini lab's hidden test (never in the student kit): windows as long as the series."""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np

from grader.checks.common import Judges
from grader.kernel_side.artefact_io import as_data, as_record
from mini_lab.probes.records import Q2Inputs, Returned
from mini_lab.questions.q2 import LONGEST, verdict


def make_inputs(rng: np.random.Generator, reference: Any, public: dict[str, Any]) -> dict[str, Any]:
    series = [rng.normal(size=int(n)).tolist() for n in rng.integers(3, 8, size=2)]
    asked = as_record(Q2Inputs, public)
    return as_data(replace(asked, long_cases=[(x, len(x)) for x in series]))


def judges(inputs: dict[str, Any]) -> Judges:
    asked = as_record(Q2Inputs, inputs)
    return {
        "moving_average": lambda out: [
            verdict(LONGEST, asked.long_cases or [], as_record(Returned, out).long_returned or [])
        ]
    }
