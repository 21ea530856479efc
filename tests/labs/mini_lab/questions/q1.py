"""Q1 standardise(x): (x - mean) / std of a 1-D array."""

from __future__ import annotations

from typing import Any

import numpy as np

from grader.checks.common import Judges, Verdict
from grader.kernel_side.artefact_io import as_data, as_record
from grader.model.lab import Declared, Mistake, Question, Test
from mini_lab.probes.records import Q1Inputs, Returned

SHAPE = "returns an array of x's shape"
VALUES = "equals (x - mean) / std"
NUM_CASES = 5


def make_inputs(rng: np.random.Generator, reference: Any) -> dict[str, Any]:
    lengths = rng.integers(5, 40, size=NUM_CASES)
    seed = int(rng.integers(2**31))
    cases = [rng.normal(3.0, 2.0, size=int(n)).tolist() for n in lengths]
    return as_data(Q1Inputs(seed, {"standardise": 10.0}, cases))


def standardised(x: np.ndarray) -> np.ndarray:
    return (x - x.mean()) / x.std()


def check_standardise(inputs: Q1Inputs, outputs: Returned) -> list[Verdict]:
    returned = outputs.returned
    cases = [np.asarray(c) for c in inputs.cases]
    shaped = [
        r is not None and np.shape(r) == c.shape for r, c in zip(returned, cases, strict=False)
    ]
    if len(returned) != len(cases) or not all(shaped):
        wrong = next((i for i, ok in enumerate(shaped) if not ok), len(returned))
        problem = f"for an x of length {len(cases[min(wrong, len(cases) - 1)])} it returned "
        problem += "no array" if wrong >= len(returned) else f"shape {np.shape(returned[wrong])}"
        return [Verdict.failed(SHAPE, problem), Verdict.failed(VALUES, "needs the right shape")]
    verdicts = [Verdict.passed(SHAPE)]
    off = [
        i
        for i, (r, c) in enumerate(zip(returned, cases, strict=True))
        if not np.allclose(r, standardised(c), atol=1e-6)
    ]
    if not off:
        return [*verdicts, Verdict.passed(VALUES)]
    i = off[0]
    got = np.asarray(returned[i], float)
    hint = " (it is not centred: subtract the mean)" if abs(got.mean()) > 1e-6 else ""
    if not hint and abs(got.std() - 1) > 1e-6:
        hint = " (its spread is not 1: divide by the standard deviation)"
    return [*verdicts, Verdict.failed(VALUES, f"{len(off)} of {len(cases)} arrays differ{hint}")]


def judges(inputs: dict[str, Any]) -> Judges:
    asked = as_record(Q1Inputs, inputs)
    return {"standardise": lambda out: check_standardise(asked, as_record(Returned, out))}


# For the lab's author (`python -m grader mutants`, docs/lab-authors.md): the mistakes students make
# here, and the mutants that rightly lose no points.
MISTAKES = (
    Mistake(
        "the sample's deviation (ddof=1)", "standardise", ("x.std()", "x.std(ddof=1)"), (VALUES,)
    ),
    Mistake("divided by the variance", "standardise", ("x.std()", "x.var()"), (VALUES,)),
    Mistake("not centred", "standardise", ("(x - x.mean())", "x"), (VALUES,)),
)
# The probe passes float arrays (the contract: "x, a 1-D array"): converting them to floats
# changes nothing.
AS_FLOATS = "x is always a float array: converting it to one changes nothing"


def _no_conversion(solution: str, mutant: str) -> bool:
    """The conversion's line removed, the rest as it was (a predicate: no line of the solution
    spelled here, as this module ships in the student kit)."""
    kept = [line for line in solution.splitlines() if "asarray" not in line]
    return mutant.splitlines() == kept


EQUIVALENT = (
    Declared("standardise", _no_conversion, AS_FLOATS),
    Declared("standardise", (", dtype=float", ""), AS_FLOATS),
)


QUESTION = Question(
    id="Q1",
    tests=(Test(SHAPE, "standardise", 0.5), Test(VALUES, "standardise", 1.5)),
    make_inputs=make_inputs,
    judges=judges,
    probe="q1",
    mistakes=MISTAKES,
    equivalent=EQUIVALENT,
)
