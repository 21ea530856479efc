"""Run a submission in a fresh, sandboxed kernel with nbclient, then the grader's probes in it:
the grading's restarts, from `run_submission`.

Every code cell runs, whatever the earlier ones did; errors are recorded, never raised. A cell that
runs past its timeout is interrupted. A crash costs only what it breaks:

- a cell that kills the kernel (or leaves it unable to answer, or takes the grading over its memory
  limit) is skipped: a fresh kernel, sandboxed the same way, runs the notebook again from the top
  without it (at most `max_restarts` times, within the budget), and the report names the skipped
  cells;
- the cells share the budget; each question's probes have their own time on top of it, so a
  notebook that used up its budget is still probed on whatever it defined;
- a probe that kills the kernel costs only its question: the next one is probed in a fresh kernel
  that has run the notebook again, on a budget of its own (all such reruns share one budget as
  large as the cells'), so a hang in a probe never costs the questions after it;
- a call of a student's function that outlives its timeout (it stopped the kernel's timer, or
  ignores its signals, or sleeps in C code) is stopped from outside by the `watchdog`, which kills
  the kernel KILL_DELAY seconds after the call's deadline;
- a hang costs one deadline: once a graded function has hung (a cell ran over its time inside it,
  or the watchdog stopped a call of it), no later cell that calls it and no later probe waits on
  it again (`hangs`); the cells are passed over, their definitions still run, and the function's
  tests say it was not called;
- what the grading keeps of the kernel's output is bounded as it arrives (`bounded`).

The core, `run_in`, takes the way it starts a kernel (`Kernel`, or a test's fake) and its clock.

Everything a grading starts is inside one resource boundary (`resources`: a cgroup with memory,
process and CPU limits, or rlimits where none can be had), whose counters the report keeps; what
the kernel may see of the disk is the grading's `scratch` folder.
"""

from __future__ import annotations

import contextlib
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Protocol

import nbformat
from nbclient.exceptions import DeadKernelError

from grader.execution import hangs
from grader.execution.bounded import OutputBound
from grader.execution.config import ExecutionConfig
from grader.execution.hangs import Hang
from grader.execution.kernel import MIN_CELL_TIME, Kernel
from grader.execution.messages import over_memory_text, status_message
from grader.execution.resources import Boundary, Events, bounded
from grader.execution.scratch import PROBE_PACKAGE, Scratch, scratch_folder
from grader.execution.watchdog import Stopped, Watchdog
from grader.kernel_side import artefact_io
from grader.model.results import ExecutionError, ExecutionResult, SkippedCell, Usage
from grader.model.runs import ProbeRequest, ProbeRun, ProbeStatus

CRASHED = "crashed the kernel"
HUNG = "ran over its time and the kernel stopped answering"
# ENOSPC's and EFBIG's messages: the sandbox's folders are full, or a file reached RLIMIT_FSIZE
NO_SPACE = ("No space left on device", "File too large")


def _error_of(cell: nbformat.NotebookNode, index: int) -> ExecutionError | None:
    for output in cell.get("outputs", []):
        if output.get("output_type") == "error":
            message = str(output.get("evalue", ""))
            return ExecutionError(index + 1, str(output.get("ename", "Error")), message[:300])
    return None


# ---- a grading: the notebook, then the probes ----------------------------------------------------


