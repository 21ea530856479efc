"""`check("Q2")` in the student's own notebook: the grader's public checks, run in the student's
kernel on the grader's kind of inputs, printing what passed and a hint for what failed.

It shares everything with the grader: the same inputs (`checks.qN.make_inputs`), the same probe
(`execution.kernel_side.run`, here in-process), the same plain-data round trip and the same
verdicts (`checks.qN.check`). Hidden tests are not shown: the grader runs them.
"""

from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from grader.checks import QUESTIONS, module_of
from grader.execution import artefact_io, kernel_side
from grader.execution.runs import ProbeRun
from grader.reference import load_reference
from grader.reports.results import TestResult

SELF_CHECK_SEED = 7  # not the grader's seed: the self-check is a rehearsal, not the grading


def run_selfcheck(question: str, namespace: dict[str, Any]) -> tuple[TestResult, ...]:
    """Probe the functions defined in `namespace` and judge them, as the grader would."""
    reference = load_reference()
    module = module_of(question)
    inputs = module.make_inputs(np.random.default_rng(SELF_CHECK_SEED), reference)
    with tempfile.TemporaryDirectory(prefix="lab3-selfcheck-") as folder:
        stem = Path(folder) / question.lower()
        inputs_path, outputs_path = artefact_io.probe_files(stem)
        artefact_io.save(inputs_path, inputs)
        try:
            kernel_side.run(namespace, question, str(stem))
            run = ProbeRun(question, "ok", artefact_io.load(outputs_path))
        except Exception as error:  # noqa: BLE001 - reported like the grader reports it
            run = ProbeRun(question, "error", {}, f"{type(error).__name__}: {error}")
    return module.check(inputs, run, reference)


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
    except (OSError, RuntimeError) as error:  # e.g. a kit installed without its solutions folder
        print(f"{question} self-check is unavailable here ({error}).")
        return
    print(summary(question, tests))
