"""Grade one notebook: notebook -> execution -> artefacts -> checks -> report.

`grade_notebook` never raises for anything a submission does: failure is a value in the result.
It takes the lab as a value, and runs the grading API's three steps (`checks.grading`): prepare
the inputs (in a thread, while the kernel starts and runs the notebook), probe (in the kernel,
`execution.run`), judge.
"""

from __future__ import annotations

import functools
import os
import threading
import time
from collections.abc import Mapping, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path
from types import ModuleType
from typing import Any

import nbformat

from grader import __version__
from grader.answers import extract_answers, solution_answers
from grader.authoring.build import optional_stubs
from grader.execution import hangs, limits
from grader.execution.config import ExecutionConfig
from grader.execution.home import make_template, ready_template
from grader.execution.isolation import IsolationChoice, bwrap_problem, resolve_isolation
from grader.execution.notebook import InvalidNotebook, read_submission
from grader.execution.resources import PARENT_VARIABLE, ResourceLimits
from grader.execution.watchdog import KILL_DELAY
from grader.execution.zygote import zygote_socket
from grader.model.lab import Lab, LabError, load_lab
from grader.model.questions import Question
from grader.model.results import (
    ExecutionResult,
    ExecutionStatus,
    GradingResults,
    Isolation,
    QuestionResult,
    SkippedCell,
    WrittenAnswer,
)
from grader.model.runs import ProbeRun
from grader.reference import load_reference
from grader.reports.environment import fingerprint

DEFAULT_SEED = 20261212
# What `warm` made once for the gradings this process forks (a batch's forkserver): each
# question's inputs, by (the lab, the seed, the probe time)
_WARMED: dict[tuple[str, int, float], dict[str, dict[str, Any]]] = {}
# ... and the probes' input files they make (checks.grading.encoded), for every grading it forks
_FILES: dict[tuple[str, int, float], dict[str, tuple[bytes, bytes]]] = {}


@dataclass(frozen=True)
class GradingConfig:
    full: bool = False  # run the notebook as a student would (videos, long training)
    cell_timeout: float | None = None  # seconds per cell; None: limits.cell_timeout(full)
    probe_timeout: float = limits.PROBE_TIMEOUT  # seconds for the probes of one question
    budget: float | None = None  # seconds for the cells; None: limits.budget(full)
    # What everything the submission starts may use together (None: no limit)
    memory_limit: int | None = limits.MEMORY_LIMIT  # bytes, page cache and tmpfs included
    max_processes: int | None = limits.MAX_PROCESSES
    cpus: float | None = limits.CPUS
    disk_limit: int | None = limits.DISK_LIMIT  # bytes of the notebook's own folders
    run_as: str | None = None  # run the student's kernel as this user (grader as root)
    isolation: IsolationChoice = (
        limits.ISOLATION
    )  # "auto": bubblewrap, else another user, else none
    unseen: tuple[Path, ...] = ()  # more folders the kernel must not see (a batch's in and out)
    seed: int = DEFAULT_SEED
    # What a batch hands its gradings (its worker's entry reads them from the environment the
    # batch gave it, once: `handed_over`): its zygote's socket, its cgroup parent
    zygote: str | None = None  # kernels are forked from it (execution/zygote.py)
    cgroup_parent: str | None = None  # the gradings' cgroups go under it (resources.prepare_parent)
    isolation_resolved: bool = False  # `isolation` and `run_as` are this machine's already
    # Where the kernels' warm home is kept (execution/home.py: the `grade` command gives the
    # user's cache folder); None: every kernel's home starts empty.
    kernel_cache: Path | None = None

    def resolved(self) -> tuple[GradingConfig, str]:
        """This config with its isolation resolved for this machine (and the kernel's user with
        it), and a note for a human ("" when all is well); once: a resolved config is itself.
        Raises isolation.IsolationUnavailable (or KeyError for an unknown user)."""
        if self.isolation_resolved:
            return self, ""
        isolation, run_as, note = resolve_isolation(self.isolation, self.run_as)
        return replace(self, isolation=isolation, run_as=run_as, isolation_resolved=True), note

    def cells_budget(self) -> float:
        """Seconds for the notebook's cells, all runs of it together."""
        return self.budget or limits.budget(self.full)

    def longest(self, lab: Lab) -> float:
        """The most a grading of `lab` may take, whatever the submission does: the cells' budget,
        every question's probe time (with the wait for a kernel that does not answer after the
        probe's interrupt, and the watchdog's delay for a call that defeats its timeout), and the
        budget of the reruns after a probe's kernel died (one budget as large as the cells', for
        all of them together)."""
        per_question = self.probe_timeout + limits.RESPONSE_TIMEOUT + KILL_DELAY
        return 2 * self.cells_budget() + len(lab.questions) * per_question

    def resources(self) -> ResourceLimits:
        return ResourceLimits(
            self.memory_limit or None,
            self.max_processes or None,
            self.cpus or None,
            self.disk_limit or None,
        )

    def execution(self, lab: Lab) -> ExecutionConfig:
        """The execution's settings, with the isolation resolved for this machine (raises
        isolation.IsolationUnavailable when the isolation asked for cannot be had)."""
        config, _ = self.resolved()
        isolation, run_as = config.isolation, config.run_as
        assert isolation != "auto"
        return ExecutionConfig(
            grading_mode=not self.full,
            cell_timeout=self.cell_timeout or limits.cell_timeout(self.full),
            probe_timeout=self.probe_timeout,
            budget=self.cells_budget(),
            limits=self.resources(),
            cgroup_parent=self.cgroup_parent,
            isolation=isolation,
            run_as=run_as,
            unseen=(lab.solution_path.resolve().parent, *self.unseen),
            probes=lab.probes_path,
            scratch_prefix=f"{lab.name}-grading-",
            optional_stubs=_optional_stubs(lab.student_path),
            kernel_imports=lab.kernel_imports,
            home_template=ready_template(lab.home_caches, self.kernel_cache),
            question_functions=functools.partial(_question_functions, lab),
            zygote=self.zygote,  # the kernel decides whether it can be used
        )


