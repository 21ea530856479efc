"""Grade a corpus notebook's functions in this process: the grader's probes and checks, no kernel.

A corpus notebook (tests/corpus.py) is the solution with some functions swapped. Where a mistake
lives in a function's body, the kernel adds nothing to its grading but six CPU seconds: the probes
call the functions, the checks judge what they observed. `grade_in_process` does the same here:

- it defines what the graded functions need as the notebook does: the top-level statements that
  bind the names they use (imports, definitions, assignments such as `ENV_ID = ...` or
  `env = make_env()`), and those statements' own needs, in the notebook's order, each compiled
  with its cell's line numbers and its cell's source in `linecache` (as IPython keeps a cell), so
  that tracebacks' excerpts and `inspect.getsource` read as in a kernel;
- it makes the pipeline's inputs (`checks.grading.prepare`, with the pipeline's own seed);
- it runs each question's probe with `grader.kernel_side.run` through the artefact files, as the
  kernel does, with `LAB_GRADING=1` and torch on one thread (the notebook's own setting);
- it judges with `checks.grading.judge`, as the grader does after a kernel's run.

The result has the questions only: no execution. What the kernel decides (cells that fail, crash
or hang, the sandbox, the probe's time) has no answer here, so a test of it cannot run here by
mistake; a notebook whose functions need anything a kernel would have decided (a cell that does
not parse, a name bound only in a loop, a definition that raises) raises `NeedsKernel`.
`tests/test_in_process.py` grades notebooks both ways and compares every test's score, status
and feedback.
"""

from __future__ import annotations

import ast
import builtins
import contextlib
import linecache
import os
import signal
import symtable
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import nbformat
import torch
from lab3 import LAB

from grader import kernel_side
from grader.checks import grading
from grader.kernel_side import artefact_io
from grader.model.results import QuestionResult
from grader.model.runs import ProbeRun
from grader.pipeline import DEFAULT_SEED
from grader.reference import load_reference

# A probe that runs this long in-process is a hang the kernel would have stopped: the mutation
# belongs in a real kernel (this is a guard against a test that never ends, not a limit graded).
HANG_GUARD_SECONDS = 600


class NeedsKernel(Exception):
    """The notebook's functions cannot be defined here as a kernel would define them."""


@dataclass(frozen=True)
class InProcessResults:
    """The per-question results of an in-process grading (what `corpus.lost` and `corpus.scores`
    read); deliberately without `execution`: no notebook ran."""

    submission: str
    questions: tuple[QuestionResult, ...]

    @property
    def score(self) -> float:
        return round(sum(q.score for q in self.questions), 6)

    @property
    def max_score(self) -> float:
        return round(sum(q.max_score for q in self.questions), 6)

    def question(self, qid: str) -> QuestionResult:
        for q in self.questions:
            if q.id == qid:
                return q
        raise KeyError(qid)


# ---- the notebook's definitions -----------------------------------------------------------------


@dataclass(frozen=True)
class _Statement:
    cell: int  # the cell's number, counted from 1 as in the reports
    node: ast.stmt
    filename: str


def _cell_source(source: str) -> str:
    # As grader.reference.solution.code_of: IPython magics and shell lines are dropped.
    return "\n".join(
        "" if line.lstrip().startswith(("%", "!")) else line for line in source.splitlines()
    )


def _statements(nb: nbformat.NotebookNode, tag: str) -> list[_Statement]:
    out = []
    for index, cell in enumerate(nb.cells):
        if cell.cell_type != "code":
            continue
        source = _cell_source(cell.source)
        try:
            tree = ast.parse(source)
        except SyntaxError as error:
            raise NeedsKernel(f"cell {index + 1} does not parse: {error}") from None
        filename = f"<{tag} cell {index + 1}>"
        lines = (source + "\n").splitlines(keepends=True)
        linecache.cache[filename] = (sum(map(len, lines)), None, lines, filename)
        out.extend(_Statement(index + 1, node, filename) for node in tree.body)
    return out


def _table(node: ast.stmt) -> symtable.SymbolTable:
    return symtable.symtable(ast.unparse(node), "<statement>", "exec")


def _bound(node: ast.stmt) -> set[str]:
    """The module-level names a statement binds (assigned, imported or defined)."""
    return {
        s.get_name()
        for s in _table(node).get_symbols()
        if s.is_assigned() or s.is_imported() or s.is_namespace()
    }


def _globals_used(table: symtable.SymbolTable) -> set[str]:
    top = table.get_type() == "module"
    names = {
        s.get_name() for s in table.get_symbols() if s.is_referenced() and (top or s.is_global())
    }
    for child in table.get_children():
        names |= _globals_used(child)
    return names


def _used(node: ast.stmt) -> set[str]:
    """The module-level names a statement reads, also from inside its functions and classes."""
    return _globals_used(_table(node))


