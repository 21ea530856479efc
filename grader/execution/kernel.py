"""Run a submission in a fresh, sandboxed kernel with nbclient, then the grader's probes in it.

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
  ignores its signals, or sleeps in C code) is stopped from outside: a watchdog in the grader
  reads the call's deadline, which the kernel-side code announces, and kills the kernel
  KILL_DELAY seconds after it.

Everything a grading starts is inside one resource boundary (`resources`: a cgroup with memory,
process and CPU limits, or rlimits where none can be had), whose counters the report keeps. Under
bubblewrap the kernel writes only to tmpfs mounts of its sandbox's own, sized by the disk limit:
its working copy of the submission's folder (copied in once the kernel has started, through the
sandbox's first process), its home and temporary folders, the probes' files and its sockets. The
grader reaches them through that process's root; the kernel sees only a read-only copy of
`grader.kernel_side`, with the lab's probes as its `probes`, and its connection file.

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
import signal
import subprocess
import tempfile
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import nbformat
from nbclient import NotebookClient
from nbclient.exceptions import DeadKernelError
from traitlets.config import Config

from grader import kernel_side
from grader.execution import limits
from grader.execution.resources import Boundary, Events, ResourceLimits, bounded
from grader.execution.sandbox import (
    KERNEL_SETTINGS,
    MARKER_VARIABLE,
    Isolation,
    SandboxedKernelManager,
    bwrap_arguments,
    default_unseen,
    hand_over,
    kernel_environment,
    kill_leftovers,
    new_marker,
    sandbox_view,
    user_ids,
)
from grader.kernel_side import artefact_io
from grader.kernel_side.calls import DEADLINE, read_deadline
from grader.model.results import ExecutionError, ExecutionResult, SkippedCell, Usage
from grader.model.runs import ProbeRequest, ProbeRun, ProbeStatus

PROBE_PACKAGE = (
    "grader_kernel_side"  # the name the kernel imports its copy of grader.kernel_side by
)
WARM_UP = '__import__("{package}").warm_up({modules!r})'
MAX_SCRATCH_COPY_BYTES = 200 * 2**20  # larger submission folders are copied without their data
KERNEL_NAME = "python3"  # the kernel spec every grading's kernel is started from
TIMEOUT_ERROR = "GraderTimeout"  # the error nbclient reports for a cell it interrupted
# Seconds an interrupted kernel has to answer again, counted from the interrupt, before it counts
# as dead: room for a busy machine, where a live kernel counted dead would be restarted and its
# cell skipped. (A live kernel answers within milliseconds; the wait is a hung kernel's cost.)
RESPONSE_TIMEOUT = 10
KERNEL_START_ATTEMPTS = 3  # a kernel that dies while starting is started again
MIN_CELL_TIME = 1.0  # seconds: with less budget left, no further cell is started
# Seconds past a call's deadline before the watchdog kills the kernel: the kernel's own timer
# fires at the deadline and stops a call that lets it; this is only for one that does not.
KILL_DELAY = 2.0
WATCH_INTERVAL = 0.05  # seconds between the watchdog's looks at the deadline
CRASHED = "crashed the kernel"
HUNG = "ran over its time and the kernel stopped answering"
# ENOSPC's and EFBIG's messages: the sandbox's folders are full, or a file reached RLIMIT_FSIZE
NO_SPACE = ("No space left on device", "File too large")
# Bytes of the probes' own folder in a sandbox: one probe's inputs and outputs at most (each
# output file is refused beyond artefact_io.MAX_ARTEFACT_BYTES), removed after each probe.
PROBES_SIZE = 4 * artefact_io.MAX_ARTEFACT_BYTES


@dataclass(frozen=True)
class ExecutionConfig:
    grading_mode: bool = True  # sets LAB_GRADING=1 in the kernel: no videos, short training
    cell_timeout: float = limits.CELL_TIMEOUT  # seconds for one cell of the submission
    probe_timeout: float = limits.PROBE_TIMEOUT  # seconds for the probes of one question
    budget: float = limits.BUDGET  # seconds for the notebook's cells, all runs of it together
    # (and as many again for the reruns after a probe's kernel died, all of them together)
    limits: ResourceLimits = field(default_factory=limits.default_resources)
    cgroup_parent: str | None = None  # a batch's cgroup parent (resources.prepare_parent)
    isolation: Isolation = "none"  # as chosen by sandbox.resolve_isolation
    run_as: str | None = None  # run the kernel as this user (the grader must be root)
    unseen: tuple[Path, ...] = ()  # more folders no kernel may see (the solution's, a batch's)
    max_restarts: int = 3  # fresh kernels after cells that kill one
    probes: Path | None = None  # the lab's probes folder, copied into the kernel-side package
    scratch_prefix: str = "grading-"  # the scratch folder's name starts so (the lab's name)
    zygote: str | None = None  # a zygote's socket: bwrap kernels are forked from it (zygote.py)
    # The stubs of the optional parts (their NotImplementedError's messages): a cell that fails
    # only with one of them is an optional part not done yet, not an error.
    optional_stubs: frozenset[str] = frozenset()
    kernel_imports: tuple[str, ...] = ()  # imported in the background as the kernel starts


def _error_of(cell: nbformat.NotebookNode, index: int) -> ExecutionError | None:
    for output in cell.get("outputs", []):
        if output.get("output_type") == "error":
            message = str(output.get("evalue", ""))
            return ExecutionError(index + 1, str(output.get("ename", "Error")), message[:300])
    return None


# ---- the scratch folder --------------------------------------------------------------------------


@dataclass(frozen=True)
class Scratch:
    """One grading's private folder: everything a kernel of this grading may see of the disk. The
    paths are the kernel's: under bubblewrap only `package` and `connections` are on the grader's
    disk (bound read-only into the sandbox), the others on the sandbox's own tmpfs."""

    root: Path

    @property
    def work(self) -> Path:  # the copy of the submission's folder: the kernel's working directory
        return self.root / "work"

    @property
    def package(self) -> Path:  # the kernel-side package, read-only for the kernel
        return self.root / "pkg"

    @property
    def connections(self) -> Path:  # the kernels' connection files, read-only for them
        return self.root / "conn"

    @property
    def probes(self) -> Path:  # the probes' input and output files, and the calls' deadline
        return self.root / "probes"

    @property
    def ipc(self) -> Path:  # the kernel's sockets
        return self.root / "ipc"

    @property
    def private(self) -> tuple[Path, ...]:
        """The folders the kernel writes to (under bubblewrap, made in its sandbox; the probes'
        a tmpfs of its own there, of PROBES_SIZE)."""
        return (self.work, self.root / "home", self.root / "tmp", self.probes, self.ipc)