def _grading() -> ModuleType:
    """grader.checks.grading, imported when first needed: by a grading's preparation thread while
    its kernel starts (it imports numpy: 0.2 s the kernel's launch no longer waits for)."""
    from grader.checks import grading

    return grading


def handed_over(environ: Mapping[str, str]) -> dict[str, str | None]:
    """What a batch hands the gradings of its workers through their environment (their only way
    across into the worker process), as GradingConfig's fields: read once, at the worker's entry
    (the `grade` command)."""
    return {"zygote": zygote_socket(environ), "cgroup_parent": environ.get(PARENT_VARIABLE)}


def _question_functions(lab: Lab) -> tuple[tuple[str, tuple[str, ...]], ...]:
    """Each question's graded functions (asked by the execution once a cell hangs, or for the
    probes: the lab's questions are imported by then, in the preparation's thread)."""
    return tuple((q.id, q.functions) for q in lab.questions)


@functools.cache
def _optional_stubs(student: Path) -> frozenset[str]:
    """What the stubs of the lab's optional parts raise (from its student notebook)."""
    try:
        return frozenset(optional_stubs(nbformat.read(student, as_version=4)))
    except Exception:  # noqa: BLE001 - no student notebook to read: nothing is optional
        return frozenset()


def not_graded(
    lab: Lab,
    submission: str,
    status: ExecutionStatus,
    message: str,
    seconds: float,
    isolation: Isolation = "none",
) -> GradingResults:
    """The report of a submission that could not be graded: every question present, at 0."""
    execution = ExecutionResult(status, seconds, (), message, isolation)
    questions = tuple(_grading().all_failed(q, f"not graded: {message}") for q in lab.questions)
    environment = fingerprint(lab.packages, grader=__version__, isolation=isolation)
    answers = written_answers(lab, None)
    return GradingResults(
        submission, questions, execution, __version__, answers, environment, lab.name, lab.title
    )


