"""Run a submission in a fresh, sandboxed kernel with nbclient, then the grader's probes in it.

Every code cell runs, whatever the earlier ones did; errors are recorded, never raised. A cell that
runs past its timeout is interrupted. A crash costs only what it breaks:

- a cell that kills the kernel (or leaves it unable to answer) is skipped: a fresh kernel, sandboxed
  the same way, runs the notebook again from the top without it (at most `max_restarts` times,
  within the budget), and the report names the skipped cells;
- the cells share the budget; each question's probes have their own time on top of it, so a
  notebook that used up its budget is still probed on whatever it defined;
- a probe that kills the kernel costs only its question: the next one is probed in a fresh kernel
  that has run the notebook again.

The submission runs in a scratch copy of its folder, so its own files are never touched. The
kernel imports only a copy of `grader.kernel_side`, with the lab's probes as its `probes`, put in
the scratch folder as a package of its own, and talks to the grader over IPC sockets there (no
network needed, none given).

Timeouts go through nbclient's own `interrupt_on_timeout`: it interrupts the kernel and finishes the
cell with a made-up error reply, so that cell's output is still collected. (Letting nbclient raise
CellTimeoutError instead leaves that cell's output reader running, and it swallows the output of
the cells after it.)
"""

from __future__ import annotations

import contextlib
import math
import os
import shutil
import subprocess
import tempfile
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import nbformat
from nbclient import NotebookClient
from nbclient.exceptions import DeadKernelError
from traitlets.config import Config

from grader import kernel_side
from grader.execution import limits
from grader.execution.sandbox import (
    KERNEL_SETTINGS,
    MARKER_VARIABLE,
    Isolation,
    SandboxedKernelManager,
    bwrap_arguments,
    default_hidden,
    hand_over,
    kernel_environment,
    kill_leftovers,
    memory_limiter,
    new_marker,
    user_ids,
)
from grader.kernel_side import artefact_io
from grader.model.results import ExecutionError, ExecutionResult, SkippedCell
from grader.model.runs import ProbeRequest, ProbeRun, ProbeStatus

PROBE_PACKAGE = (
    "grader_kernel_side"  # the name the kernel imports its copy of grader.kernel_side by
)
WARM_UP = f'__import__("{PROBE_PACKAGE}").warm_up()'
MAX_SCRATCH_COPY_BYTES = 200 * 2**20  # larger submission folders are copied without their data
KERNEL_NAME = "python3"  # the kernel spec every grading's kernel is started from
TIMEOUT_ERROR = "GraderTimeout"  # the error nbclient reports for a cell it interrupted
# Seconds an interrupted kernel has to answer again, counted from the interrupt, before it counts
# as dead: room for a busy machine, where a live kernel counted dead would be restarted and its
# cell skipped. (A live kernel answers within milliseconds; the wait is a hung kernel's cost.)
RESPONSE_TIMEOUT = 10
KERNEL_START_ATTEMPTS = 3  # a kernel that dies while starting is started again
MIN_CELL_TIME = 1.0  # seconds: with less budget left, no further cell is started
CRASHED = "crashed the kernel"
HUNG = "ran over its time and the kernel stopped answering"


@dataclass(frozen=True)
class ExecutionConfig:
    grading_mode: bool = True  # sets LAB_GRADING=1 in the kernel: no videos, short training
    cell_timeout: float = limits.CELL_TIMEOUT  # seconds for one cell of the submission
    probe_timeout: float = limits.PROBE_TIMEOUT  # seconds for the probes of one question
    budget: float = limits.BUDGET  # seconds for the notebook's cells, all runs of it together
    memory_limit: int | None = limits.MEMORY_LIMIT  # bytes of address space (None: no limit)
    isolation: Isolation = "none"  # as chosen by sandbox.resolve_isolation
    run_as: str | None = None  # run the kernel as this user (the grader must be root)
    hidden: tuple[Path, ...] = ()  # more folders no kernel may see (the solution's, a batch's)
    max_restarts: int = 3  # fresh kernels after cells that kill one
    probes: Path | None = None  # the lab's probes folder, copied into the kernel-side package
    scratch_prefix: str = "grading-"  # the scratch folder's name starts so (the lab's name)
    zygote: str | None = None  # a zygote's socket: bwrap kernels are forked from it (zygote.py)