def _copy_submission(folder: Path, notebook_name: str, into: Path, most: int) -> None:
    # The submission may read files beside it; copy them, skipping very large folders' contents.
    size = sum(p.stat().st_size for p in folder.rglob("*") if p.is_file() and not p.is_symlink())
    if size <= most:
        shutil.copytree(folder, into, symlinks=True, dirs_exist_ok=True)
    for stale in into.glob("*.ipynb"):
        if stale.name != notebook_name:
            stale.unlink(missing_ok=True)


def _copy_limit(config: ExecutionConfig) -> int:
    """The largest submission folder copied whole: at most half the kernel's own disk."""
    disk = config.limits.disk
    return min(MAX_SCRATCH_COPY_BYTES, disk // 2) if disk else MAX_SCRATCH_COPY_BYTES


@contextlib.contextmanager
def _scratch(folder: Path, notebook_name: str, config: ExecutionConfig) -> Iterator[Scratch]:
    with tempfile.TemporaryDirectory(prefix=config.scratch_prefix) as name:
        scratch = Scratch(Path(name).resolve())
        scratch.connections.mkdir()
        if config.isolation != "bwrap":  # else the sandbox makes them on its own tmpfs
            for private in scratch.private:
                private.mkdir()
            _copy_submission(folder, notebook_name, scratch.work, _copy_limit(config))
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
        self,
        nb: nbformat.NotebookNode,
        scratch: Scratch,
        config: ExecutionConfig,
        number: int,
        boundary: Boundary,
        submission: tuple[Path, str],
    ) -> None:
        self.config = config
        self.scratch = scratch
        self.boundary = boundary
        self.submission = submission  # (its folder, the notebook's name): copied in at start
        self.marker = new_marker()
        self.become = user_ids(config.run_as) if config.run_as else None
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
        # It joins the grading's cgroup and takes its rlimits before it runs anything, then (as
        # root) becomes the kernel's user.
        self.launch: dict[str, Any] = {
            "env": env,
            "stdout": subprocess.DEVNULL,
            "stderr": subprocess.DEVNULL,
            # (a sandbox's folders are sized tmpfs mounts; elsewhere each file is bounded)
            "preexec_fn": boundary.preexec(self.become, file_size=config.isolation != "bwrap"),
        }
        manager = Config()
        settings_of = manager.SandboxedKernelManager
        settings_of.transport = "ipc"
        settings_of.ip = str(scratch.ipc / f"kernel{number}")
        settings_of.connection_file = str(scratch.connections / f"kernel{number}.json")
        if self.become is not None:
            settings_of.kernel_uid, settings_of.kernel_gid = self.become
        sandboxed = config.isolation == "bwrap"
        if sandboxed:
            unseen = [*default_unseen(), *config.unseen]
            settings_of.sandbox_argv = bwrap_arguments(
                scratch.root,
                scratch.work,
                [p for p in scratch.private if p != scratch.probes],
                [scratch.package, scratch.connections],
                unseen,
                env,
                config.limits.disk,
                {scratch.probes: PROBES_SIZE},
            )
            settings_of.interrupt_by_message = True
            if config.zygote and not config.run_as:
                settings_of.zygote = config.zygote
                settings_of.kernel_env = env
                settings_of.kernel_cwd = str(scratch.work)
                settings_of.cgroup_procs = boundary.procs_files
                rlimits = boundary.rlimits(os.getuid(), file_size=False)
                settings_of.kernel_rlimits = {str(k): v for k, v in rlimits.items()}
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
            # the launch's working directory (bubblewrap's own, on the grader's disk, when the
            # kernel's is in its sandbox)
            resources={"metadata": {"path": str(scratch.root if sandboxed else scratch.work)}},
        )
        self._stack = contextlib.ExitStack()
        self.interrupted_at: float | None = None  # when nbclient last interrupted a cell
        self.files = scratch.root  # where the grader reaches the kernel's scratch (see `start`)

    def start(self) -> None:
        """Start the kernel, again when it dies before it first answers, and prepare it: its copy
        of the submission's folder (in a sandbox, on its own tmpfs), the calls' deadline file."""
        for attempt in range(1, KERNEL_START_ATTEMPTS + 1):
            try:
                self._stack.enter_context(self.client.setup_kernel(**self.launch))
                break
            except RuntimeError as error:  # "Kernel died before replying to kernel_info"
                if "died" not in str(error) or attempt == KERNEL_START_ATTEMPTS:
                    raise
        init = self._manager().sandbox_init
        if init:
            self.files = sandbox_view(init, self.scratch.root)
            folder, name = self.submission
            work = self.host(self.scratch.work)
            _copy_submission(folder, name, work, _copy_limit(self.config))
            if self.become is not None:
                hand_over(work, *self.become)
        deadline = self.host(self.scratch.probes / "deadline")
        deadline.write_bytes(bytes(DEADLINE.size))
        if self.become is not None:
            os.lchown(deadline, *self.become)
        warm_up = WARM_UP.format(package=PROBE_PACKAGE, modules=list(self.config.kernel_imports))
        self.extra(warm_up, timeout=self.config.cell_timeout)

    def _manager(self) -> SandboxedKernelManager:
        manager = self.client.km
        assert isinstance(manager, SandboxedKernelManager)
        return manager

    def host(self, path: Path) -> Path:
        """Where the grader reaches `path`, a path of the kernel's scratch folder."""
        return self.files / path.relative_to(self.scratch.root)

    def alive(self) -> bool:
        provisioner = getattr(self.client.km, "provisioner", None)
        process = getattr(provisioner, "process", None)
        return process is not None and process.poll() is None

    def kill(self) -> None:
        """Kill the kernel and all it started now (from any thread): nbclient sees it dead."""
        if self.boundary.groups:
            self.boundary.kill()
            return
        provisioner = getattr(self.client.km, "provisioner", None)
        process = getattr(provisioner, "process", None)
        if process is not None:
            with contextlib.suppress(OSError):
                os.kill(process.pid, signal.SIGKILL)
        if self.config.isolation != "bwrap":
            kill_leftovers(self.marker)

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