def written_answers(lab: Lab, nb: nbformat.NotebookNode | None) -> tuple[WrittenAnswer, ...]:
    """The submission's written answers, each declared question present ("not_found" when the
    notebook could not be read, or when the declarations cannot be: never an exception)."""
    try:
        specs, own = solution_answers(lab.solution_path)
    except Exception:  # noqa: BLE001 - no solution to read: a grading without written answers
        return ()
    if nb is not None:
        try:
            return extract_answers(nb, specs, own)
        except Exception:  # noqa: BLE001 - a notebook shaped beyond what extraction expects
            pass
    return tuple(WrittenAnswer(s.id, s.question, "", "not_found") for s in specs)


def grade_notebook(
    path: Path, config: GradingConfig | None = None, lab: Lab | None = None
) -> GradingResults:
    """Grade one submission of `lab` (Lab 3 by default). Never raises: whatever happens, the
    result has every question, unless the lab's own declarations do not fit together (LabError,
    naming them)."""
    lab = lab or load_lab()
    started = time.monotonic()
    try:
        return _grade(path, config or GradingConfig(), lab, started)
    except LabError:  # the lab itself does not load: no submission of it can be graded
        raise
    except Exception as error:  # a bug of the grader's own: still a report, and a message for TAs
        message = f"internal grader error ({type(error).__name__}: {error}); tell a TA"[:300]
        return not_graded(lab, path.name, "grader_error", message, time.monotonic() - started)


def _grade(path: Path, config: GradingConfig, lab: Lab, started: float) -> GradingResults:
    try:
        nb = read_submission(path)
    except InvalidNotebook as error:
        seconds = time.monotonic() - started
        return not_graded(lab, path.name, "invalid_notebook", str(error), seconds)
    execution_config = config.execution(lab)
    # The grader's own preparation (importing the lab's questions, reading the reference,
    # choosing inputs: two seconds) runs in a thread while the kernel starts and runs the notebook;
    # each question is judged there too, as soon as its probe has run, while the next one runs.
    # What imports the lab's heavy libraries waits until the kernel has started (`prepared_inputs`).
    early: dict[str, Early] = {}
    kernel_started = threading.Event()
    warmed_as = (lab.spec, config.seed, config.probe_timeout)  # what `warm` may have made
    with ThreadPoolExecutor(max_workers=1) as pool:
        prepared = pool.submit(
            prepared_inputs, lab, config.seed, config.probe_timeout, kernel_started
        )
        if config.kernel_cache and lab.home_caches and execution_config.home_template is None:
            pool.submit(make_template, lab.home_caches, config.kernel_cache, os.environ)  # (next)

        def judge_early(run: ProbeRun, skipped: tuple[SkippedCell, ...]) -> None:
            question = next(q for q in lab.questions if q.id == run.question)
            cells = submitted_cells(nb, skipped)
            inputs = prepared.result()[question.id]
            early[question.id] = Early(
                run, skipped, pool.submit(_judged, question, inputs, run, cells)
            )

        # (imported here: nbclient, jupyter_client and zmq, 0.1 s, are for a grading's kernel,
        # not for the commands that only read the pipeline's reports: a batch's own process)
        from grader.execution.run import run_submission

        try:
            execution, runs = run_submission(
                nb,
                path.parent,
                lambda: _grading().requests(lab, prepared.result(), _FILES.get(warmed_as)),
                execution_config,
                notebook_name=path.name,
                on_run=judge_early,
                on_start=kernel_started.set,
            )
        except Exception as error:  # the kernel could not even start, or the client broke
            execution, runs = _not_run(lab, error, started, execution_config.isolation)
        finally:
            kernel_started.set()  # (no kernel started: the preparation need not wait)
        inputs = prepared.result()
    cells = submitted_cells(nb, execution.skipped_cells)
    judged = {q.id: _early(early.get(q.id), runs[q.id], execution) for q in lab.questions}
    questions = tuple(
        judged[q.id] or _judged(q, inputs[q.id], runs[q.id], cells) for q in lab.questions
    )
    environment = fingerprint(
        lab.packages, grader=__version__, seed=config.seed, isolation=execution_config.isolation
    )
    answers = written_answers(lab, nb)
    return GradingResults(
        path.name, questions, execution, __version__, answers, environment, lab.name, lab.title
    )


def _judged(
    question: Question, inputs: dict[str, Any], run: ProbeRun, cells: list[str]
) -> QuestionResult:
    return _grading().judge(question, inputs, run, cells)


