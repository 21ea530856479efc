"""Human renderings of a `GradingResults`: the terminal score table, the student's Markdown and
the words that flag a written answer that is not there (also on the HTML page and Gradescope)."""

from __future__ import annotations

import re
from collections.abc import Iterable, Mapping
from typing import Any

from grader.model.results import GradingResults, TestResult, WrittenAnswer

# How a written answer that is not there is flagged, to the student and to the TA (the Markdown
# and HTML feedback, Gradescope's results.json).
ANSWER_FLAGS = {
    "unanswered": "unanswered: still the placeholder",
    "not_found": (
        "not found: the answer cell was deleted or moved; write your answer in the cell right "
        "after its question (or tell your TA where it is)"
    ),
}

NO_ISOLATION = (
    "WARNING: graded without isolation: the submission's code ran with the grader's own rights "
    "and could have read its files (see the TA guide: install bubblewrap)"
)

STATUS_MARK = {"passed": "ok", "failed": "FAIL", "error": "ERROR", "timeout": "TIMEOUT"}

ANSWER_STATUS_WORDS = {"answered": "answered", "unanswered": "unanswered", "not_found": "not found"}
# The fingerprint's keys in the order a human reads them; any others follow.
ENVIRONMENT_ORDER = ("python", "grader", "seed", "isolation")  # the libraries come between


def environment_text(environment: Mapping[str, Any]) -> str:
    """The fingerprint as one line's worth: "Python 3.11.7, torch 2.13.0, ..., isolation bwrap"."""
    first, *last = ENVIRONMENT_ORDER
    keys = [first, *(k for k in environment if k not in ENVIRONMENT_ORDER), *last]
    keys = [k for k in keys if k in environment]
    return ", ".join(
        f"Python {environment[k]}" if k == "python" else f"{k} {environment[k]}" for k in keys
    )


def answers_count(answers: Iterable[WrittenAnswer]) -> str:
    """ "5 answered, 1 unanswered, 1 not found" (only the statuses that occur, in that order)."""
    answers = list(answers)
    counts = [
        f"{sum(a.status == status for a in answers)} {word}"
        for status, word in ANSWER_STATUS_WORDS.items()
        if any(a.status == status for a in answers)
    ]
    return ", ".join(counts)


MTIME_NOTE = (
    "the time is the file's modification time, taken on the TA's --submitted-from-mtime flag, "
    "not a time the submission recorded"
)


def submission_title(results: GradingResults) -> str:
    """The submission as its pages name it: its path in the class (its folder too), and its
    students' names where known."""
    names = results.student.names if results.student is not None else ""
    return f"{results.submission} ({names})" if names else results.submission


def course_lines(results: GradingResults) -> list[str]:
    """Who submitted, when, and the late policy's verdict with its reason, as sentences."""
    lines = []
    student, late = results.student, results.late
    if student is not None and student.names:
        lines.append(f"Submitted by: {student.names}.")
    if student is not None and student.submitted_at:
        note = f" ({MTIME_NOTE})" if student.time_source == "mtime" else ""
        lines.append(f"Submitted at: {student.submitted_at}{note}.")
    if late is not None:
        why = late.why[:1].upper() + late.why[1:] + ("" if late.why.endswith(".") else ".")
        if late.days is None:
            lines.append(f"Late policy: {why}")
        elif late.penalty or late.zeroed:
            lines.append(
                f"Late penalty: -{late.penalty:g} points; automatic score after the penalty: "
                f"{late.final_score:g} / {results.max_score:g}. {why}"
            )
        else:
            lines.append(f"Late policy: no penalty. {why}")
    return lines


def _code_block(text: str) -> str:
    """`text` as a fenced code block: inert in every Markdown viewer, shown exactly as typed."""
    fence = "`" * max(3, max((len(run) for run in re.findall(r"`+", text)), default=0) + 1)
    return f"{fence}text\n{text}\n{fence}"


def score_table(results: GradingResults) -> str:
    """A plain-text table, one line per test, for the TA's terminal."""
    lines = [f"{results.submission}: {results.score:g} / {results.max_score:g}"]
    lines.append(f"execution: {results.execution.status} ({results.execution.seconds:.1f} s)")
    if results.execution.message:
        lines.append(f"  {results.execution.message}")
    for skipped in results.execution.skipped_cells:
        lines.append(f"  cell {skipped.cell} {skipped.why} and was skipped")
    if results.execution.unisolated:
        lines.append(NO_ISOLATION)
    width = max((len(t.name) for q in results.questions for t in q.tests), default=20)
    for question in results.questions:
        lines.append(f"{question.id:<4} {question.score:>5g} / {question.max_score:g}")
        for test in question.tests:
            mark = STATUS_MARK[test.status]
            lines.append(
                f"     {test.name:<{width}}  {test.score:>5g} / {test.max_score:<5g} {mark}"
            )
    if results.answers:
        missing = [a.id for a in results.answers if a.status != "answered"]
        line = f"written answers: {answers_count(results.answers)}"
        lines.append(line + (f" ({', '.join(missing)})" if missing else ""))
    return "\n".join(lines)


def _feedback_line(test: TestResult) -> str:
    if test.hidden:  # (its feedback is the kind of failure only: checks/common.py)
        if test.status == "passed":
            return "(hidden test: passed)"
        return (
            f"(hidden test: not passed: {test.feedback})"
            if test.feedback
            else "(hidden test: not passed)"
        )
    return test.feedback.replace("\n", "\n  > ") if test.feedback else ""


def feedback_markdown(results: GradingResults) -> str:
    """The student's feedback: scores, what failed and why; hidden tests show pass/fail only."""
    out = [f"# {results.lab_title} feedback: {submission_title(results)}", ""]
    out.append(f"**Score: {results.score:g} / {results.max_score:g}**")
    out.append("")
    for line in course_lines(results):
        out += [line, ""]
    execution = results.execution
    out.append(f"Notebook run: `{execution.status}`. {execution.message}")
    for error in execution.errors[:10]:
        out.append(f"- cell {error.cell}: `{error.kind}` {error.message}")
    for skipped in execution.skipped_cells:
        out.append(f"- cell {skipped.cell} {skipped.why} and was skipped")
    if execution.unisolated:
        out += ["", f"**{NO_ISOLATION}**"]
    out.append("")
    out.append("| question | score |")
    out.append("|---|---|")
    for question in results.questions:
        out.append(f"| {question.id} | {question.score:g} / {question.max_score:g} |")
    for question in results.questions:
        out.append("")
        out.append(f"## {question.id}: {question.score:g} / {question.max_score:g}")
        for test in question.tests:
            mark = "passed" if test.status == "passed" else test.status
            out.append(f"- **{test.name}** ({test.score:g} / {test.max_score:g}, {mark})")
            line = _feedback_line(test)
            if line and (test.status != "passed" or test.hidden):
                out.append(f"  > {line}")
    if results.answers:
        out += ["", "## Written answers", ""]
        out.append(
            f"Your answers as the grader found them ({answers_count(results.answers)}); "
            "a TA reads and scores them."
        )
        for answer in results.answers:
            out += ["", f"### {answer.id}", ""]
            out += [f"> {line}".rstrip() for line in answer.question.strip().splitlines()]
            out.append("")
            if answer.status == "answered":
                out.append(_code_block(answer.text))
            else:
                out.append(f"**{ANSWER_FLAGS.get(answer.status, answer.status)}**")
    if results.environment:
        out += ["", "---", "", f"Graded with {environment_text(results.environment)}."]
    return "\n".join(out) + "\n"