@dataclass
class _Grading:
    nb: nbformat.NotebookNode
    scratch: Scratch
    config: ExecutionConfig
    deadline: float  # for the notebook's cells
    boundary: Boundary
    submission: tuple[Path, str]  # the submission's folder and the notebook's name
    start_kernel: StartKernel = Kernel  # how a kernel is started (a test's fake, say)
    clock: Callable[[], float] = time.monotonic
    kernel: Kernel | None = None
    kernels_started: int = 0
    restarts: int = 0
    skipped: dict[int, str] = field(default_factory=dict)  # cell index -> why
    errors: list[ExecutionError] = field(default_factory=list)
    timed_out: bool = False
    died: bool = False  # some kernel died (a cell or a probe killed it)
    probe_deaths: list[str] = field(default_factory=list)  # questions whose probe killed a kernel
    stopped_calls: dict[str, Stopped] = field(default_factory=dict)  # question -> the call
    unread: dict[str, str] = field(default_factory=dict)  # question -> why its results were lost
    notes: dict[str, list[int]] = field(default_factory=dict)  # a limit reached -> its cells
    not_done: dict[int, str] = field(default_factory=dict)  # cell (from 1) -> its optional stub
    rerun_left: float = 0.0  # seconds left for the reruns after a probe's kernel died
    bound: OutputBound = field(default_factory=OutputBound)  # the outputs kept, and dropped
    hung: dict[str, Hang] = field(default_factory=dict)  # graded function -> where it hung
    passed_over: dict[int, str] = field(default_factory=dict)  # cell index -> why, after a hang
    stubbed: tuple[int, frozenset[str]] = (0, frozenset())  # the kernel's number, its stubs
    on_start: Callable[[], None] | None = None  # told once, when the first kernel has started

    def __post_init__(self) -> None:
        self.own_cells = len(self.nb.cells)  # the grader's cells are appended after these
        self.rerun_left = self.config.budget
        self._names: list[hangs.CellNames] | None = None

    @property
    def names(self) -> list[hangs.CellNames]:
        """Each cell's names (`hangs.cell_names`), read once a cell has hung: until then the
        grading has no use for them."""
        if self._names is None:
            self._names = [
                hangs.cell_names(c.source) if c.cell_type == "code" else hangs.cell_names("")
                for c in self.nb.cells[: self.own_cells]
            ]
        return self._names

    def _new_kernel(self) -> Kernel:
        self.kernels_started += 1
        kernel = self.start_kernel(
            self.nb,
            self.scratch,
            self.config,
            self.kernels_started,
            self.boundary,
            self.submission,
            self.bound,
        )
        try:
            kernel.start()
        except BaseException:
            kernel.close()
            raise
        return kernel

    def close(self) -> None:
        """Stop the current kernel, if any, and forget the grader's cells it ran."""
        if self.kernel is not None:
            self.kernel.close()
            self.kernel = None
        del self.nb.cells[self.own_cells :]  # the probes' cells of that kernel

    def run_notebook(self, record: bool = True) -> None:
        """Run the notebook's cells in a fresh kernel, skipping those that killed one, and start
        again without a cell that kills this one while restarts and the budget allow."""
        while True:
            self.close()
            self.kernel = self._new_kernel()
            if self.on_start is not None and self.kernels_started == 1:
                self.on_start()
            crashed = self._run_cells(self.kernel, record)
            if crashed is None:
                return
            index, why = crashed
            self.skipped[index] = why
            self.died = True
            self.close()
            if self.restarts >= self.config.max_restarts or self._time_left() < MIN_CELL_TIME:
                return
            self.restarts += 1

    def _time_left(self) -> float:
        return self.deadline - self.clock()

    def _noticed(self, before: Events, index: int) -> Events:
        """Note the limits cell `index` ran into since `before`; the events now."""
        after = self.boundary.events()
        if after.oom_kills > before.oom_kills:
            self.notes.setdefault("memory", []).append(index + 1)
        if after.processes_refused > before.processes_refused:
            self.notes.setdefault("processes", []).append(index + 1)
        return after

    def _run_cells(self, kernel: Kernel, record: bool) -> tuple[int, str] | None:
        """Every code cell not skipped; the cell that killed the kernel, if one did."""
        errors: list[ExecutionError] = []
        events = self.boundary.events()
        for index, cell in enumerate(self.nb.cells[: self.own_cells]):
            if cell.cell_type != "code" or index in self.skipped:
                continue
            if self._waits_on_a_hang(index):
                self._define_only(kernel, cell, index)
                continue
            remaining = self._time_left()
            if remaining < MIN_CELL_TIME:
                self.timed_out = True
                break
            timeout = min(self.config.cell_timeout, remaining)
            try:
                ran_over = kernel.execute(cell, index, timeout)
            except DeadKernelError:
                oom = self.boundary.events().oom_kills > events.oom_kills
                self._noticed(events, index)
                return index, over_memory_text(self.config) if oom else CRASHED
            events = self._noticed(events, index)
            if ran_over:
                self.timed_out = True
                errors.append(ExecutionError(index + 1, "Timeout", f"ran over {int(timeout)} s"))
                responsive = kernel.responsive()
                self._note_hang(kernel, index, timeout, responsive)
                if not responsive:
                    return index, HUNG
            elif (error := _error_of(cell, index)) is not None:
                if (
                    error.kind == "NotImplementedError"
                    and error.message in self.config.optional_stubs
                ):
                    if record:
                        self.not_done[index + 1] = error.message
                    cell.outputs = []
                    continue
                errors.append(error)
                if any(words in error.message for words in NO_SPACE):
                    self.notes.setdefault("disk", []).append(index + 1)
                if error.kind == "BlockingIOError":  # EAGAIN from fork: RLIMIT_NPROC, or pids
                    self.notes.setdefault("processes", []).append(index + 1)
            cell.outputs = []  # judged already; a flood of output is not kept
        if record:
            self.errors = errors
        return None

    def _note_hang(self, kernel: Kernel, index: int, timeout: float, responsive: bool) -> None:
        """Cell `index` ran over its time: the graded function it hung in, if any, is waited on no
        more (from the frames of its interrupt's traceback; when the kernel never answered the
        interrupt, from the cell's source)."""
        graded = self.config.graded_functions
        frames = kernel.last_frames() if responsive else []
        if frames:
            function = hangs.innermost(frames, graded)
        else:
            function = hangs.hung_in_source(self.names[index], self.names, graded)
        if function is not None and function not in self.hung:
            self.hung[function] = Hang(function, index + 1, timeout)

    def _waits_on_a_hang(self, index: int) -> bool:
        """Whether cell `index` would wait on a function that hung in an earlier cell (it is then
        passed over, and the report says why); the cell that hung is not run again either."""
        for hang in self.hung.values():
            if hang.cell is None:  # it hung in a probe: the notebook's own cells ran it fine
                continue
            if index + 1 == hang.cell:
                return True
            if index + 1 > hang.cell and hangs.calls(self.names[index], hang.function, self.names):
                self.passed_over[index] = hangs.PASSED_OVER.format(
                    function=hang.function, cell=hang.cell
                )
                return True
        return False

    def _define_only(self, kernel: Kernel, cell: nbformat.NotebookNode, index: int) -> None:
        """A cell passed over after a hang still defines its functions and classes (a graded
        function defined beside a call of the hung one is still graded)."""
        source = hangs.definitions(cell.source) if index not in self.skipped else None
        if source is not None and self._time_left() >= MIN_CELL_TIME:
            timeout = min(self.config.cell_timeout, self._time_left())
            with contextlib.suppress(DeadKernelError):
                kernel.extra(source, timeout)
        cell.outputs = []

    def _rerun(self) -> None:
        """Run the notebook again for the next question, on the reruns' own budget."""
        started = self.clock()
        self.deadline = started + self.rerun_left
        self.run_notebook(record=False)
        self.rerun_left = max(0.0, self.rerun_left - (self.clock() - started))

    def probe(self, request: ProbeRequest) -> ProbeRun:
        """Run one question's probe, in a fresh kernel if the last one died."""
        question = request.question
        functions = dict(self.config.functions_by_question()).get(question, ())
        hung = {f: self.hung[f] for f in functions if f in self.hung}
        if functions and len(hung) == len(functions):  # nothing of it can run: no wait at all
            return ProbeRun(question, "ok", {"errors": {f: h.error() for f, h in hung.items()}})
        if self.kernel is None and not self.probe_deaths:
            return ProbeRun(question, "kernel_died", {}, "the kernel had died before this check")
        if self.kernel is None:  # a probe killed it: run the notebook again for this question
            self._rerun()
        if self.kernel is None:
            return ProbeRun(question, "kernel_died", {}, "no kernel could run the notebook again")
        self._stub_hung(self.kernel)
        run, stopped = _run_probe(self.kernel, request, self.config.probe_timeout)
        if run.status == "error" and not self.kernel.alive():
            run = ProbeRun(question, "kernel_died", {}, "the kernel died during this check")
        if hung and run.status == "ok":
            errors = {**run.outputs.get("errors", {}), **{f: h.error() for f, h in hung.items()}}
            run = replace(run, outputs={**run.outputs, "errors": errors})
        if stopped is not None:
            self.stopped_calls[question] = stopped
            if stopped.function and stopped.function not in self.hung:
                self.hung[stopped.function] = Hang(
                    stopped.function, None, stopped.timeout, question
                )
        if run.status == "kernel_died" or stopped is not None:
            self.died = True
            self.probe_deaths.append(question)
            self.close()
        elif run.status == "error":
            self.unread[question] = run.message
        return run

    def skipped_cells(self) -> tuple[SkippedCell, ...]:
        """The cells skipped so far (numbered from 1), and why."""
        every = {**self.passed_over, **self.skipped}
        return tuple(SkippedCell(i + 1, why) for i, why in sorted(every.items()))

    def _stub_hung(self, kernel: Kernel) -> None:
        """In `kernel`, each function that hung is replaced by one that fails at once, so that no
        probe waits on it again (through another function that calls it)."""
        names = frozenset(self.hung)
        if not names or self.stubbed == (self.kernels_started, names):
            return
        stubs = "".join(
            f"def {name}(*args, **kwargs):\n    raise RuntimeError('{name} hung earlier')\n"
            for name in sorted(names)
        )
        with contextlib.suppress(DeadKernelError):
            kernel.extra(stubs, timeout=MIN_CELL_TIME * 5)
        self.stubbed = (self.kernels_started, names)