def _error_of(cell: nbformat.NotebookNode, index: int) -> ExecutionError | None:
    for output in cell.get("outputs", []):
        if output.get("output_type") == "error":
            message = str(output.get("evalue", ""))
            return ExecutionError(index + 1, str(output.get("ename", "Error")), message[:300])
    return None


# ---- the scratch folder --------------------------------------------------------------------------


@dataclass(frozen=True)
class Scratch:
    """One grading's private folder: everything a kernel of this grading may see of the disk."""

    root: Path

    @property
    def work(self) -> Path:  # the copy of the submission's folder: the kernel's working directory
        return self.root / "work"

    @property
    def package(self) -> Path:  # the kernel-side package, read-only for the kernel
        return self.root / "pkg"

    @property
    def probes(self) -> Path:  # the probes' input and output files
        return self.root / "probes"

    @property
    def ipc(self) -> Path:  # connection files and the kernel's sockets
        return self.root / "ipc"


def _copy_submission(folder: Path, notebook_name: str, into: Path) -> None:
    # The submission may read files beside it; copy them, skipping very large folders' contents.
    size = sum(p.stat().st_size for p in folder.rglob("*") if p.is_file() and not p.is_symlink())
    if size <= MAX_SCRATCH_COPY_BYTES:
        shutil.copytree(folder, into, symlinks=True, dirs_exist_ok=True)
    for stale in into.glob("*.ipynb"):
        if stale.name != notebook_name:
            stale.unlink(missing_ok=True)


@contextlib.contextmanager
def _scratch(folder: Path, notebook_name: str, config: ExecutionConfig) -> Iterator[Scratch]:
    with tempfile.TemporaryDirectory(prefix=config.scratch_prefix) as name:
        scratch = Scratch(Path(name).resolve())
        for sub in ("work", "tmp", "home", "probes", "ipc"):
            (scratch.root / sub).mkdir()
        _copy_submission(folder, notebook_name, scratch.work)
        shutil.copytree(
            Path(kernel_side.__file__).parent,
            scratch.package / PROBE_PACKAGE,
            ignore=shutil.ignore_patterns("__pycache__"),
        )
        if config.probes is not None:
            shutil.copytree(
                config.probes,
                scratch.package / PROBE_PACKAGE / "probes",
                ignore=shutil.ignore_patterns("__pycache__"),
                dirs_exist_ok=True,
            )
        if config.run_as:
            hand_over(scratch.root, *user_ids(config.run_as))
        yield scratch


# ---- one kernel ----------------------------------------------------------------------------------


