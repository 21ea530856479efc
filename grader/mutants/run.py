"""Grading the mutants: the solution defined once in this process, each mutant probed in a forked
child, judged here.

The solution is the lab author's trusted code: its mutants run outside the sandbox, in children
of this process. The parent defines the solution's namespace once (its imports, torch and the
like, done once), makes the pipeline's inputs (its seed, hidden tests included), then for each
mutant forks a child that applies the notebook's settings, defines the mutated function again from
its changed cell, runs the probes of the questions that grade that function (a lent callee is the
reference's, so no other question sees the change) into a scratch folder, and exits. The parent
kills a child that overruns its time (a mutant may loop forever: its tests time out, as in a real
grading) and judges the artefacts with the grader's own `checks.grading.judge`, against the
solution's own grading, made the same way. `jobs` children run at once.
"""

from __future__ import annotations

import ast
import contextlib
import importlib
import json
import os
import shutil
import signal
import tempfile
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import nbformat

from grader import kernel_side
from grader.checks import grading
from grader.checks.grading import kernel_inputs
from grader.execution import in_process
from grader.model.lab import Lab, Question
from grader.model.results import QuestionResult, TestResult
from grader.model.runs import ProbeRun
from grader.mutants.generate import Mutant
from grader.reference import load_reference

GRACE_SECONDS = 5.0  # a child's time past its questions' probe times before it is killed
POLL_SECONDS = 0.002
STATUS = "status.json"


@dataclass(frozen=True)
class Solution:
    """The solution notebook, defined once in this process, and the pipeline's inputs."""

    lab: Lab
    namespace: dict[str, Any]
    settings: list
    inputs: dict[str, dict[str, Any]]
    cells: list[str]  # every cell's source ("" for a cell that is not code)
    code: list[bool]  # which cells are code
    defined_in: dict[str, int]  # a graded function -> the index of the cell defining it
    functions: dict[str, str]  # a graded function -> its source, as written in its cell
    timeout: float  # seconds for one question's probe
    notebook: nbformat.NotebookNode | None = None
    tag: str = "solution"

    def define_more(self, names: set[str]) -> None:
        """Bind the notebook's globals among `names` that the namespace lacks (a mutant may read
        one the solution's functions do not), as a kernel has them all."""
        if self.notebook is None:
            return
        with in_process.grading_mode():
            in_process.define_more(self.notebook, self.namespace, names, self.tag)

    def submitted(self, changed: dict[int, str] | None = None) -> list[str]:
        """The code cells as the judges read them, with `changed` cells (by index) replaced."""
        changed = changed or {}
        return [
            changed.get(i, c)
            for i, (c, code) in enumerate(zip(self.cells, self.code, strict=True))
            if code
        ]


def _definitions(cells: list[str], code: list[bool], names: tuple[str, ...]) -> dict[str, tuple]:
    """Each function's last top-level definition: (cell index, its source in the cell)."""
    found: dict[str, tuple[int, str]] = {}
    for index, (source, is_code) in enumerate(zip(cells, code, strict=True)):
        if not is_code:
            continue
        text = in_process.cell_source(source)
        try:
            tree = ast.parse(text)
        except SyntaxError:
            continue
        for node in tree.body:
            if isinstance(node, ast.FunctionDef) and node.name in names:
                found[node.name] = (index, ast.get_source_segment(text, node) or "")
    return found


def define_solution(lab: Lab, seed: int, timeout: float, question: str | None = None) -> Solution:
    """The solution's namespace and the pipeline's inputs (seed `seed`, hidden tests too; each
    call's timeout fitted to `timeout` seconds a question, as `grade --probe-timeout` would)."""
    nb = nbformat.read(lab.solution_path, as_version=4)
    for module in (*lab.preload, *lab.kernel_imports):  # once here, not in every child
        importlib.import_module(module)
    kernel_side.mount_probes(lab.probes_path)
    roots = lab.graded_functions
    tag = f"{lab.name} solution"
    with in_process.grading_mode():
        namespace = in_process.define(nb, roots, tag)
    settings = in_process.settings(nb, roots, tag)
    # Here too, before any of the lab's computations: a library's threads started in this process
    # (torch's) do not survive a fork, and a child would wait for them.
    in_process.apply(settings, namespace)
    inputs = grading.prepare(
        lab, seed, load_reference(lab), probe_timeout=timeout, with_hidden=True, only=question
    )
    cells = [c.source if c.cell_type == "code" else "" for c in nb.cells]
    code = [c.cell_type == "code" for c in nb.cells]
    found = _definitions(cells, code, roots)
    missing = [name for name in roots if name not in found]
    if missing:
        raise in_process.NeedsKernel(f"the solution defines no {', '.join(missing)}")
    return Solution(
        lab,
        namespace,
        settings,
        inputs,
        cells,
        code,
        {name: found[name][0] for name in roots},
        {name: found[name][1] for name in roots},
        timeout,
        nb,
        tag,
    )