@dataclass(frozen=True)
class Stopped:
    """A call the watchdog stopped: the graded function, as the kernel named it, its timeout, and
    how long past that timeout it was killed (KILL_DELAY, and the watchdog's interval at most)."""

    function: str
    timeout: float
    overrun: float


class _Watchdog:
    """While a probe runs: kill the kernel once a call of the student's has outlived its deadline
    by KILL_DELAY (the call stopped the kernel's timer, ignores its signals, or sleeps in C)."""

    def __init__(self, kernel: _Kernel) -> None:
        self.kernel = kernel
        self.path = kernel.host(kernel.scratch.probes / "deadline")
        self.stopped: Stopped | None = None
        self._done = threading.Event()
        self._thread = threading.Thread(target=self._watch, name="watchdog", daemon=True)

    def __enter__(self) -> _Watchdog:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._done.set()
        self._thread.join()

    def _watch(self) -> None:
        while not self._done.wait(WATCH_INTERVAL):
            try:
                deadline, timeout, function = read_deadline(self.path)
            except OSError:  # the kernel (and with it its sandbox's folders) is gone
                return
            if deadline and time.monotonic() > deadline + KILL_DELAY:
                self.kernel.kill()
                self.stopped = Stopped(function, timeout, time.monotonic() - deadline)
                return


