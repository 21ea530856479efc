"""Issue 31's promise: grading made faster gives every student the same report as before, timings
aside. A class of real, varied submissions (tests/varied_class.py: the solution, single mistakes
in Q2, Q4, Q5 and Q6, a stub, a cell that raises, a syntax error, answers blank or in own words)
graded by today's `python -m grader batch` gets, for each student, the report and the feedback
page the grader before the speed work (88a735c) wrote: tests/fixtures/class-reports/.

The same batch also shows that what a batch makes once, in its forkserver, for all its workers
(grader/batch/preload.py: the lab's questions, the reference, the inputs of the batch's seed, ...)
changes no report: a few of its students graded by plain `grade` processes, which make all of it
themselves, get the same bytes, timings aside (the report, the feedback and its HTML page)."""

from __future__ import annotations

import difflib
import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
from needs import cgroup_problem, skip_unless_available
from varied_class import (
    NOTEBOOK_NAME,
    cases,
    golden,
    grade_class,
    graded,
    normalised,
    outputs_of,
    write_varied_class,
)

from grader.execution.isolation import bwrap_problem

# The golden reports were graded in bubblewrap, within a cgroup: they say so.
pytestmark = [
    *skip_unless_available(
        bwrap_problem(), "grade in bubblewrap", "install it: apt-get install bubblewrap"
    ),
    *skip_unless_available(
        cgroup_problem({}), "bound a grading by a cgroup", "run where a cgroup can be made"
    ),
]


def _flat(value: Any, path: str = "") -> dict[str, Any]:
    """Every leaf of a report by its key path (`questions[1].tests[0].feedback`)."""
    if isinstance(value, dict):
        found: dict[str, Any] = {}
        for key, item in value.items():
            found.update(_flat(item, f"{path}.{key}" if path else key))
        return found
    if isinstance(value, list):
        found = {}
        for i, item in enumerate(value):
            found.update(_flat(item, f"{path}[{i}]"))
        return found
    return {path: value}


def differences(student: str, got: dict[str, Any], want: dict[str, Any]) -> list[str]:
    """One line a differing key: the submission, the key, the golden value and today's."""
    flat_got, flat_want = _flat(got), _flat(want)
    missing = object()
    return [
        f"{student}: {key}: golden {flat_want.get(key, missing)!r} | "
        f"today {flat_got.get(key, missing)!r}".replace(repr(missing), "(absent)")
        for key in sorted(flat_got.keys() | flat_want.keys())
        if flat_got.get(key, missing) != flat_want.get(key, missing)
    ]


def page_difference(student: str, got: str, want: str) -> list[str]:
    """The feedback page's differing lines, as a unified diff (golden first)."""
    if got == want:
        return []
    diff = difflib.unified_diff(
        want.splitlines(), got.splitlines(), "golden", "today", n=1, lineterm=""
    )
    return [f"{student}.md:", *list(diff)[:40]]


def test_the_differences_name_the_submission_and_the_key():
    want = {"score": 10.0, "questions": [{"tests": [{"feedback": ""}]}]}
    got = {"score": 9.5, "questions": [{"tests": [{"feedback": "lost"}]}], "new": 1}
    assert differences("s01", got, want) == [
        "s01: new: golden (absent) | today 1",
        "s01: questions[0].tests[0].feedback: golden '' | today 'lost'",
        "s01: score: golden 10.0 | today 9.5",
    ]


# Graded by plain `grade` processes too: a mistake judged by Q2 (and answers left blank), one by
# Q5's training, and a cell that raises (grader processes are seconds each: three, not the class).
ALONE = ("s02-wrong-sign", "s04-no-zero-grad", "s07-cell-raises")


def graded_alone(folder: Path, alone: Path, student: str) -> tuple[dict[str, Any], str, str]:
    """One student graded by `python -m grader grade`: its report (normalised), feedback, page."""
    report, feedback, page = (alone / f"{student}{suffix}" for suffix in (".json", ".md", ".html"))
    argv = ["grade", str(folder / student / NOTEBOOK_NAME), "--json", str(report)]
    argv += ["--feedback", str(feedback), "--html", str(page)]
    done = subprocess.run(
        [sys.executable, "-m", "grader", *argv], capture_output=True, text=True, timeout=900
    )
    assert done.returncode == 0, done.stderr[-2000:]
    data = normalised(json.loads(report.read_text(encoding="utf-8")))
    return data, feedback.read_text(encoding="utf-8"), page.read_text(encoding="utf-8")


@pytest.mark.kernel
def test_a_class_graded_today_gets_the_reports_of_the_grader_before_the_speed_work(
    tmp_path: Path,
):
    folder, out, alone = tmp_path / "class", tmp_path / "out", tmp_path / "alone"
    write_varied_class(folder)
    grade_class(folder, out)
    alone.mkdir()
    for student in ALONE:  # what the batch's preloaded workers wrote, a plain grade writes
        report, feedback, page = graded_alone(folder, alone, student)
        batch_report, batch_feedback = outputs_of(out, student)
        batch_page = batch_feedback.with_suffix(".html")
        relative = f"{student}/{NOTEBOOK_NAME}"  # (a batch names the notebook by its folder too)
        batched = normalised(json.loads(batch_report.read_text(encoding="utf-8")))
        assert Path(batched.pop("submission")).name == report.pop("submission") == NOTEBOOK_NAME
        assert batched == report, student
        for got, want in ((batch_feedback, feedback), (batch_page, page)):
            assert got.read_text(encoding="utf-8").replace(relative, NOTEBOOK_NAME) == want, (
                student,
                got.suffix,
            )
    today, before = graded(out), golden()
    assert set(today) == set(before) == set(cases())
    found: list[str] = []
    for student in cases():
        (report, page), (golden_report, golden_page) = today[student], before[student]
        found += differences(student, report, golden_report)
        found += page_difference(student, page, golden_page)
    scores = {student: report["score"] for student, (report, _) in today.items()}
    assert not found, (
        "reports differ from the golden ones (if the change is meant: "
        "python tests/varied_class.py --regenerate):\n"
        + "\n".join(found)
        + f"\nscores today: {json.dumps(scores)}"
    )
