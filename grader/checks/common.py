"""What every check shares: verdicts (`Verdict`, `Judges`: grader/model/questions.py, imported
from here by the labs' judges), running a question's judges and scoring their verdicts
(`run_judges`; `checks.grading.judge` is a whole question's judging), and turning a function
that could not run into zero points.

A hidden test shows a student whether it passed and the kind of failure, nothing more: never its
inputs, counts drawn from them, or text the submission produced (an exception's message, a value
it returned). Each verdict carries that student-safe sentence (`public`) beside its full feedback,
which only the TA's JSON keeps for a hidden test (`TestResult.detail`).
"""

from __future__ import annotations

import builtins
import re
from collections.abc import Iterable
from dataclasses import replace

from grader.model.lab import Question
from grader.model.questions import Judges, Verdict
from grader.model.results import TestResult, TestStatus
from grader.model.runs import ProbeRun

# Exception names a hidden test may show: Python's own. A class the submission defined is named by
# the submission, and its name could carry what it saw.
BUILTIN_EXCEPTIONS = frozenset(
    name
    for name, value in vars(builtins).items()
    if isinstance(value, type) and issubclass(value, BaseException)
)
ON_HIDDEN = "on a hidden input"
HIDDEN_BY_STATUS = {  # a hidden test's sentence when its verdict has none of its own
    "failed": f"wrong {ON_HIDDEN}",
    "error": f"could not be checked {ON_HIDDEN}",
    "timeout": f"did not finish in time {ON_HIDDEN}",
}


def unavailable(run: ProbeRun, function: str) -> Verdict | None:
    """Why `function` could not be judged at all (None when its probe produced results). When the
    grader stopped the kernel because of one function's call (`run.culprit`), that one timed out
    and the question's others could not be checked."""
    if run.culprit and run.culprit != function:
        text = f"{function} could not be checked: the grader stopped the kernel ({run.message})"
        return Verdict("", 0.0, text, "error", f"{function} could not be checked")
    if run.status == "timeout":
        text = f"{function} did not finish in time ({run.message})"
        return Verdict("", 0.0, text, "timeout", f"{function} did not finish in time {ON_HIDDEN}")
    if run.status != "ok":
        text = f"{function} could not be checked: {run.message}"
        return Verdict("", 0.0, text, "error", f"{function} could not be checked")
    error = run.outputs.get("errors", {}).get(function)
    if error is None:
        return None
    return failed_call("", function, error)


def _line_of(excerpt: str) -> int | None:
    """The line of the student's code where a call failed: the last of its traceback's excerpt."""
    numbers = re.findall(r"^line (\d+):", excerpt or "", re.MULTILINE)
    return int(numbers[-1]) if numbers else None


def failed_call(name: str, function: str, error: dict[str, str]) -> Verdict:
    """Test `name` scores 0 because a call of `function` failed as `error` (from the kernel's
    description of it): status "timeout" when the call ran past its timeout, else "error"."""
    kind = error.get("kind", "error")
    if kind == "missing":
        text = f"{error['message']}: keep the function's name and define it at the top level"
        public = (
            f"{function} is not defined: keep the function's name and define it at the top level"
        )
    elif kind == "timeout":
        text = error.get("message") or f"{function} did not return in time"
        public = f"{function} did not return in time {ON_HIDDEN}"
    elif kind == "NotImplementedError":
        text = f"{function} is not implemented yet (it raises NotImplementedError)"
        public = text
    else:
        text = f"{function} raised {kind}: {error.get('message', '')}"
        shown = kind if kind in BUILTIN_EXCEPTIONS else "an exception"
        line = _line_of(error.get("excerpt", ""))
        public = (
            f"{function} raised {shown}" + (f" at line {line}" if line else "") + f" {ON_HIDDEN}"
        )
    if kind not in ("missing", "NotImplementedError") and error.get("excerpt"):
        text += f"\n{error['excerpt']}"
    return Verdict(name, 0.0, text, "timeout" if kind == "timeout" else "error", public)


def hidden_feedback(verdict: Verdict, status: TestStatus) -> str:
    """What a student may read of a hidden test: nothing when it passed, else the kind of
    failure."""
    if status == "passed":
        return ""
    return verdict.public or HIDDEN_BY_STATUS[status]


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
        shown = hidden_feedback(verdict, status) if item.hidden else verdict.feedback
        detail = verdict.feedback if item.hidden and verdict.feedback != shown else ""
        results.append(
            TestResult(
                item.name,
                round(item.points * fraction, 4),
                item.points,
                status,
                shown,
                item.hidden,
                detail,
            )
        )
    return tuple(results)


class JudgingError(RuntimeError):
    """A question's judges do not fit its declaration: a grader bug, named in the message."""


def run_judges(
    question: Question, run: ProbeRun, suites: Iterable[Judges], *, with_hidden: bool = True
) -> tuple[TestResult, ...]:
    """Run each function's judges, from every suite (public, and hidden `with_hidden`), unless
    the function could not run at all; then score with the question's tests. A verdict for a test
    the question does not declare, or a judge that ran and left one of its function's tests
    without a verdict, is a JudgingError: a name mistyped in a lab never costs points silently
    (without the hidden suite, its tests alone are left: "did not run")."""
    suites = list(suites)
    items = question.tests
    verdicts: list[Verdict] = []
    judged = set()
    for function in question.functions:
        reason = unavailable(run, function)
        if reason is not None:
            verdicts.extend(
                replace(reason, name=item.name) for item in items if item.function == function
            )
            continue
        for suite in suites:
            if function in suite:
                verdicts.extend(suite[function](run.outputs))
                judged.add(function)
    declared = {item.name for item in items}
    unknown = sorted({v.name for v in verdicts} - declared)
    if unknown:
        raise JudgingError(f"{question.id}'s judges gave verdicts for undeclared tests: {unknown}")
    given = {v.name for v in verdicts}
    left = [
        item.name
        for item in items
        if item.function in judged and item.name not in given and (with_hidden or not item.hidden)
    ]
    if left:
        raise JudgingError(f"{question.id}'s judges gave no verdict for {left}")
    return to_results(question, verdicts)
