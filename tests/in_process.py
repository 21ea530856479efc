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

The defining and the probing are the grader's own (grader/execution/in_process.py, which
`python -m grader mutants` grades the solution's mutants with); this module adds what the tests
need around them: this process's torch thread count given back, a hang guard, and the results'
shape that corpus.lost and corpus.scores read.
"""

from __future__ import annotations

import contextlib
import signal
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
from grader.execution import in_process
from grader.execution.in_process import NeedsKernel
from grader.model.results import QuestionResult
from grader.model.runs import ProbeRun
from grader.pipeline import DEFAULT_SEED
from grader.reference import load_reference

__all__ = ["NeedsKernel", "InProcessResults", "define", "grade_in_process"]

# A probe that runs this long in-process is a hang the kernel would have stopped: the mutation
# belongs in a real kernel (this is a guard against a test that never ends, not a limit graded).
HANG_GUARD_SECONDS = 600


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


@contextlib.contextmanager
def _as_in_the_kernel() -> Iterator[None]:
    """LAB_GRADING=1 (the grader sets it in the kernel) and torch on one thread (the notebook sets
    it in its imports cell), for the definitions and the probes only: this test process's own
    thread count is given back."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        with in_process.grading_mode():
            yield
    finally:
        torch.set_num_threads(threads)


def define(nb: nbformat.NotebookNode, tag: str = "notebook") -> dict[str, Any]:
    """A fresh namespace holding what the lab's graded functions need of the notebook."""
    return in_process.define(nb, LAB.graded_functions, tag)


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
        try:
            with _as_in_the_kernel(), _hang_guard(HANG_GUARD_SECONDS):
                return in_process.probe(namespace, question_id, probe, inputs, Path(folder))
        except KeyboardInterrupt:
            raise NeedsKernel(f"{question_id}'s probe ran {HANG_GUARD_SECONDS} s here") from None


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