# Told of each probe's run as it ends, with the cells skipped so far (a later probe's rerun of the
# notebook may skip more: the final ExecutionResult's are the ones that count).
ProbeDone = Callable[[ProbeRun, tuple[SkippedCell, ...]], None]


class StartKernel(Protocol):
    """How a grading makes its kernels: `Kernel` (a sandboxed ipykernel), or a test's fake; what it
    returns is then started, and answers as a `Kernel` does (execute, extra, responsive, ...)."""

    def __call__(
        self,
        nb: nbformat.NotebookNode,
        scratch: Scratch,
        config: ExecutionConfig,
        number: int,
        boundary: Boundary,
        submission: tuple[Path, str],
        bound: OutputBound,
    ) -> Kernel: ...


def run_submission(
    nb: nbformat.NotebookNode,
    folder: Path,
    probes: Callable[[], Sequence[ProbeRequest]],
    config: ExecutionConfig,
    notebook_name: str = "submission.ipynb",
    start_kernel: StartKernel = Kernel,
    on_run: ProbeDone | None = None,
    on_start: Callable[[], None] | None = None,
) -> tuple[ExecutionResult, dict[str, ProbeRun]]:
    """Execute every cell of `nb`, then each probe; return what happened as plain values.

    `probes` is called once the notebook has run, so the grader can prepare them meanwhile;
    `on_start`, if given, is told once the first kernel has started, just before the notebook's
    first cell (what would hold up the kernel's start can wait for it); `on_run`, if given, is
    told of each probe's run as it ends (with the cells skipped so far), so the grader can judge
    it while the next probe runs. Raises only when no kernel can be started at all.
    """
    started = time.monotonic()
    with (
        bounded(config.limits, config.scratch_prefix, config.cgroup_parent) as boundary,
        scratch_folder(folder, notebook_name, config) as scratch,
    ):
        return run_in(
            nb,
            scratch,
            boundary,
            (folder, notebook_name),
            probes,
            config,
            start_kernel,
            started,
            on_run=on_run,
            on_start=on_start,
        )


