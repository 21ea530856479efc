"""Grade one notebook: notebook -> execution -> artefacts -> checks -> report.

`grade_notebook` never raises for anything a submission does: failure is a value in the result.
"""

from __future__ import annotations

import functools
import os
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import nbformat
import numpy as np

from grader import __version__, checks
from grader.answers import extract_answers, solution_answers
from grader.authoring.build import STUB_MESSAGE, stubbed_functions
from grader.checks.common import Verdict, to_results
from grader.execution import limits
from grader.execution.environment import fingerprint
from grader.execution.kernel import KILL_DELAY, RESPONSE_TIMEOUT, ExecutionConfig, run_submission
from grader.execution.notebook import InvalidNotebook, read_submission
from grader.execution.resources import PARENT_VARIABLE, ResourceLimits
from grader.execution.sandbox import IsolationChoice, resolve_isolation
from grader.execution.zygote import zygote_socket
from grader.model.lab import Lab, Question, load_lab
from grader.model.results import (
    ExecutionResult,
    ExecutionStatus,
    GradingResults,
    Isolation,
    QuestionResult,
    WrittenAnswer,
)
from grader.model.runs import ProbeRequest, ProbeRun
from grader.reference import load_reference
from grader.reference.solution import solution_path

DEFAULT_SEED = 20261212
DEFAULT_PROBE_TIMEOUT = limits.PROBE_TIMEOUT  # the checks' per-call timeouts are sized to fit in it


@dataclass(frozen=True)
class GradingConfig:
    full: bool = False  # run the notebook as a student would (videos, long training)
    cell_timeout: float | None = None  # seconds per cell; None: limits.cell_timeout(full)
    probe_timeout: float = DEFAULT_PROBE_TIMEOUT  # seconds for the probes of one question
    budget: float | None = None  # seconds for the cells; None: limits.budget(full)
    # What everything the submission starts may use together (None: no limit)
    memory_limit: int | None = limits.MEMORY_LIMIT  # bytes, page cache and tmpfs included
    max_processes: int | None = limits.MAX_PROCESSES
    cpus: float | None = limits.CPUS
    disk_limit: int | None = limits.DISK_LIMIT  # bytes of the notebook's own folders
    run_as: str | None = None  # run the student's kernel as this user (grader as root)
    isolation: IsolationChoice = "auto"  # bubblewrap where it runs, else another user, else none
    hidden: tuple[Path, ...] = ()  # more folders the kernel must not see (a batch's in and out)
    seed: int = DEFAULT_SEED

    def cells_budget(self) -> float:
        """Seconds for the notebook's cells, all runs of it together."""
        return self.budget or limits.budget(self.full)

    def longest(self, lab: Lab | None = None) -> float:
        """The most a grading may take, whatever the submission does: the cells' budget, every
        question's probe time (with the wait for a kernel that does not answer after the probe's
        interrupt, and the watchdog's delay for a call that defeats its timeout), and the budget
        of the reruns after a probe's kernel died (one budget as large as the cells', for all of
        them together)."""
        lab = lab or load_lab()
        per_question = self.probe_timeout + RESPONSE_TIMEOUT + KILL_DELAY
        return 2 * self.cells_budget() + len(lab.questions) * per_question

    def resources(self) -> ResourceLimits:
        return ResourceLimits(
            self.memory_limit or None,
            self.max_processes or None,
            self.cpus or None,
            self.disk_limit or None,
        )

    def execution(self, lab: Lab | None = None) -> ExecutionConfig:
        """The execution's settings, with the isolation resolved for this machine (raises
        sandbox.IsolationUnavailable when the isolation asked for cannot be had)."""
        lab = lab or load_lab()
        isolation, run_as, _ = resolve_isolation(self.isolation, self.run_as)
        return ExecutionConfig(
            grading_mode=not self.full,
            cell_timeout=self.cell_timeout or limits.cell_timeout(self.full),
            probe_timeout=self.probe_timeout,
            budget=self.cells_budget(),
            limits=self.resources(),
            cgroup_parent=os.environ.get(PARENT_VARIABLE),  # a batch's (resources.prepare_parent)
            isolation=isolation,
            run_as=run_as,
            hidden=(solution_path().resolve().parent, *self.hidden),
            probes=lab.probes_path,
            scratch_prefix=f"{lab.name}-grading-",
            optional_stubs=optional_stubs(lab),
            zygote=zygote_socket(os.environ),  # the kernel decides whether it can be used
        )


@functools.cache
def _stubs_of(student: Path) -> tuple[str, ...]:
    try:
        return stubbed_functions(nbformat.read(student, as_version=4))
    except Exception:  # noqa: BLE001 - no student notebook to read: nothing is optional
        return ()


def optional_stubs(lab: Lab) -> frozenset[str]:
    """What the stubs of the lab's optional parts raise: the student notebook's stubs of
    functions that no question grades (Lab 3's collect_long_data)."""
    graded = set(lab.graded_functions)
    optional = [name for name in _stubs_of(lab.student_path) if name not in graded]
    return frozenset(STUB_MESSAGE.format(name=name) for name in optional)


def _all_failed(question: Question, feedback: str) -> QuestionResult:
    # (the grader's own words, about the file or the grader: fit for a hidden test too)
    verdicts = [Verdict(item.name, 0.0, feedback, "error", feedback) for item in question.tests]
    return QuestionResult(question.id, to_results(question, verdicts))


def not_graded(
    submission: str,
    status: ExecutionStatus,
    message: str,
    seconds: float,
    isolation: Isolation = "none",
) -> GradingResults:
    """The report of a submission that could not be graded: every question present, at 0."""
    execution = ExecutionResult(status, seconds, (), message, isolation)
    questions = tuple(_all_failed(q, f"not graded: {message}") for q in load_lab().questions)
    environment = fingerprint(load_lab().packages, grader=__version__, isolation=isolation)
    answers = written_answers(None)
    return GradingResults(submission, questions, execution, __version__, answers, environment)