class _Kernel:
    """One sandboxed kernel and the nbclient client that talks to it."""

    def __init__(
        self, nb: nbformat.NotebookNode, scratch: Scratch, config: ExecutionConfig, number: int
    ) -> None:
        self.config = config
        self.marker = new_marker()
        settings = {
            "HOME": str(scratch.root / "home"),
            "TMPDIR": str(scratch.root / "tmp"),
            "PYTHONPATH": str(scratch.package),
            **KERNEL_SETTINGS,
            MARKER_VARIABLE: self.marker,
            **({"LAB_GRADING": "1"} if config.grading_mode else {}),
        }
        base = {k: v for k, v in os.environ.items() if k not in ("LAB_GRADING", "PYTHONPATH")}
        env = kernel_environment(base, settings, config.isolation)
        # The kernel process's own stdout/stderr carry only ipykernel's start-up chatter (the
        # student's output travels over the kernel protocol), so they stay out of the TA's terminal.
        self.launch: dict[str, Any] = {
            "env": env,
            "stdout": subprocess.DEVNULL,
            "stderr": subprocess.DEVNULL,
        }
        limiter = memory_limiter(config.memory_limit)
        if limiter is not None:
            self.launch["preexec_fn"] = limiter
        manager = Config()
        settings_of = manager.SandboxedKernelManager
        settings_of.transport = "ipc"
        settings_of.ip = str(scratch.ipc / f"kernel{number}")
        settings_of.connection_file = str(scratch.ipc / f"kernel{number}.json")
        if config.run_as:
            uid, gid = user_ids(config.run_as)
            self.launch.update(user=uid, group=gid, extra_groups=[])
            settings_of.kernel_uid, settings_of.kernel_gid = uid, gid
        if config.isolation == "bwrap":
            hidden = [*default_hidden(), *config.hidden]
            settings_of.sandbox_argv = bwrap_arguments(
                scratch.root, scratch.work, [scratch.package], hidden, env
            )
            settings_of.interrupt_by_message = True
            if config.zygote and not config.run_as:
                settings_of.zygote = config.zygote
                settings_of.kernel_env = env
                settings_of.kernel_cwd = str(scratch.work)
                settings_of.memory_limit = config.memory_limit or 0
        self.client = NotebookClient(
            nb,
            kernel_name=KERNEL_NAME,
            kernel_manager_class=SandboxedKernelManager,
            config=manager,
            allow_errors=True,
            interrupt_on_timeout=True,
            error_on_timeout={
                "ename": TIMEOUT_ERROR,
                "evalue": "interrupted: it ran over its time",
            },
            timeout=int(config.cell_timeout),
            startup_timeout=60,
            shutdown_kernel="immediate",
            resources={"metadata": {"path": str(scratch.work)}},
        )
        self._stack = contextlib.ExitStack()
        self.interrupted_at: float | None = None  # when nbclient last interrupted a cell

    def start(self) -> None:
        """Start the kernel, again when it dies before it first answers, and prepare it."""
        for attempt in range(1, KERNEL_START_ATTEMPTS + 1):
            try:
                self._stack.enter_context(self.client.setup_kernel(**self.launch))
                break
            except RuntimeError as error:  # "Kernel died before replying to kernel_info"
                if "died" not in str(error) or attempt == KERNEL_START_ATTEMPTS:
                    raise
        self.extra(WARM_UP, timeout=self.config.cell_timeout)

    def close(self) -> None:
        try:
            self._stack.close()
        except Exception:  # noqa: BLE001 - a kernel that is already gone is closed enough
            pass
        finally:
            if self.config.isolation != "bwrap":  # there the PID namespace has ended them all
                kill_leftovers(self.marker)

    def execute(self, cell: nbformat.NotebookNode, index: int, timeout: float, **kw: Any) -> bool:
        """Execute one cell; True when it ran over `timeout` (nbclient has then interrupted it).
        DeadKernelError when the kernel dies meanwhile."""
        self.client.timeout = max(1, int(timeout))
        replies: list[dict[str, Any]] = []
        self.client.on_cell_executed = lambda **hook: replies.append(hook["execute_reply"])
        started = time.monotonic()
        self.client.execute_cell(cell, index, **kw)
        ran_over = any(r.get("content", {}).get("ename") == TIMEOUT_ERROR for r in replies)
        if ran_over:  # nbclient interrupted the kernel then (and waited for its output since)
            self.interrupted_at = started + self.client.timeout
        return ran_over

    def extra(self, source: str, timeout: float) -> tuple[nbformat.NotebookNode, bool]:
        """Run grader code in the kernel as a cell appended to the (in-memory) notebook; the cell,
        and whether it ran over its timeout."""
        cell = nbformat.v4.new_code_cell(source)
        self.client.nb.cells.append(cell)  # nbclient writes each executed cell back by its index
        ran_over = self.execute(cell, len(self.client.nb.cells) - 1, timeout, store_history=False)
        return cell, ran_over

    def responsive(self) -> bool:
        """After an interrupt: True when the kernel answers again within RESPONSE_TIMEOUT of it.
        The time nbclient already waited for the interrupted cell's output counts, and a kernel
        that does not answer is not interrupted again (a second interrupt, and nbclient's wait
        after it, would only prolong a hung kernel's cost)."""
        since = 0.0 if self.interrupted_at is None else time.monotonic() - self.interrupted_at
        left = RESPONSE_TIMEOUT - since
        self.client.interrupt_on_timeout = False  # running over now raises CellTimeoutError
        try:
            return not self.extra("pass", timeout=max(math.ceil(left), MIN_CELL_TIME))[1]
        except Exception:  # noqa: BLE001 - a kernel that cannot answer is treated as dead
            return False
        finally:
            self.client.interrupt_on_timeout = True