def run_in(
    nb: nbformat.NotebookNode,
    scratch: Scratch,
    boundary: Boundary,
    submission: tuple[Path, str],
    probes: Callable[[], Sequence[ProbeRequest]],
    config: ExecutionConfig,
    start_kernel: StartKernel = Kernel,
    started: float | None = None,
    clock: Callable[[], float] = time.monotonic,
    on_run: ProbeDone | None = None,
    on_start: Callable[[], None] | None = None,
) -> tuple[ExecutionResult, dict[str, ProbeRun]]:
    """The grading's core, within a boundary and a scratch folder already made: the notebook's
    runs and the probes, with kernels from `start_kernel`, timed by `clock`."""
    started = clock() if started is None else started
    runs: dict[str, ProbeRun] = {}
    grading = _Grading(
        nb,
        scratch,
        config,
        started + config.budget,
        boundary,
        submission,
        start_kernel,
        clock,
        on_start=on_start,
    )
    try:
        grading.run_notebook()
        for request in probes():
            runs[request.question] = grading.probe(request)
            if on_run is not None:
                on_run(runs[request.question], grading.skipped_cells())
    finally:
        grading.close()
        usage = boundary.usage() if boundary.groups else Usage()
    if grading.died:
        status = "kernel_died"
    else:
        status = "timeout" if grading.timed_out else "cell_errors" if grading.errors else "ok"
    skipped = grading.skipped_cells()
    disk_held_by = "tmpfs" if config.isolation == "bwrap" else "rlimit"
    held = replace(boundary.held, disk_held_by=disk_held_by if config.limits.disk else None)
    result = ExecutionResult(
        status,
        clock() - started,
        tuple(grading.errors),
        status_message(status, grading, config),
        isolation=config.isolation,
        skipped_cells=skipped,
        limits=held,
        resources=usage,
        optional_not_done=tuple(sorted(grading.not_done)),
    )
    return result, runs


