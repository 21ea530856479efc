"""A class of fake graded submissions with written answers, for the answer pages and the manual
scores: reports built in-process, or written by a fake worker through the real batch (no kernel)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import nbformat
from lab3 import QUESTIONS, WRITTEN, items_of, rubric_json
from nbformat.v4 import new_code_cell, new_notebook

from grader.answers.pages import Graded
from grader.batch import BatchConfig, BatchSummary, Submission, discover, run_batch
from grader.model.results import (
    ExecutionResult,
    GradingResults,
    QuestionResult,
    TestResult,
    WrittenAnswer,
)

IDS = tuple(w.id for w in WRITTEN)
RUBRIC = rubric_json()

# The worker reads the answers from the notebook's only cell (JSON: id -> text; "" unanswered,
# absent not found) and writes a full-marks report with them.
FAKE_WORKER = r"""
import json, sys
from pathlib import Path
from grader.model.results import (ExecutionResult, GradingResults, QuestionResult, TestResult,
                                    WrittenAnswer)
notebook, report, feedback = map(Path, sys.argv[1:4])
RUBRIC = json.loads(sys.argv[4])  # tests/lab3.py's rubric_json()
source = json.loads(notebook.read_text(encoding="utf-8"))["cells"][0]["source"]
given = json.loads("".join(source))
answers = tuple(
    WrittenAnswer(w, "the question " + w, given.get(w, ""),
                  "not_found" if w not in given else "answered" if given[w] else "unanswered")
    for w in RUBRIC["written"]
)
questions = tuple(
    QuestionResult(q, tuple(TestResult(name, points, points, "passed") for name, points, _ in tests))
    for q, tests in RUBRIC["tests"].items()
)
results = GradingResults(notebook.name, questions, ExecutionResult("ok", 0.1), "fake", answers)
report.write_text(json.dumps(results.to_dict()), encoding="utf-8")
feedback.write_text("fake", encoding="utf-8")
"""


def fake_command(sub: Submission, report: Path, feedback: Path, config) -> list[str]:
    return [sys.executable, "-c", FAKE_WORKER, str(sub.path), str(report), str(feedback), RUBRIC]


def submission(path: Path, answers: dict[str, str]) -> Path:
    """A notebook whose fake grading finds `answers` (id -> text)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    nbformat.write(new_notebook(cells=[new_code_cell(json.dumps(answers))]), path)
    return path


def run(folder: Path, out: Path, **options) -> BatchSummary:
    config = BatchConfig(out=out, command=fake_command, progress=False, **options)
    return run_batch(discover(str(folder)), config)


def results(name: str, answers: dict[str, str]) -> GradingResults:
    """A report in-process, as the fake worker writes it."""
    written = tuple(
        WrittenAnswer(
            i,
            "the question " + i,
            answers.get(i, ""),
            "not_found" if i not in answers else "answered" if answers[i] else "unanswered",
        )
        for i in IDS
    )
    questions = tuple(
        QuestionResult(
            q, tuple(TestResult(i.name, i.points, i.points, "passed") for i in items_of(q))
        )
        for q in QUESTIONS
    )
    return GradingResults(name, questions, ExecutionResult("ok", 0.1), "fake", written)


def a_class(size: int) -> list[Graded]:
    """`size` submissions `s00/lab3.ipynb`, ... each answering every question in its own words."""
    out = []
    for n in range(size):
        relative = f"s{n:02d}/lab3.ipynb"
        answers = {i: f"answer of student {n:02d} to {i}" for i in IDS}
        out.append(Graded(relative, results("lab3.ipynb", answers)))
    return out
