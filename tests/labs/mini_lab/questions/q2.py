"""Q2 moving_average(x, k): the standardised series' means over windows of k (a hidden test tries
windows as long as the series)."""

from __future__ import annotations

from typing import Any

import numpy as np

from grader.checks.common import Judges, Verdict
from grader.kernel_side.artefact_io import as_data, as_record
from grader.model.lab import Lend, Mistake, Question, Test
from mini_lab.probes.records import Q2Inputs, Returned

WINDOWS = "averages every window of k"
LONGEST = "a window as long as x gives one value"  # hidden


def make_inputs(rng: np.random.Generator, reference: Any) -> dict[str, Any]:
    series = [rng.normal(size=int(n)).tolist() for n in rng.integers(10, 30, size=4)]
    seed = int(rng.integers(2**31))
    cases = [(x, int(rng.integers(2, 5))) for x in series]
    return as_data(Q2Inputs(seed, {"moving_average": 10.0}, cases))


def expected(x: list[float], k: int) -> np.ndarray:
    z = np.asarray(x)
    z = (z - z.mean()) / z.std()
    return np.convolve(z, np.ones(k) / k, mode="valid")


def verdict(name: str, cases: list, returned: list) -> Verdict:
    wrong = [
        (x, k)
        for (x, k), r in zip(cases, returned, strict=False)
        if r is None or np.shape(r) != expected(x, k).shape or not np.allclose(r, expected(x, k))
    ]
    if len(returned) < len(cases):
        return Verdict.failed(name, "moving_average did not return for every series")
    if not wrong:
        return Verdict.passed(name)
    x, k = wrong[0]
    return Verdict.failed(
        name,
        f"for a series of {len(x)} values and k={k} it should return {len(x) - k + 1} means "
        "of the standardised series",
    )


def judges(inputs: dict[str, Any]) -> Judges:
    asked = as_record(Q2Inputs, inputs)
    return {
        "moving_average": lambda out: [
            verdict(WINDOWS, asked.cases, as_record(Returned, out).returned)
        ]
    }


# For the lab's author (`python -m grader mutants`, docs/lab-authors.md): the mistakes students make
# here.
MISTAKES = (
    Mistake(
        "windows padded (mode='same')",
        "moving_average",
        ('mode="valid"', 'mode="same"'),
        (WINDOWS,),
    ),
    Mistake("not standardised", "moving_average", ("standardise(x)", "np.asarray(x)"), (WINDOWS,)),
    Mistake("sums, not means", "moving_average", ("np.ones(k) / k", "np.ones(k)"), (WINDOWS,)),
)


QUESTION = Question(
    id="Q2",
    tests=(Test(WINDOWS, "moving_average", 1.5), Test(LONGEST, "moving_average", 0.5, hidden=True)),
    make_inputs=make_inputs,
    judges=judges,
    probe="q2",
    lends=(Lend("moving_average", "standardise"),),
    hidden_checks="mini_lab.hidden",
    mistakes=MISTAKES,
)
