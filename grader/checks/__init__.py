"""One module per question, each pure: `make_inputs(rng, reference)` chooses what the kernel is asked,
and `checks(inputs)` says, for each graded function, how to judge what the kernel answered. A module
may also define `illustrate(inputs, probe_run)`: a picture for the feedback page (Q5).

The hidden tests live apart, in `checks/hidden/` (modules with the same two functions), so that the
student kit can leave them out: the self-check asks for the public tests only (`hidden=False`), and
the grader for both.

`reference` only lends the kernel correct callees, so that one mistake is not counted twice (the
student's collect_data runs with the reference simple_policy). With `reference=None`, as in the
self-check, the student's own callees are used; no check ever needs the reference's code.
"""

from __future__ import annotations

import importlib
from types import ModuleType
from typing import TYPE_CHECKING, Any

import numpy as np

from grader.checks.common import judge
from grader.execution.runs import ProbeRun
from grader.reports.results import Rollout, TestResult
from grader.rubric import QUESTIONS, RUBRIC

if TYPE_CHECKING:  # the student kit has no reference package: it is only ever passed in
    from grader.reference import Reference

HIDDEN_PACKAGE = "grader.checks.hidden"
QUESTIONS_WITH_HIDDEN_TESTS = frozenset(item.question for item in RUBRIC if item.hidden)


def module_of(question: str) -> ModuleType:
    return importlib.import_module(f"grader.checks.{question.lower()}")


def hidden_modules_of(question: str) -> list[ModuleType]:
    """The hidden tests' module for `question`, if it has hidden tests (imported only when asked)."""
    if question not in QUESTIONS_WITH_HIDDEN_TESTS:
        return []
    return [importlib.import_module(f"{HIDDEN_PACKAGE}.{question.lower()}")]


def make_inputs(
    question: str,
    rng: np.random.Generator,
    reference: Reference | None,
    *,
    hidden: bool = True,
) -> dict[str, Any]:
    """The question's inputs: the public tests' first, then (with `hidden`) the hidden tests' from
    the same generator, so that the public inputs do not depend on whether hidden tests are asked."""
    inputs = module_of(question).make_inputs(rng, reference)
    for module in hidden_modules_of(question) if hidden else []:
        inputs.update(module.make_inputs(rng, reference, inputs))
    return inputs


def check(
    question: str, inputs: dict[str, Any], run: ProbeRun, *, hidden: bool = True
) -> tuple[TestResult, ...]:
    """Scored results for every test of the question; without `hidden` the hidden tests are not run
    (they score 0 as "did not run", and the self-check does not show them)."""
    suites = [module_of(question).checks(inputs)]
    suites += [module.checks(inputs) for module in (hidden_modules_of(question) if hidden else [])]
    return judge(question, run, suites)


def illustrate(question: str, inputs: dict[str, Any], run: ProbeRun) -> Rollout | None:
    module = module_of(question)
    return module.illustrate(inputs, run) if hasattr(module, "illustrate") else None


__all__ = ["QUESTIONS", "check", "illustrate", "make_inputs", "module_of"]