# ---- one child ----------------------------------------------------------------------------------


@dataclass(frozen=True)
class Task:
    """What one child grades: the solution with `function`'s cell changed (none: the solution
    itself), on `questions`."""

    key: int
    questions: tuple[Question, ...]
    function: str = ""
    cell: int = -1
    cell_source: str = ""


def _quiet() -> None:
    """The child's output goes nowhere: a mutant's prints are not the tool's."""
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 1)
    os.dup2(devnull, 2)
    os.close(devnull)


def _child(solution: Solution, task: Task, folder: Path) -> None:
    """In the forked child: define the mutant, run its questions' probes, write what happened."""
    status: dict[str, Any] = {}
    try:
        _quiet()
        signal.signal(signal.SIGINT, signal.SIG_DFL)
        os.environ[in_process.GRADING_VARIABLE] = "1"
        namespace = solution.namespace
        in_process.apply(solution.settings, namespace)
        if task.function:
            tag = f"{solution.lab.name} mutant {task.key}"
            in_process.redefine(namespace, task.cell_source, task.function, task.cell + 1, tag)
        for q in task.questions:
            asked = kernel_inputs(solution.inputs[q.id])
            status[q.id] = in_process.run_probe(namespace, q.id, q.probe, asked, folder)
            (folder / STATUS).write_text(json.dumps(status), encoding="utf-8")
    except BaseException as error:  # noqa: BLE001 - whatever the mutant did, the child says it
        status["defined"] = f"{type(error).__name__}: {error}"[:300]
        with contextlib.suppress(Exception):
            (folder / STATUS).write_text(json.dumps(status), encoding="utf-8")
    finally:
        os._exit(0)