def written_answers(nb: nbformat.NotebookNode | None) -> tuple[WrittenAnswer, ...]:
    """The submission's written answers, each declared question present ("not_found" when the
    notebook could not be read, or when the declarations cannot be: never an exception)."""
    try:
        specs, own = solution_answers(solution_path())
    except Exception:  # noqa: BLE001 - no solution to read: a grading without written answers
        return ()
    if nb is not None:
        try:
            return extract_answers(nb, specs, own)
        except Exception:  # noqa: BLE001 - a notebook shaped beyond what extraction expects
            pass
    return tuple(WrittenAnswer(s.id, s.question, "", "not_found") for s in specs)


def _judge(question: Question, inputs: dict, run: ProbeRun) -> QuestionResult:
    try:
        tests = checks.check(question, inputs, run)
    except Exception as error:  # a bug in a check must not cost the batch: report it instead
        return _all_failed(question, f"internal grader error in this check ({error!r}); tell a TA")
    try:  # a picture for the feedback page, where a question has one
        rollout = checks.illustrate(question, inputs, run)
    except Exception:  # noqa: BLE001 - weights the kernel sent that make no model: no picture
        rollout = None
    return QuestionResult(question.id, tests, rollout)


def grade_notebook(path: Path, config: GradingConfig | None = None) -> GradingResults:
    """Grade one submission. Never raises: whatever happens, the result has every question."""
    started = time.monotonic()
    try:
        return _grade(path, config or GradingConfig(), started)
    except Exception as error:  # a bug of the grader's own: still a report, and a message for TAs
        message = f"internal grader error ({type(error).__name__}: {error}); tell a TA"[:300]
        return not_graded(path.name, "kernel_died", message, time.monotonic() - started)


def _grade(path: Path, config: GradingConfig, started: float) -> GradingResults:
    try:
        nb = read_submission(path)
    except InvalidNotebook as error:
        return not_graded(path.name, "invalid_notebook", str(error), time.monotonic() - started)
    lab = load_lab()
    execution_config = config.execution(lab)
    # The grader's own preparation (importing the lab's questions and torch, reading the reference,
    # choosing inputs: two seconds) runs in a thread while the kernel starts and runs the notebook.
    with ThreadPoolExecutor(max_workers=1) as pool:
        prepared = pool.submit(_prepare, lab, config.seed, config.probe_timeout)

        def requests() -> list[ProbeRequest]:
            probes = {q.id: q.probe for q in lab.questions}
            return [
                ProbeRequest(q, probes[q], checks.kernel_inputs(inputs))
                for q, inputs in prepared.result().items()
            ]

        try:
            execution, runs = run_submission(
                nb, path.parent, requests, execution_config, notebook_name=path.name
            )
        except Exception as error:  # the kernel could not even start, or the client broke
            execution, runs = _not_run(lab, error, started, execution_config.isolation)
        inputs = prepared.result()
    submitted = {checks.SUBMITTED: submitted_cells(nb, execution)}
    questions = tuple(_judge(q, {**inputs[q.id], **submitted}, runs[q.id]) for q in lab.questions)
    environment = fingerprint(
        lab.packages, grader=__version__, seed=config.seed, isolation=execution_config.isolation
    )
    answers = written_answers(nb)
    return GradingResults(path.name, questions, execution, __version__, answers, environment)


def submitted_cells(nb: nbformat.NotebookNode, execution: ExecutionResult) -> list[str]:
    """The submission's code cells as the judges may read them: all but those skipped."""
    skipped = {c.cell for c in execution.skipped_cells}
    return [
        cell.source
        for number, cell in enumerate(nb.cells, start=1)
        if cell.cell_type == "code" and number not in skipped
    ]


def _prepare(lab: Lab, seed: int, probe_timeout: float) -> dict[str, dict]:
    """Each question's inputs (public and hidden tests', with the reference's callees to lend the
    kernel) from one seeded generator. Torch is imported here, in the thread; its optimisers are
    not: no check runs one in the grader's process (the kernel does), and their first use imports
    torch._dynamo, 1.5 CPU seconds."""
    import torch  # noqa: F401 - the checks' inputs and judging need it: imported off the main thread

    reference = load_reference()
    rng = np.random.default_rng(seed)
    inputs = {q.id: checks.make_inputs(q, rng, reference) for q in lab.questions}
    return {q: _fit_call_timeouts(i, probe_timeout) for q, i in inputs.items()}


def _fit_call_timeouts(inputs: dict, probe_timeout: float) -> dict:
    """The checks size each call's timeout so that all of a question's calls that may hang end
    within the default probe time; a shorter probe time shrinks them alike, so that a hanging call
    still costs only its own tests."""
    if probe_timeout >= DEFAULT_PROBE_TIMEOUT or "call_timeout" not in inputs:
        return inputs
    scale = probe_timeout / DEFAULT_PROBE_TIMEOUT
    fitted = {name: seconds * scale for name, seconds in inputs["call_timeout"].items()}
    return {**inputs, "call_timeout": fitted}


def _not_run(
    lab: Lab, error: Exception, started: float, isolation: Isolation
) -> tuple[ExecutionResult, dict[str, ProbeRun]]:
    message = f"the notebook could not be run: {type(error).__name__}: {error}"[:300]
    execution = ExecutionResult("kernel_died", time.monotonic() - started, (), message, isolation)
    return execution, {q: ProbeRun(q, "kernel_died", {}, message) for q in lab.question_ids}