def _run_probe(
    kernel: Kernel, request: ProbeRequest, timeout: float
) -> tuple[ProbeRun, Stopped | None]:
    """Run one probe (watched: a call that outlives its deadline gets the kernel killed); what
    came of it, and the call the watchdog stopped, if it did."""
    stem = kernel.scratch.probes / request.question.lower()
    inputs_path, out = artefact_io.probe_files(kernel.host(stem))
    question = request.question
    try:
        artefact_io.write(inputs_path, request.files or artefact_io.encode(request.inputs))
        if kernel.become is not None:
            for written in inputs_path.parent.glob(inputs_path.name + ".*"):
                os.lchown(written, *kernel.become)
    except OSError as error:  # the probes' folder filled by the submission, or the kernel gone
        return ProbeRun(question, "error", {}, f"its inputs could not be written ({error})"), None
    try:
        return _probe_and_read(kernel, request, stem, out, timeout)
    finally:  # room for the next probe's files
        for written in [*inputs_path.parent.glob(f"{stem.name}-*")]:
            with contextlib.suppress(OSError):
                written.unlink()


def _probe_and_read(
    kernel: Kernel, request: ProbeRequest, stem: Path, out: Path, timeout: float
) -> tuple[ProbeRun, Stopped | None]:
    deadline = str(kernel.scratch.probes / "deadline")
    call = (
        f'__import__("{PROBE_PACKAGE}").run(globals(), {request.probe!r}, {str(stem)!r}, '
        f"{deadline!r})"
    )
    question = request.question
    with Watchdog(kernel) as watchdog:
        try:
            cell, ran_over = kernel.extra(call, timeout)
        except DeadKernelError:
            cell, ran_over = None, False
    stopped = watchdog.stopped
    if stopped is not None:
        message = (
            f"a call of {stopped.function or 'it'} ran past its {stopped.timeout:g} s and "
            "could not be interrupted: the grader stopped the kernel"
        )
        return ProbeRun(question, "timeout", {}, message, stopped.function), stopped
    if cell is None:
        return ProbeRun(question, "kernel_died", {}, "the kernel died during this check"), None
    if ran_over:
        message = f"stopped after {int(timeout)} s"
        status: ProbeStatus = "timeout" if kernel.responsive() else "kernel_died"
        return ProbeRun(question, status, {}, message), None
    try:
        outputs = artefact_io.load(out)
    except ValueError as error:
        kernel_error = _error_of(cell, -1)
        why = f"{kernel_error.kind}: {kernel_error.message}" if kernel_error else str(error)
        return ProbeRun(question, "error", {}, why), None
    return ProbeRun(question, "ok", outputs), None
