"""What every check shares: verdicts, and turning a function that could not run into zero points."""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

from grader.model.lab import Question
from grader.model.results import TestResult, TestStatus
from grader.model.runs import ProbeRun


@dataclass(frozen=True)
class Verdict:
    """How one test went: `fraction` of its points (0..1) and feedback in the student's terms."""

    name: str
    fraction: float
    feedback: str = ""
    status: TestStatus | None = None  # derived from fraction unless given

    @classmethod
    def passed(cls, name: str, feedback: str = "") -> Verdict:
        return cls(name, 1.0, feedback)

    @classmethod
    def failed(cls, name: str, feedback: str) -> Verdict:
        return cls(name, 0.0, feedback)


def unavailable(run: ProbeRun, function: str) -> Verdict | None:
    """Why `function` could not be judged at all (None when its probe produced results)."""
    if run.status == "timeout":
        return Verdict("", 0.0, f"{function} did not finish in time ({run.message})", "timeout")
    if run.status != "ok":
        return Verdict("", 0.0, f"{function} could not be checked: {run.message}", "error")
    error = run.outputs.get("errors", {}).get(function)
    if error is None:
        return None
    return failed_call("", function, error)


def failed_call(name: str, function: str, error: dict[str, str]) -> Verdict:
    """Test `name` scores 0 because a call of `function` failed as `error` (from the kernel's
    description of it): status "timeout" when the call ran past its timeout, else "error"."""
    kind = error.get("kind", "error")
    if kind == "missing":
        text = f"{error['message']}: keep the function's name and define it at the top level"
    elif kind == "timeout":
        text = error.get("message") or f"{function} did not return in time"
    elif kind == "NotImplementedError":
        text = f"{function} is not implemented yet (it raises NotImplementedError)"
    else:
        text = f"{function} raised {kind}: {error.get('message', '')}"
    if kind not in ("missing", "NotImplementedError") and error.get("excerpt"):
        text += f"\n{error['excerpt']}"
    return Verdict(name, 0.0, text, "timeout" if kind == "timeout" else "error")


def to_results(question: Question, verdicts: list[Verdict]) -> tuple[TestResult, ...]:
    """Score the verdicts with the question's tests; a test without a verdict scores 0 (never
    silently)."""
    by_name = {v.name: v for v in verdicts}
    results = []
    for item in question.tests:
        verdict = by_name.get(item.name) or Verdict(
            item.name, 0.0, "this test did not run", "error"
        )
        fraction = min(1.0, max(0.0, float(verdict.fraction)))
        status = verdict.status or ("passed" if fraction == 1.0 else "failed")
        results.append(
            TestResult(
                item.name,
                round(item.points * fraction, 4),
                item.points,
                status,
                verdict.feedback,
                item.hidden,
            )
        )
    return tuple(results)


Judges = dict[str, Callable[[dict[str, Any]], list[Verdict]]]
"""A graded function's name -> how to judge its probe's outputs (a list of verdicts)."""


def judge(question: Question, run: ProbeRun, suites: Iterable[Judges]) -> tuple[TestResult, ...]:
    """Run each function's judges, from every suite (public, hidden), unless the function could
    not run at all; then score with the question's tests (a test no suite judged scores 0, "did
    not run")."""
    suites = list(suites)
    items = question.tests
    verdicts: list[Verdict] = []
    for function in question.functions:
        reason = unavailable(run, function)
        if reason is not None:
            verdicts.extend(
                Verdict(item.name, 0.0, reason.feedback, reason.status)
                for item in items
                if item.function == function
            )
            continue
        for suite in suites:
            if function in suite:
                verdicts.extend(suite[function](run.outputs))
    return to_results(question, verdicts)
