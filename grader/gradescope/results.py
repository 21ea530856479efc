"""Gradescope's `results.json` for one grading: hidden tests visible only once grades are
published, each written answer one more test worth 0 points, for the TA and the student to read
(a TA scores it by hand in Gradescope's manual grading: docs/ta-guide.md)."""

from __future__ import annotations

import re
from typing import Any

from grader.model.results import GradingResults, WrittenAnswer
from grader.reports.render import ANSWER_FLAGS


def gradescope_results(results: GradingResults) -> dict[str, Any]:
    """`results` in Gradescope's results.json format."""
    tests = []
    for q in results.questions:
        for t in q.tests:
            tests.append(
                {
                    "name": f"{q.id}: {t.name}",
                    "score": t.score,
                    "max_score": t.max_score,
                    "status": "passed" if t.status == "passed" else "failed",
                    "output": t.feedback,
                    "visibility": "after_published" if t.hidden else "visible",
                }
            )
    tests.extend(_gradescope_answer(a) for a in results.answers)
    execution = results.execution
    output = execution.message or f"Notebook execution: {execution.status}"
    if execution.unisolated:
        output += (
            "\nWARNING: graded without isolation (the student's code ran with the grader's rights)."
        )
    return {
        "score": results.score,
        "execution_time": round(execution.seconds, 3),
        "output": output,
        "output_format": "text",  # the message may quote a student's text: never rendered
        "visibility": "visible",
        "stdout_visibility": "hidden",
        "tests": tests,
    }


# Gradescope's results.json spec, "Output String Formatting": "text" (the default for tests)
# renders no HTML, Markdown or ANSI, so a student's answer is shown exactly as typed and nothing
# in it can run on Gradescope's pages; "md" renders "some basic markdown" without saying whether
# HTML inside it is sanitized.
def _gradescope_answer(answer: WrittenAnswer) -> dict[str, Any]:
    """A written answer as a results.json test: 0 points, passed when answered, its text as typed."""
    question = " ".join(re.sub(r"^\s*\**\s*Questions?\.\s*\**\s*", "", answer.question).split())
    if len(question) > 100:
        question = question[:97].rstrip() + "..."
    answered = answer.status == "answered"
    return {
        "name": f"Written {answer.id}: {question}" if question else f"Written {answer.id}",
        "score": 0.0,
        "max_score": 0.0,
        "status": "passed" if answered else "failed",
        "output": answer.text if answered else ANSWER_FLAGS.get(answer.status, answer.status),
        "output_format": "text",
        "visibility": "visible",
    }
