"""`check("Q2")` in the student's own notebook: the grader's public checks, run in the student's
kernel on the grader's kind of inputs, printing what passed and a hint for what failed.

It shares everything with the grader: the same inputs (`checks.make_inputs`), the same probe
(`kernel_side.run`, here in-process), the same plain-data round trip and the same
verdicts (`checks.check`). It needs neither the solution nor the hidden tests, so it runs from the
student kit (`python -m grader student-kit`), which has neither: the hidden tests are not asked
for, and the student's functions call their own helpers (the grader lends correct ones).
"""

from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from grader import checks, kernel_side
from grader.checks import QUESTIONS
from grader.execution.runs import ProbeRun
from grader.kernel_side import artefact_io
from grader.reports.results import TestResult

SELF_CHECK_SEED = 7  # not the grader's seed: the self-check is a rehearsal, not the grading


def run_selfcheck(question: str, namespace: dict[str, Any]) -> tuple[TestResult, ...]:
    """Probe the functions defined in `namespace` and judge them with the public tests."""
    inputs = checks.make_inputs(
        question, np.random.default_rng(SELF_CHECK_SEED), reference=None, hidden=False
    )
    with tempfile.TemporaryDirectory(prefix="lab3-selfcheck-") as folder:
        stem = Path(folder) / question.lower()
        inputs_path, outputs_path = artefact_io.probe_files(stem)
        artefact_io.save(inputs_path, inputs)
        try:
            kernel_side.run(namespace, question, str(stem))
            run = ProbeRun(question, "ok", artefact_io.load(outputs_path))
        except Exception as error:  # noqa: BLE001 - reported like the grader reports it
            run = ProbeRun(question, "error", {}, f"{type(error).__name__}: {error}")
    return checks.check(question, inputs, run, hidden=False)


def summary(question: str, tests: tuple[TestResult, ...]) -> str:
    public = [t for t in tests if not t.hidden]
    passed = sum(t.status == "passed" for t in public)
    hidden = len(tests) - len(public)
    lines = [f"{question} self-check: {passed} of {len(public)} tests passed"]
    if hidden:
        lines[0] += f" ({hidden} more, hidden, run when you are graded)"
    for test in public:
        lines.append(f"  {'ok  ' if test.status == 'passed' else 'FAIL'} {test.name}")
        if test.status != "passed" and test.feedback:
            lines.extend(f"         {line}" for line in test.feedback.splitlines())
    # A function that calls another of the student's: here it calls theirs, the grader lends its own.
    lent = getattr(checks.module_of(question), "LENT", None)
    if passed < len(public) and lent is not None:
        caller, callee = lent
        lines.append(
            f"  (here {caller} calls your own {callee}: if {callee}'s own check fails, mend it "
            f"first. When you are graded {caller} gets a correct {callee}, so a mistake in "
            f"{callee} costs its own points only.)"
        )
    return "\n".join(lines)


def check(question: str) -> None:
    """Check one question (Q2, Q4, Q5 or Q6) of the notebook that calls it, and print the result."""
    if os.environ.get("LAB_GRADING") == "1":
        return  # the grader is running this notebook: it checks everything itself
    if question not in QUESTIONS:
        print(f"check: choose one of {', '.join(QUESTIONS)}")
        return
    try:
        tests = run_selfcheck(question, vars(sys.modules["__main__"]))
    except Exception as error:  # noqa: BLE001 - a fault of the self-check's own, not the student's
        print(f"{question} self-check could not run ({type(error).__name__}: {error}); tell a TA.")
        return
    print(summary(question, tests))