# ---- a grading: the notebook, then the probes ----------------------------------------------------


@dataclass
class _Grading:
    nb: nbformat.NotebookNode
    scratch: Scratch
    config: ExecutionConfig
    deadline: float  # for the notebook's cells
    boundary: Boundary
    submission: tuple[Path, str]  # the submission's folder and the notebook's name
    kernel: _Kernel | None = None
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

    def __post_init__(self) -> None:
        self.own_cells = len(self.nb.cells)  # the grader's cells are appended after these
        self.rerun_left = self.config.budget

    def _new_kernel(self) -> _Kernel:
        self.kernels_started += 1
        kernel = _Kernel(
            self.nb, self.scratch, self.config, self.kernels_started, self.boundary, self.submission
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

    def _noticed(self, before: Events, index: int) -> Events:
        """Note the limits cell `index` ran into since `before`; the events now."""
        after = self.boundary.events()
        if after.oom_kills > before.oom_kills:
            self.notes.setdefault("memory", []).append(index + 1)
        if after.processes_refused > before.processes_refused:
            self.notes.setdefault("processes", []).append(index + 1)
        return after

    def _run_cells(self, kernel: _Kernel, record: bool) -> tuple[int, str] | None:
        """Every code cell not skipped; the cell that killed the kernel, if one did."""
        errors: list[ExecutionError] = []
        events = self.boundary.events()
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
                oom = self.boundary.events().oom_kills > events.oom_kills
                self._noticed(events, index)
                return index, _over_memory(self.config) if oom else CRASHED
            events = self._noticed(events, index)
            if ran_over:
                self.timed_out = True
                errors.append(ExecutionError(index + 1, "Timeout", f"ran over {int(timeout)} s"))
                if not kernel.responsive():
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

    def _rerun(self) -> None:
        """Run the notebook again for the next question, on the reruns' own budget."""
        started = time.monotonic()
        self.deadline = started + self.rerun_left
        self.run_notebook(record=False)
        self.rerun_left = max(0.0, self.rerun_left - (time.monotonic() - started))

    def probe(self, request: ProbeRequest) -> ProbeRun:
        """Run one question's probe, in a fresh kernel if the last one died."""
        question = request.question
        if self.kernel is None and not self.probe_deaths:
            return ProbeRun(question, "kernel_died", {}, "the kernel had died before this check")
        if self.kernel is None:  # a probe killed it: run the notebook again for this question
            self._rerun()
        if self.kernel is None:
            return ProbeRun(question, "kernel_died", {}, "no kernel could run the notebook again")
        run, stopped = _run_probe(self.kernel, request, self.config.probe_timeout)
        if run.status == "error" and not self.kernel.alive():
            run = ProbeRun(question, "kernel_died", {}, "the kernel died during this check")
        if stopped is not None:
            self.stopped_calls[question] = stopped
        if run.status == "kernel_died" or stopped is not None:
            self.died = True
            self.probe_deaths.append(question)
            self.close()
        elif run.status == "error":
            self.unread[question] = run.message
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
    environ = {"GRADER_CGROUP_PARENT": config.cgroup_parent} if config.cgroup_parent else {}
    with (
        bounded(config.limits, config.scratch_prefix, environ) as boundary,
        _scratch(folder, notebook_name, config) as scratch,
    ):
        grading = _Grading(
            nb, scratch, config, started + config.budget, boundary, (folder, notebook_name)
        )
        try:
            grading.run_notebook()
            for request in probes():
                runs[request.question] = grading.probe(request)
        finally:
            grading.close()
            usage = boundary.usage() if boundary.groups else Usage()
    if grading.died:
        status = "kernel_died"
    else:
        status = "timeout" if grading.timed_out else "cell_errors" if grading.errors else "ok"
    skipped = tuple(SkippedCell(i + 1, why) for i, why in sorted(grading.skipped.items()))
    disk_held_by = "tmpfs" if config.isolation == "bwrap" else "rlimit"
    held = replace(boundary.held, disk_held_by=disk_held_by if config.limits.disk else None)
    result = ExecutionResult(
        status,
        time.monotonic() - started,
        tuple(grading.errors),
        _message(status, grading, config),
        isolation=config.isolation,
        skipped_cells=skipped,
        limits=held,
        resources=usage,
        optional_not_done=tuple(sorted(grading.not_done)),
    )
    return result, runs


# ---- what happened, for people -------------------------------------------------------------------


def _size(size: int | None) -> str:
    if not size:
        return "no limit"
    for unit, scale in (("GiB", 2**30), ("MiB", 2**20)):
        if size >= scale:
            return f"{size / scale:g} {unit}"
    return f"{size} bytes"


def _over_memory(config: ExecutionConfig) -> str:
    """Why a cell that took the grading over its memory limit was skipped."""
    return (
        "went over the memory limit (the processes this notebook started used more than "
        f"{_size(config.limits.memory)} together and were stopped)"
    )


def _cells(numbers: list[int]) -> str:
    """ "cell 5", "cells 5, 7 and 9" (the message's first letter is made a capital at the end)."""
    numbers = sorted(set(numbers))
    if len(numbers) == 1:
        return f"cell {numbers[0]}"
    return "cells " + ", ".join(map(str, numbers[:-1])) + f" and {numbers[-1]}"


def _limit_notes(grading: _Grading, config: ExecutionConfig) -> list[str]:
    """What the grading's limits stopped, in plain words."""
    limits, notes, parts = config.limits, grading.notes, []
    over_memory = _over_memory(config)
    memory = [n for n in notes.get("memory", []) if grading.skipped.get(n - 1) != over_memory]
    if memory:
        parts.append(
            f"the processes {_cells(memory)} started used more than {_size(limits.memory)} "
            "together: the memory limit stopped some of them"
        )
    if notes.get("processes"):
        parts.append(
            f"{_cells(notes['processes'])} tried to start more than {limits.processes} "
            "processes: the limit refused the rest"
        )
    if notes.get("disk"):
        parts.append(
            f"{_cells(notes['disk'])} filled the notebook's {_size(limits.disk)} of disk (its "
            "folder, /tmp or /dev/shm)"
        )
    return parts


def _probe_notes(grading: _Grading) -> list[str]:
    """What happened to the probes, where it was not what was asked."""
    parts = []
    for question in grading.probe_deaths:
        stopped = grading.stopped_calls.get(question)
        if stopped is None:
            how = f"the kernel died while checking {question}"
        else:
            how = (
                f"the grader stopped the kernel while checking {question}: a call of "
                f"{stopped.function or 'a graded function'} ran past its {stopped.timeout:g} s "
                "and could not be interrupted"
            )
        parts.append(
            f"{how}; the next questions were checked in a fresh kernel that ran the notebook again"
        )
    for question, why in grading.unread.items():
        parts.append(f"the check of {question} could not read what it observed ({why})")
    return parts


def _not_done_note(grading: _Grading) -> str:
    """ "the optional collect_long_data is not done yet (cell 63)" ("" when all is done)."""
    if not grading.not_done:
        return ""
    names = sorted({m.rsplit(" ", 1)[-1] for m in grading.not_done.values()})
    verb = "is" if len(names) == 1 else "are"
    return (
        f"the optional {' and '.join(names)} {verb} not done yet ({_cells(list(grading.not_done))} "
        "stopped at its stub)"
    )


def _message(status: str, grading: _Grading, config: ExecutionConfig) -> str:
    """One line for a human: what happened to the notebook."""
    memory = _size(config.limits.memory)
    errors = grading.errors
    parts = []
    failing = [e.cell for e in errors if e.kind != "Timeout"]
    if status == "cell_errors":
        verb = "raised an error" if len(set(failing)) == 1 else "raised errors"
        parts.append(f"the notebook ran; {_cells(failing)} {verb}")
    elif status == "timeout":
        parts.append("the notebook ran over its time limit")
    if any(e.kind == "MemoryError" for e in errors):
        first = next(e for e in errors if e.kind == "MemoryError")
        parts.append(f"cell {first.cell} exceeded the memory limit ({memory})")
    over_memory = _over_memory(config)
    for index, why in sorted(grading.skipped.items()):
        if why == over_memory:
            parts.append(
                f"cell {index + 1} went over the memory limit: the processes this notebook "
                f"started used more than {memory} together and were stopped; the cell was "
                "skipped and the notebook run again without it"
            )
    crashed = [i + 1 for i, why in sorted(grading.skipped.items()) if why != over_memory]
    if crashed:
        verb = "was" if len(crashed) == 1 else "were"
        again = "it" if len(crashed) == 1 else "them"
        parts.append(
            f"{_cells(crashed)} killed the kernel (a crash, an exit, the memory limit of "
            f"{memory}, or no answer after an interrupt) and {verb} skipped: the notebook was "
            f"run again without {again}"
        )
    parts += _limit_notes(grading, config)
    parts += _probe_notes(grading)
    not_done = _not_done_note(grading)
    if status == "ok" and not parts:
        return f"The notebook ran without errors{'; ' + not_done if not_done else ''}."
    if not_done:
        parts.append(not_done)
    if not parts:
        parts.append("the notebook's kernel died")
    text = "; ".join(parts)
    ending = "." if status == "cell_errors" and len(parts) == 1 else "; what ran was graded."
    return text[0].upper() + text[1:] + ending


def _run_probe(
    kernel: _Kernel, request: ProbeRequest, timeout: float
) -> tuple[ProbeRun, Stopped | None]:
    """Run one probe (watched: a call that outlives its deadline gets the kernel killed); what
    came of it, and the call the watchdog stopped, if it did."""
    stem = kernel.scratch.probes / request.question.lower()
    inputs_path, out = artefact_io.probe_files(kernel.host(stem))
    question = request.question
    try:
        artefact_io.save(inputs_path, request.inputs)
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
    kernel: _Kernel, request: ProbeRequest, stem: Path, out: Path, timeout: float
) -> tuple[ProbeRun, Stopped | None]:
    deadline = str(kernel.scratch.probes / "deadline")
    call = (
        f'__import__("{PROBE_PACKAGE}").run(globals(), {request.probe!r}, {str(stem)!r}, '
        f"{deadline!r})"
    )
    question = request.question
    with _Watchdog(kernel) as watchdog:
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
