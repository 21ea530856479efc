"""One module per question. Each is pure: `make_inputs(rng, reference)` chooses what the kernel is
asked, and `check(inputs, probe_run, reference)` turns what it answered into scored test results.
A module may also define `illustrate(inputs, probe_run)`: a picture for the feedback page (Q5)."""

from __future__ import annotations

import importlib
from types import ModuleType

from grader.rubric import QUESTIONS


def module_of(question: str) -> ModuleType:
    return importlib.import_module(f"grader.checks.{question.lower()}")


__all__ = ["QUESTIONS", "module_of"]