# ---- a grading: the notebook, then the probes ----------------------------------------------------


@dataclass
class _Grading:
    nb: nbformat.NotebookNode
    scratch: Scratch
    config: ExecutionConfig
    deadline: float  # for the notebook's cells
    kernel: _Kernel | None = None
    kernels_started: int = 0
    restarts: int = 0
    skipped: dict[int, str] = field(default_factory=dict)  # cell index -> why
    errors: list[ExecutionError] = field(default_factory=list)
    timed_out: bool = False
    died: bool = False  # some kernel died (a cell or a probe killed it)
    probe_deaths: list[str] = field(default_factory=list)  # questions whose probe killed a kernel

    def __post_init__(self) -> None:
        self.own_cells = len(self.nb.cells)  # the grader's cells are appended after these

    def _new_kernel(self) -> _Kernel:
        self.kernels_started += 1
        kernel = _Kernel(self.nb, self.scratch, self.config, self.kernels_started)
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
        return self.deadline - time.monotonic()

    def _run_cells(self, kernel: _Kernel, record: bool) -> tuple[int, str] | None:
        """Every code cell not skipped; the cell that killed the kernel, if one did."""
        errors: list[ExecutionError] = []
        for index, cell in enumerate(self.nb.cells[: self.own_cells]):
            if cell.cell_type != "code" or index in self.skipped:
                continue
            remaining = self._time_left()
            if remaining < MIN_CELL_TIME:
                self.timed_out = True
                break
            timeout = min(self.config.cell_timeout, remaining)
            try:
                ran_over = kernel.execute(cell, index, timeout)
            except DeadKernelError:
                return index, CRASHED
            if ran_over:
                self.timed_out = True
                errors.append(ExecutionError(index + 1, "Timeout", f"ran over {int(timeout)} s"))
                if not kernel.responsive():
                    return index, HUNG
            elif (error := _error_of(cell, index)) is not None:
                errors.append(error)
            cell.outputs = []  # judged already; a flood of output is not kept
        if record:
            self.errors = errors
        return None

    def probe(self, request: ProbeRequest) -> ProbeRun:
        """Run one question's probe, in a fresh kernel if the last one died."""
        question = request.question
        if self.kernel is None and not self.probe_deaths:
            return ProbeRun(question, "kernel_died", {}, "the kernel had died before this check")
        if self.kernel is None:  # a probe killed it: run the notebook again for this question
            self.run_notebook(record=False)
        if self.kernel is None:
            return ProbeRun(question, "kernel_died", {}, "no kernel could run the notebook again")
        run = _run_probe(self.kernel, request, self.scratch.probes, self.config.probe_timeout)
        if run.status == "kernel_died":
            self.died = True
            self.probe_deaths.append(question)
            self.close()
        return run