def _runs(task: Task, folder: Path, killed: str) -> dict[str, ProbeRun]:
    """Each question's probe run, from what the child left in `folder`; `killed` the reason the
    parent stopped it ("" when it exited)."""
    try:
        status = json.loads((folder / STATUS).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        status = {}
    runs = {}
    for q in task.questions:
        if q.id in status and not status[q.id]:
            runs[q.id] = in_process.read_run(q.id, in_process.outputs_of(q.id, folder))
        elif q.id in status:
            runs[q.id] = ProbeRun(q.id, "error", {}, status[q.id])
        elif killed:
            runs[q.id] = ProbeRun(q.id, "timeout", {}, killed, culprit=task.function)
        else:
            why = status.get("defined") or "the mutant's process ended before its probe did"
            runs[q.id] = ProbeRun(q.id, "kernel_died", {}, why)
    return runs


# ---- many children --------------------------------------------------------------------------


@dataclass
class _Running:
    task: Task
    folder: Path
    deadline: float
    started: float


@dataclass(frozen=True)
class Outcome:
    """What one task's grading gave: each question's results, and how long it took."""

    task: Task
    questions: dict[str, QuestionResult]
    seconds: float
    timed_out: bool = False


def _judge(solution: Solution, task: Task, runs: dict[str, ProbeRun]) -> dict[str, QuestionResult]:
    changed = {task.cell: task.cell_source} if task.function else {}
    cells = solution.submitted(changed)
    return {
        q.id: grading.judge(q, solution.inputs[q.id], runs[q.id], cells) for q in task.questions
    }


def run_tasks(solution: Solution, tasks: list[Task], jobs: int = 2) -> Iterator[Outcome]:
    """Grade every task, `jobs` children at a time; each outcome as soon as it is judged."""
    pending = list(reversed(tasks))
    running: dict[int, _Running] = {}
    scratch = Path(tempfile.mkdtemp(prefix=f"{solution.lab.name}-mutants-"))
    try:
        while pending or running:
            while pending and len(running) < max(1, jobs):
                task = pending.pop()
                folder = scratch / str(task.key)
                folder.mkdir()
                pid = os.fork()
                if pid == 0:
                    _child(solution, task, folder)
                allowed = solution.timeout * len(task.questions) + GRACE_SECONDS
                now = time.monotonic()
                running[pid] = _Running(task, folder, now + allowed, now)
            pid, _ = os.waitpid(-1, os.WNOHANG)
            killed = ""
            if pid == 0:
                now = time.monotonic()
                late = [p for p, r in running.items() if now > r.deadline]
                if not late:
                    time.sleep(POLL_SECONDS)
                    continue
                pid = late[0]
                with contextlib.suppress(ProcessLookupError):
                    os.kill(pid, signal.SIGKILL)
                os.waitpid(pid, 0)
                seconds = now - running[pid].started
                killed = f"the mutant ran past {seconds:.0f} s and was stopped"
            done = running.pop(pid)
            runs = _runs(done.task, done.folder, killed)
            questions = _judge(solution, done.task, runs)
            seconds = time.monotonic() - done.started
            shutil.rmtree(done.folder, ignore_errors=True)
            yield Outcome(done.task, questions, seconds, bool(killed))
    finally:
        for pid in running:
            with contextlib.suppress(ProcessLookupError, ChildProcessError):
                os.kill(pid, signal.SIGKILL)
                os.waitpid(pid, 0)
        shutil.rmtree(scratch, ignore_errors=True)


# ---- a mutant's verdict -------------------------------------------------------------------------


@dataclass(frozen=True)
class Graded:
    """A mutant graded against the solution: the points it lost, the tests that caught it (lost
    points on it), the tests of its function that still passed, and what is wrong with the
    rubric or the declarations where something is."""

    mutant: Mutant
    lost: float
    caught_public: tuple[str, ...]
    caught_hidden: tuple[str, ...]
    passed: tuple[str, ...]
    seconds: float
    timed_out: bool = False
    defects: tuple[str, ...] = field(default=())

    @property
    def verdict(self) -> str:
        """public (a public test caught it), hidden (only hidden tests did), equivalent (declared
        so, and it lost nothing) or survived."""
        if self.caught_public:
            return "public"
        if self.caught_hidden:
            return "hidden"
        return "equivalent" if self.mutant.equivalent is not None else "survived"


def _tests(results: dict[str, QuestionResult]) -> dict[tuple[str, str], TestResult]:
    return {(qid, t.name): t for qid, r in results.items() for t in r.tests}


def graded(
    mutant: Mutant, outcome: Outcome, baseline: dict[str, QuestionResult], lab: Lab
) -> Graded:
    base, mine = _tests(baseline), _tests(outcome.questions)
    lost, public, hidden, passed = 0.0, [], [], []
    functions = {(q.id, t.name): t.function for q in lab.questions for t in q.tests}
    for key, result in mine.items():
        before = base[key].score if key in base else result.max_score
        drop = max(0.0, before - result.score)
        if drop > 1e-9:
            lost += drop
            (hidden if result.hidden else public).append(key[1])
        elif functions.get(key) == mutant.function:
            passed.append(key[1])
    defects = []
    for name in mutant.about:
        if name in passed:
            defects.append(f"{name!r} passed it, though it is about it")
    if mutant.equivalent is not None and lost > 1e-9:
        defects.append(
            f"declared equivalent ({mutant.equivalent.reason}) but it lost {lost:g} points"
        )
    if not public and hidden and not mutant.hidden_only:
        defects.append("only hidden tests catch it, and no declaration says why")
    return Graded(
        mutant,
        round(lost, 6),
        tuple(public),
        tuple(hidden),
        tuple(passed),
        outcome.seconds,
        outcome.timed_out,
        tuple(defects),
    )


def grade_mutants(
    solution: Solution,
    mutants: tuple[Mutant, ...],
    jobs: int = 2,
    on_graded: Callable[[Graded], None] | None = None,
) -> tuple[dict[str, QuestionResult], list[Graded]]:
    """The solution's own grading on the questions the mutants need, and each mutant graded
    against it (in the mutants' order)."""
    lab = solution.lab
    read = set().union(*(in_process.globals_of(m.source) for m in mutants)) if mutants else set()
    solution.define_more(read)
    needed = {m.function for m in mutants}
    asked = tuple(q for q in lab.questions if q.id in solution.inputs and set(q.functions) & needed)
    (base,) = run_tasks(solution, [Task(0, asked)], jobs=1)
    tasks = []
    for mutant in mutants:
        cell = solution.defined_in[mutant.function]
        source = solution.cells[cell].replace(mutant.original, mutant.source, 1)
        questions = tuple(q for q in asked if mutant.function in q.functions)
        tasks.append(Task(mutant.number, questions, mutant.function, cell, source))
    by_key = {m.number: m for m in mutants}
    found: dict[int, Graded] = {}
    for outcome in run_tasks(solution, tasks, jobs):
        result = graded(by_key[outcome.task.key], outcome, base.questions, lab)
        found[outcome.task.key] = result
        if on_graded is not None:
            on_graded(result)
    return base.questions, [found[m.number] for m in mutants]
