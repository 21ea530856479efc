"""Reports of several scenarios built by code (ok, timeout, an unreadable notebook, a student
with a late verdict, written answers, limits and resources), for the JSON codec's tests: the
texts their fixtures hold (tests/fixtures/reports/) were written by the hand-written codec the
derived one replaced, so the report's bytes are known to stay the same."""

from __future__ import annotations

import json

from grader.model.results import (
    ExecutionError,
    ExecutionResult,
    GradingResults,
    HeldLimits,
    LateInfo,
    QuestionResult,
    SkippedCell,
    StudentInfo,
    Submitter,
    TestResult,
    Usage,
    WrittenAnswer,
)

ENV = {"python": "3.11.2", "numpy": "2.1.0", "seed": 20261212}


def _questions(hung: bool = False) -> tuple[QuestionResult, ...]:
    q2 = QuestionResult(
        "Q2",
        (
            TestResult("sensible action", 1.0, 1.0, "passed", "ok"),
            TestResult(
                "random share",
                0.0 if hung else 0.5,
                1.0,
                "timeout" if hung else "failed",
                "simple_policy did not return in time" if hung else "too few random actions",
                hidden=True,
                detail="with p_random=0.5: 3 of 100 random" if not hung else "",
            ),
        ),
    )
    q4 = QuestionResult("Q4", (TestResult("shapes", 2, 2, "passed"),))
    return (q2, q4)


def scenarios() -> dict[str, GradingResults]:
    limits = HeldLimits(4 * 2**30, 512, 1.0, 2**30, "cgroup2", "tmpfs")
    usage = Usage(812_000_000, 9, 1.61234)
    ok = GradingResults(
        "alice.ipynb",
        _questions(),
        ExecutionResult("ok", 4.23456, isolation="bwrap", limits=limits, resources=usage),
        grader_version="0.2.0",
        environment=ENV,
    )
    timeout = GradingResults(
        "bob.ipynb",
        _questions(hung=True),
        ExecutionResult(
            "timeout",
            61.0,
            (ExecutionError(14, "TimeoutError", "cell 14 did not finish in 60 s"),),
            "the notebook did not finish: cell 14 ran past 60 s",
            "user",
            (SkippedCell(15, "calls simple_policy, which hung in cell 14"),),
            HeldLimits(None, 512, None, None, "rlimit"),
            Usage(),
            (20, 21),
        ),
        grader_version="0.2.0",
        environment=ENV,
    )
    invalid = GradingResults(
        "broken.ipynb",
        tuple(
            QuestionResult(q, (TestResult("all", 0.0, 2.0, "error", "not graded"),))
            for q in ("Q2", "Q4")
        ),
        ExecutionResult("invalid_notebook", 0, message="not a notebook: Expecting value"),
    )
    student = StudentInfo(
        (Submitter("Ann Lee", "s1", "ann@example.org"), Submitter("Bo Ma", "s2", "")),
        "2026-12-13T10:00:00+00:00",
        "gradescope",
    )
    late = GradingResults(
        "group.ipynb",
        _questions(),
        ExecutionResult(
            "cell_errors", 7.5, (ExecutionError(7, "NameError", "name 'x' is not defined"),)
        ),
        grader_version="0.2.0",
        environment=ENV,
        student=student,
        late=LateInfo(
            1, 1.0, 2.5, "one day after the due date, 10% a day", "2026-12-12T23:59:00+00:00"
        ),
    )
    answers = GradingResults(
        "carol.ipynb",
        _questions(),
        ExecutionResult("ok", 3.0, isolation="none"),
        grader_version="0.2.0",
        answers=(
            WrittenAnswer(
                "Q5.believable",
                "**Question.** Is it believable?",
                "Yes, because \u00e9t\u00e9.",
                "answered",
            ),
            WrittenAnswer("Q6.winner", "Which loss won?", "", "unanswered"),
            WrittenAnswer("Q6.why", "Why?", "", "not_found"),
        ),
        environment=ENV,
        student=StudentInfo((), None, ""),
        late=LateInfo(None, 0.0, 3.5, "no submission time known", zeroed=False),
    )
    return {
        "ok": ok,
        "timeout": timeout,
        "invalid_notebook": invalid,
        "late": late,
        "answers": answers,
    }


def report_text(results: GradingResults) -> str:
    """The report's text as the grader writes it (grader/batch/workers.py, grader/cli/grade.py)."""
    return json.dumps(results.to_dict(), indent=2) + "\n"
