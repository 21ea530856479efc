"""The one grading API, three steps, shared by the pipeline (a submission in a sandboxed kernel),
the self-check (the student's own kernel) and the tests' in-process grading:

1. `prepare(lab, seed, ...)`: every question's inputs, from one seeded generator (the public
   tests' first, then the hidden tests', and the reference's callees to lend the kernel);
2. `requests(lab, inputs)`: what each question's probe is sent (`kernel_inputs`: never what only
   the judges use);
3. `judge(question, inputs, run, submitted)`: the scored results of one question from what its
   probe observed, with its picture for the feedback page; never raises (a judge's own bug is an
   internal grader error in its tests' feedback).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from grader.checks import SUBMITTED, check, illustrate, kernel_inputs, make_inputs
from grader.checks.common import Verdict, to_results
from grader.kernel_side import artefact_io
from grader.model.lab import Lab, Question
from grader.model.results import QuestionResult
from grader.model.runs import ProbeRequest, ProbeRun

if TYPE_CHECKING:  # the student kit has no reference package: it is only ever passed in
    from grader.reference import Reference

# The probe time (seconds for one question) the checks' call timeouts are sized to fit in: the
# grading's own probe time is a setting (execution.limits.PROBE_TIMEOUT, GradingConfig), and a
# shorter one shrinks the calls' timeouts alike.
SIZED_FOR_PROBE_TIMEOUT = 60.0


def prepare(
    lab: Lab,
    seed: int,
    reference: Reference | None,
    *,
    probe_timeout: float = SIZED_FOR_PROBE_TIMEOUT,
    with_hidden: bool = True,
    only: str | None = None,
) -> dict[str, dict[str, Any]]:
    """Each question's inputs from one generator seeded with `seed` (`only` one question's kept,
    the others still drawn, so that its inputs are the same); without a `reference` nothing is
    lent, and without `with_hidden` the hidden tests ask nothing."""
    rng = np.random.default_rng(seed)
    questions = lab.judged_questions  # (their judges checked first: LabError, naming them)
    inputs = {q.id: make_inputs(q, rng, reference, with_hidden=with_hidden) for q in questions}
    return {
        qid: fit_call_timeouts(asked, probe_timeout)
        for qid, asked in inputs.items()
        if only in (None, qid)
    }


def fit_call_timeouts(inputs: dict[str, Any], probe_timeout: float) -> dict[str, Any]:
    """The checks size each call's timeout so that all of a question's calls that may hang end
    within SIZED_FOR_PROBE_TIMEOUT; a shorter probe time shrinks them alike, so that a hanging call
    still costs only its own tests."""
    if probe_timeout >= SIZED_FOR_PROBE_TIMEOUT or "call_timeout" not in inputs:
        return inputs
    scale = probe_timeout / SIZED_FOR_PROBE_TIMEOUT
    fitted = {name: seconds * scale for name, seconds in inputs["call_timeout"].items()}
    return {**inputs, "call_timeout": fitted}


def requests(
    lab: Lab,
    inputs: dict[str, dict[str, Any]],
    files: Mapping[str, tuple[bytes, bytes]] | None = None,
) -> list[ProbeRequest]:
    """One probe request a question, in the lab's order, each with what the kernel may see (and
    its files, where `files` has them already: `encoded`)."""
    return [
        ProbeRequest(q.id, q.probe, kernel_inputs(inputs[q.id]), (files or {}).get(q.id))
        for q in lab.questions
        if q.id in inputs
    ]


def encoded(lab: Lab, inputs: dict[str, dict[str, Any]]) -> dict[str, tuple[bytes, bytes]]:
    """Each question's request as its probe's files hold it (artefact_io.encode), by question."""
    return {r.question: artefact_io.encode(r.inputs) for r in requests(lab, inputs)}


def all_failed(question: Question, feedback: str) -> QuestionResult:
    """Every test of `question` at 0 with `feedback` (the grader's own words, about the file or
    the grader: fit for a hidden test too)."""
    verdicts = [Verdict(item.name, 0.0, feedback, "error", feedback) for item in question.tests]
    return QuestionResult(question.id, to_results(question, verdicts))


def judge(
    question: Question,
    inputs: dict[str, Any],
    run: ProbeRun,
    submitted: Sequence[str] = (),
    *,
    with_hidden: bool = True,
) -> QuestionResult:
    """The question's scored results from what its probe observed; `submitted`, the submission's
    code cells, for the judges that read its source. A bug in a check is an internal grader
    error in its tests' feedback, never an exception: it must not cost a batch."""
    asked = {**inputs, SUBMITTED: list(submitted)}
    try:
        tests = check(question, asked, run, with_hidden=with_hidden)
    except Exception as error:  # noqa: BLE001 - reported, whatever it is
        return all_failed(question, f"internal grader error in this check ({error!r}); tell a TA")
    try:  # a picture for the feedback page, where a question has one
        rollout = illustrate(question, asked, run)
    except Exception:  # noqa: BLE001 - weights the kernel sent that make no model: no picture
        rollout = None
    return QuestionResult(question.id, tests, rollout)
