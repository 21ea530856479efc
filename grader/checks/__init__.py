"""Judging a question, from its declaration (`grader.model.lab.Question`): its inputs, its tests'
verdicts, its picture. The judges themselves are the lab's, pure functions from what the kernel
observed to verdicts; this package holds what every lab's judges share (`common`, `stats`).

The hidden tests live in the question's `hidden` module, so that the student kit can leave them
out: the self-check asks for the public tests only (`with_hidden=False`), and the grader for both.

A question's inputs hold, besides what its probe's calls need, what only its judges use: the
lab's `judging` data (held-out sets, an episode to draw) and the submission's cells (`SUBMITTED`,
added by the pipeline). Neither ever enters the sandbox: the kernel is sent `kernel_inputs`.

`reference` only lends the kernel correct callees (a question's `lends`), so that one mistake is
not counted twice (the student's collect_data runs with the reference simple_policy). With
`reference=None`, as in the self-check, the student's own callees are used.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from grader.checks.common import run_judges
from grader.checks.source import SUBMITTED
from grader.kernel_side.calls import LENT
from grader.model.lab import Question
from grader.model.results import Rollout, TestResult
from grader.model.runs import ProbeRun

if TYPE_CHECKING:  # the student kit has no reference package: it is only ever passed in
    from grader.reference import Reference


def make_inputs(
    question: Question,
    rng: np.random.Generator,
    reference: Reference | None,
    *,
    with_hidden: bool = True,
) -> dict[str, Any]:
    """The question's inputs: the public tests' first, then (with `hidden`) the hidden tests' from
    the same generator, so that the public inputs do not depend on whether hidden tests are asked.
    With a reference, the callees the question lends go with them."""
    inputs = question.make_inputs(rng, reference)
    module = question.hidden_module() if with_hidden else None
    if module is not None:
        more = module.make_inputs(rng, reference, inputs)
        if JUDGING in more:  # the hidden tests' judges-only data joins the public tests'
            more[JUDGING] = {**judging(inputs), **more[JUDGING]}
        inputs.update(more)
    if reference is not None and question.lends:
        inputs[LENT] = {lend.callee: reference.source_of(lend.callee) for lend in question.lends}
    return inputs


JUDGING = "judging"  # the inputs' key of what only the judges use (held-out data, a picture's)
# What of a question's inputs stays in the grader's process: the lab's `judging` data and the
# submission's cells (`SUBMITTED`). Everything else is what the kernel's calls need.
JUDGES_ONLY = (JUDGING, SUBMITTED)


def kernel_inputs(inputs: dict[str, Any]) -> dict[str, Any]:
    """What of a question's inputs goes to the kernel: all but what only the judges use."""
    return {key: value for key, value in inputs.items() if key not in JUDGES_ONLY}


def judging(inputs: dict[str, Any]) -> dict[str, Any]:
    """A question's judges-only data (`make_inputs` puts it under `JUDGING`)."""
    return inputs.get(JUDGING, {})


def check(
    question: Question, inputs: dict[str, Any], run: ProbeRun, *, with_hidden: bool = True
) -> tuple[TestResult, ...]:
    """Scored results for every test of the question; without `hidden` the hidden tests are not run
    (they score 0 as "did not run", and the self-check does not show them)."""
    suites = [question.judges(inputs)]
    module = question.hidden_module() if with_hidden else None
    if module is not None:
        suites.append(module.judges(inputs))
    return run_judges(question, run, suites, with_hidden=with_hidden)


def illustrate(question: Question, inputs: dict[str, Any], run: ProbeRun) -> Rollout | None:
    return question.illustrate(inputs, run) if question.illustrate else None


__all__ = ["JUDGING", "SUBMITTED", "check", "illustrate", "judging", "kernel_inputs", "make_inputs"]