@dataclass(frozen=True)
class Early:
    """A question judged as soon as its probe had run: the run it judged, the cells skipped then."""

    run: ProbeRun
    skipped: tuple[SkippedCell, ...]
    verdict: Future[QuestionResult]


def _early(early: Early | None, run: ProbeRun, execution: ExecutionResult) -> QuestionResult | None:
    """The early verdict, if it judged what the grading's end has: the same run and the same
    cells (a later probe's rerun of the notebook may have skipped another cell, or the grading
    broke off: the question is then judged again, now, as it would have been)."""
    if early is None or early.run is not run or early.skipped != execution.skipped_cells:
        return None
    try:
        return early.verdict.result()
    except Exception:  # noqa: BLE001 - judged again, now, where the error says what it is
        return None


def prepared_inputs(
    lab: Lab, seed: int, probe_timeout: float, kernel_started: threading.Event | None = None
) -> dict[str, dict[str, Any]]:
    """Every question's inputs (`grading.prepare` with the lab's reference): those `warm` made,
    when it made them for this lab, seed and probe time, else made now. The same either way: they
    come from the seed alone. The warmed ones are handed over once, not copied: a forked grading
    has them as its own (copying would touch every page the fork shares), and a later grading in
    the same process makes its own.

    Made now, the reference and the lab's declarations come first; the inputs, which import the
    lab's heavy libraries, wait for `kernel_started`: torch's initialisation holds the interpreter
    for a quarter of a second and more, which would keep this process from reading the starting
    kernel's messages (the kernel's start took up to 0.4 s longer), while the notebook's first
    cells, which import torch too, leave it only waiting."""
    warmed = _WARMED.pop((lab.spec, seed, probe_timeout), None)
    if warmed is not None:
        return warmed
    grading, reference = _grading(), load_reference(lab)
    lab.questions  # noqa: B018 - the declarations, imported and checked meanwhile
    if kernel_started is not None:
        kernel_started.wait()
    return grading.prepare(lab, seed, reference, probe_timeout=probe_timeout)


def warm(lab: Lab, seed: int = DEFAULT_SEED, probe_timeout: float = limits.PROBE_TIMEOUT) -> None:
    """Make once, in a process that forks gradings (a batch's forkserver), what each of them would
    otherwise make alike: the lab's questions, its reference, every question's inputs for `seed`
    (a batch's seed is the default) and the probes' files of them, the solution's written
    questions (their prompts rendered as the feedback page shows them), the student notebook's
    stubs, the environment's versions and the isolation's check. Nothing here runs a submission's
    code, nor starts a thread (torch computes only the inputs' small tensors, on one thread): what
    a fork inherits is plain data."""
    from grader.reports.safe_markdown import markdown_as_safe_html

    key = (lab.spec, seed, probe_timeout)
    _WARMED[key] = inputs = prepared_inputs(lab, seed, probe_timeout)
    _FILES[key] = _grading().encoded(lab, inputs)
    for answer in written_answers(lab, None):
        markdown_as_safe_html(answer.question)  # (every feedback page shows the prompts)
    _optional_stubs(lab.student_path)
    fingerprint(lab.packages, grader=__version__)
    bwrap_problem()


def submitted_cells(nb: nbformat.NotebookNode, skipped_cells: Sequence[SkippedCell]) -> list[str]:
    """The submission's code cells as the judges may read them: all but those skipped (a cell
    passed over after a hang still defined its functions: it stays)."""
    skipped = {c.cell for c in skipped_cells if not hangs.passed_over(c.why)}
    return [
        cell.source
        for number, cell in enumerate(nb.cells, start=1)
        if cell.cell_type == "code" and number not in skipped
    ]


def _not_run(
    lab: Lab, error: Exception, started: float, isolation: Isolation
) -> tuple[ExecutionResult, dict[str, ProbeRun]]:
    message = f"the notebook could not be run: {type(error).__name__}: {error}"[:300]
    execution = ExecutionResult("kernel_died", time.monotonic() - started, (), message, isolation)
    return execution, {q: ProbeRun(q, "kernel_died", {}, message) for q in lab.question_ids}