SIMPLE = (
    ast.Import,
    ast.ImportFrom,
    ast.FunctionDef,
    ast.AsyncFunctionDef,
    ast.ClassDef,
    ast.Assign,
    ast.AnnAssign,
    ast.AugAssign,
)


def _needed(statements: list[_Statement], roots: tuple[str, ...]) -> list[_Statement]:
    """The statements that bind `roots` and whatever those statements use, in notebook order."""
    bound = [_bound(statement.node) for statement in statements]
    wanted, chosen, frontier = set(roots), set(), list(roots)
    while frontier:
        name = frontier.pop()
        for i, statement in enumerate(statements):
            if i in chosen or name not in bound[i]:
                continue
            if not isinstance(statement.node, SIMPLE):
                kind = type(statement.node).__name__
                raise NeedsKernel(f"{name} is bound by a {kind} statement in cell {statement.cell}")
            chosen.add(i)
            new = _used(statement.node) - wanted - set(dir(builtins))
            wanted |= new
            frontier.extend(new)
    return [statements[i] for i in sorted(chosen)]


@contextlib.contextmanager
def _as_in_the_kernel() -> Iterator[None]:
    """LAB_GRADING=1 (the grader sets it in the kernel) and torch on one thread (the notebook sets
    it in its imports cell), for the definitions and the probes only."""
    grading, threads = os.environ.get("LAB_GRADING"), torch.get_num_threads()
    os.environ["LAB_GRADING"] = "1"
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(threads)
        if grading is None:
            os.environ.pop("LAB_GRADING", None)
        else:
            os.environ["LAB_GRADING"] = grading


def define(nb: nbformat.NotebookNode, tag: str = "notebook") -> dict[str, Any]:
    """A fresh namespace holding what the lab's graded functions need of the notebook."""
    namespace: dict[str, Any] = {"__name__": "__main__", "__builtins__": builtins}
    for statement in _needed(_statements(nb, tag), LAB.graded_functions):
        module = ast.Module(body=[statement.node], type_ignores=[])
        try:
            exec(compile(module, statement.filename, "exec"), namespace)
        except Exception as error:
            raise NeedsKernel(
                f"cell {statement.cell} raised {type(error).__name__}: {error}"
            ) from None
    return namespace


# ---- probing and judging ------------------------------------------------------------------------


@contextlib.contextmanager
def _hang_guard(seconds: float) -> Iterator[None]:
    """An outer timer the probes' own per-call timers nest in (calls.run_timed puts it back)."""

    def stop(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt  # what the kernel's interrupt raises; run_timed lets it through

    previous = signal.signal(signal.SIGALRM, stop)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


def _probe(namespace: dict[str, Any], question_id: str, probe: str, inputs: dict) -> ProbeRun:
    with tempfile.TemporaryDirectory(prefix="lab3-in-process-") as folder:
        stem = Path(folder) / question_id.lower()
        inputs_path, outputs_path = artefact_io.probe_files(stem)
        artefact_io.save(inputs_path, inputs)
        try:
            with _as_in_the_kernel(), _hang_guard(HANG_GUARD_SECONDS):
                kernel_side.run(namespace, probe, str(stem))
        except KeyboardInterrupt:
            raise NeedsKernel(f"{question_id}'s probe ran {HANG_GUARD_SECONDS} s here") from None
        except Exception as error:  # noqa: BLE001 - the cell's error, as execution/run.py reports it
            return ProbeRun(question_id, "error", {}, f"{type(error).__name__}: {str(error)[:300]}")
        try:
            return ProbeRun(question_id, "ok", artefact_io.load(outputs_path))
        except ValueError as error:
            return ProbeRun(question_id, "error", {}, str(error))


def grade_in_process(
    path: Path, seed: int = DEFAULT_SEED, only: str | None = None
) -> InProcessResults:
    """Grade the notebook at `path` as grader.pipeline does, its functions defined here: every
    question, or `only` the one a test judges (the inputs are still made for all, from one
    generator, so that its own are the pipeline's; the probes before it in the kernel leave it
    nothing to see, as each seeds the generators it draws from)."""
    nb = nbformat.read(path, as_version=4)
    kernel_side.mount_probes(LAB.probes_path)
    with _as_in_the_kernel():
        namespace = define(nb, tag=path.name)
    inputs = grading.prepare(LAB, seed, load_reference(LAB), only=only)
    cells = [c.source for c in nb.cells if c.cell_type == "code"]
    questions = []
    for request in grading.requests(LAB, inputs):
        run = _probe(namespace, request.question, request.probe, request.inputs)
        question = LAB.question(request.question)
        questions.append(grading.judge(question, inputs[request.question], run, cells))
    return InProcessResults(path.name, tuple(questions))