def run_submission(
    nb: nbformat.NotebookNode,
    folder: Path,
    probes: Callable[[], Sequence[ProbeRequest]],
    config: ExecutionConfig,
    notebook_name: str = "submission.ipynb",
) -> tuple[ExecutionResult, dict[str, ProbeRun]]:
    """Execute every cell of `nb`, then each probe; return what happened as plain values.

    `probes` is called once the notebook has run, so the grader can prepare them meanwhile.
    Raises only when no kernel can be started at all.
    """
    started = time.monotonic()
    runs: dict[str, ProbeRun] = {}
    with _scratch(folder, notebook_name, config) as scratch:
        grading = _Grading(nb, scratch, config, deadline=started + config.budget)
        try:
            grading.run_notebook()
            for request in probes():
                runs[request.question] = grading.probe(request)
        finally:
            grading.close()
    if grading.died:
        status = "kernel_died"
    else:
        status = "timeout" if grading.timed_out else "cell_errors" if grading.errors else "ok"
    skipped = tuple(SkippedCell(i + 1, why) for i, why in sorted(grading.skipped.items()))
    result = ExecutionResult(
        status,
        time.monotonic() - started,
        tuple(grading.errors),
        _message(status, grading, config),
        isolation=config.isolation,
        skipped_cells=skipped,
    )
    return result, runs


def _cells(numbers: list[int]) -> str:
    if len(numbers) == 1:
        return f"Cell {numbers[0]}"
    return "Cells " + ", ".join(map(str, numbers[:-1])) + f" and {numbers[-1]}"


def _message(status: str, grading: _Grading, config: ExecutionConfig) -> str:
    """One line for a human: what happened to the notebook."""
    limit = f"{config.memory_limit / 2**30:g} GiB" if config.memory_limit else "no limit"
    errors = grading.errors
    if any(e.kind == "MemoryError" for e in errors):
        first = next(e for e in errors if e.kind == "MemoryError")
        return f"Cell {first.cell} exceeded the memory limit ({limit}); what ran was graded."
    if status == "kernel_died":
        parts = []
        if grading.skipped:
            numbers = [i + 1 for i in sorted(grading.skipped)]
            verb = "was" if len(numbers) == 1 else "were"
            again = "it" if len(numbers) == 1 else "them"
            parts.append(
                f"{_cells(numbers)} killed the kernel (a crash, an exit, the memory limit of "
                f"{limit}, or no answer after an interrupt) and {verb} skipped: the notebook was "
                f"run again without {again}"
            )
        if grading.probe_deaths:
            parts.append(
                f"the kernel died while checking {', '.join(grading.probe_deaths)}; the next "
                "questions were checked in a fresh kernel"
            )
        text = "; ".join(parts) or "the notebook's kernel died"
        return text[0].upper() + text[1:] + "; what ran was graded."
    return {
        "ok": "The notebook ran without errors.",
        "cell_errors": f"The notebook ran; {len(errors)} cell(s) raised an error.",
        "timeout": "The notebook ran over its time limit; what ran was graded.",
    }[status]


def _run_probe(kernel: _Kernel, request: ProbeRequest, probedir: Path, timeout: float) -> ProbeRun:
    stem = probedir / request.question.lower()
    inputs_path, out = artefact_io.probe_files(stem)
    artefact_io.save(inputs_path, request.inputs)
    call = f'__import__("{PROBE_PACKAGE}").run(globals(), {request.probe!r}, {str(stem)!r})'
    try:
        cell, ran_over = kernel.extra(call, timeout)
    except DeadKernelError:
        return ProbeRun(request.question, "kernel_died", {}, "the kernel died during this check")
    if ran_over:
        message = f"stopped after {int(timeout)} s"
        status: ProbeStatus = "timeout" if kernel.responsive() else "kernel_died"
        return ProbeRun(request.question, status, {}, message)
    try:
        outputs = artefact_io.load(out)
    except ValueError as error:
        kernel_error = _error_of(cell, -1)
        why = f"{kernel_error.kind}: {kernel_error.message}" if kernel_error else str(error)
        return ProbeRun(request.question, "error", {}, why)
    return ProbeRun(request.question, "ok", outputs)
