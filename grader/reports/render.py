"""Human renderings of a `GradingResults`: the terminal score table and the student's Markdown."""

from __future__ import annotations

from grader.reports.results import GradingResults, TestResult

NO_ISOLATION = (
    "WARNING: graded without isolation: the submission's code ran with the grader's own rights "
    "and could have read its files (see the TA guide: install bubblewrap)"
)

STATUS_MARK = {"passed": "ok", "failed": "FAIL", "error": "ERROR", "timeout": "TIMEOUT"}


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
    return "\n".join(lines)


def _feedback_line(test: TestResult) -> str:
    if test.hidden:
        return "(hidden test: passed)" if test.status == "passed" else "(hidden test: not passed)"
    return test.feedback.replace("\n", "\n  > ") if test.feedback else ""


def feedback_markdown(results: GradingResults) -> str:
    """The student's feedback: scores, what failed and why; hidden tests show pass/fail only."""
    out = [f"# Lab 3 feedback: {results.submission}", ""]
    out.append(f"**Score: {results.score:g} / {results.max_score:g}**")
    out.append("")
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
    return "\n".join(out) + "\n"
