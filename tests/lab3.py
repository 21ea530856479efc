"""Lab 3 as the tests see it: its declaration, its files, and its probes mounted, so that a test
can import a probe module (`probe("q2")`) as the kernel does."""

from __future__ import annotations

import importlib
import json
from types import ModuleType
from typing import Any

from grader import kernel_side
from grader.labs.lab3 import LAB, REPO_ROOT
from grader.model.lab import Question, Test
from grader.reference import Reference

DEFAULT_SOLUTION = LAB.solution_path
DEFAULT_STUDENT = LAB.student_path
QUESTIONS = LAB.question_ids
GRADED_FUNCTIONS = LAB.graded_functions
WRITTEN = LAB.written
NOTEBOOK_NAME = LAB.notebook_name

kernel_side.mount_probes(LAB.probes_path)


def question(question_id: str) -> Question:
    return LAB.question(question_id)


def items_of(question_id: str) -> tuple[Test, ...]:
    return LAB.question(question_id).tests


def rubric_json() -> str:
    """Lab 3's rubric as JSON, `{"tests": {question: [[name, points, hidden], ...]}, "written":
    [id, ...]}`: what a fake grader (a stand-in for `python -m grader grade` in the batch tests)
    needs to write a report, without importing the lab's questions (and torch) itself."""
    tests = {q: [[t.name, t.points, t.hidden] for t in items_of(q)] for q in QUESTIONS}
    return json.dumps({"tests": tests, "written": [w.id for w in WRITTEN]})


def max_score() -> float:
    return LAB.max_score


def probe(module: str) -> ModuleType:
    """A probe module of Lab 3, imported as the kernel imports it."""
    return importlib.import_module(f"grader.kernel_side.probes.{module}")


__all__ = ["LAB", "REPO_ROOT"]


def namespace_of(reference: Reference, *names: str) -> dict[str, Any]:
    """The reference's functions `names` (all of them without), defined afresh in this process:
    for tests that call the solution's functions directly (the grader only ever sends their
    source to a kernel)."""
    namespace: dict[str, Any] = {"__name__": "reference_solution"}
    source = reference.source_of(*(names or tuple(reference.functions)))
    exec(compile(source, "<reference>", "exec"), namespace)
    return namespace
