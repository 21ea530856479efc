"""Run a submission in a fresh kernel with nbclient, then the grader's probes in the same kernel.

Every code cell runs, whatever the earlier ones did; errors are recorded, never raised. A cell that
runs past its timeout is interrupted; a kernel that dies ends the run. The submission runs in a
scratch copy of its folder, so its own files are never touched.

Timeouts go through nbclient's own `interrupt_on_timeout`: it interrupts the kernel and finishes the
cell with a made-up error reply, so that cell's output is still collected. (Letting nbclient raise
CellTimeoutError instead leaves that cell's output reader running, and it swallows the output of
the cells after it.)
"""

from __future__ import annotations

import contextlib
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

from grader.execution.runs import ProbeRequest, ProbeRun, ProbeStatus
from grader.execution.sandbox import (
    MARKER_VARIABLE,
    SandboxedKernelManager,
    hand_over,
    kill_leftovers,
    memory_limiter,
    new_marker,
    user_ids,
)
from grader.kernel_side import artefact_io
from grader.reports.results import ExecutionError, ExecutionResult

WARM_UP = '__import__("grader.kernel_side", fromlist=["warm_up"]).warm_up()'
MAX_SCRATCH_COPY_BYTES = 200 * 2**20  # larger submission folders are copied without their data
TIMEOUT_ERROR = "GraderTimeout"  # the error nbclient reports for a cell it interrupted
RESPONSE_TIMEOUT = 5  # seconds an interrupted kernel has to answer again before it counts as dead
KERNEL_START_ATTEMPTS = 3  # a kernel that dies while starting (a port taken meanwhile) is retried


@dataclass(frozen=True)
class ExecutionConfig:
    grading_mode: bool = True  # sets LAB_GRADING=1 in the kernel: no videos, short training
    cell_timeout: float = 60.0  # seconds for one cell of the submission
    probe_timeout: float = 60.0  # seconds for the probes of one question
    budget: float = 300.0  # seconds for everything: the notebook and all probes
    memory_limit: int | None = 4 * 2**30  # bytes of address space for the kernel (None: no limit)
    run_as: str | None = None  # run the kernel as this user (the grader must be root)
    extra_env: dict[str, str] = field(default_factory=dict)


def _error_of(cell: nbformat.NotebookNode, index: int) -> ExecutionError | None:
    for output in cell.get("outputs", []):
        if output.get("output_type") == "error":
            message = str(output.get("evalue", ""))
            return ExecutionError(index + 1, str(output.get("ename", "Error")), message[:300])
    return None


def _scratch_copy(folder: Path, notebook_name: str, into: Path) -> None:
    # The submission may read files beside it; copy them, skipping very large folders' contents.
    size = sum(p.stat().st_size for p in folder.rglob("*") if p.is_file() and not p.is_symlink())
    if size <= MAX_SCRATCH_COPY_BYTES:
        shutil.copytree(folder, into, symlinks=True, dirs_exist_ok=True)
    for stale in into.glob("*.ipynb"):
        if stale.name != notebook_name:
            stale.unlink(missing_ok=True)


def kernel_environment(config: ExecutionConfig) -> dict[str, str]:
    env = dict(os.environ)
    env.pop("LAB_GRADING", None)
    if config.grading_mode:
        env["LAB_GRADING"] = "1"
    env.setdefault("SDL_VIDEODRIVER", "dummy")
    env["MPLBACKEND"] = "module://matplotlib_inline.backend_inline"
    env["PYDEVD_DISABLE_FILE_VALIDATION"] = "1"
    env.update(config.extra_env)
    return env


def _client(nb: nbformat.NotebookNode, tmp: Path, workdir: Path, config: ExecutionConfig):
    """An nbclient client for a sandboxed kernel, and the Popen arguments that launch it."""
    env = kernel_environment(config)
    env[MARKER_VARIABLE] = new_marker()
    env["TMPDIR"] = str(tmp / "tmp")  # the student's temporary files go with the scratch folder
    (tmp / "tmp").mkdir()
    # The kernel process's own stdout/stderr carry only ipykernel's start-up chatter (the student's
    # output travels over the kernel protocol), so they stay out of the TA's terminal.
    launch: dict[str, Any] = {
        "env": env,
        "stdout": subprocess.DEVNULL,
        "stderr": subprocess.DEVNULL,
    }
    limiter = memory_limiter(config.memory_limit)
    if limiter is not None:
        launch["preexec_fn"] = limiter
    manager = Config()
    manager.SandboxedKernelManager.connection_file = str(tmp / "kernel.json")
    if config.run_as:
        uid, gid = user_ids(config.run_as)
        env["HOME"] = str(tmp / "home")  # the user's caches go there, never into the grader's
        (tmp / "home").mkdir()
        hand_over(tmp, uid, gid)
        launch.update(user=uid, group=gid, extra_groups=[])
        manager.SandboxedKernelManager.kernel_uid = uid
        manager.SandboxedKernelManager.kernel_gid = gid
    client = NotebookClient(
        nb,
        kernel_name="python3",
        kernel_manager_class=SandboxedKernelManager,
        config=manager,
        allow_errors=True,
        interrupt_on_timeout=True,
        error_on_timeout={"ename": TIMEOUT_ERROR, "evalue": "interrupted: it ran over its time"},
        timeout=int(config.cell_timeout),
        startup_timeout=60,
        shutdown_kernel="immediate",
        resources={"metadata": {"path": str(workdir)}},
    )
    return client, launch


def run_submission(
    nb: nbformat.NotebookNode,
    folder: Path,
    probes: Callable[[], Sequence[ProbeRequest]],
    config: ExecutionConfig,
    notebook_name: str = "submission.ipynb",
) -> tuple[ExecutionResult, dict[str, ProbeRun]]:
    """Execute every cell of `nb`, then each probe; return what happened as plain values.

    `probes` is called once the notebook has run, so the grader can prepare them meanwhile.
    """
    started = time.monotonic()
    deadline = started + config.budget
    errors: list[ExecutionError] = []
    timed_out = died = False
    runs: dict[str, ProbeRun] = {}
    with tempfile.TemporaryDirectory(prefix="lab3-grading-") as name:
        tmp = Path(name)
        workdir, probedir = tmp / "work", tmp / "probes"
        workdir.mkdir()
        probedir.mkdir()
        _scratch_copy(folder, notebook_name, workdir)
        client, launch = _client(nb, tmp, workdir, config)
        try:
            with _started_kernel(client, launch):
                cells = list(nb.cells)
                _execute_extra(client, WARM_UP)
                for index, cell in enumerate(cells):
                    if cell.cell_type != "code":
                        continue
                    remaining = deadline - time.monotonic()
                    if remaining <= 1:
                        timed_out = True
                        break
                    client.timeout = max(1, int(min(config.cell_timeout, remaining)))
                    try:
                        ran_over = _execute(client, cell, index)
                    except DeadKernelError:
                        died = True
                        errors.append(ExecutionError(index + 1, "KernelDied", "the kernel stopped"))
                        break
                    if ran_over:
                        timed_out = True
                        message = f"ran over {client.timeout} s"
                        errors.append(ExecutionError(index + 1, "Timeout", message))
                        died = not _responsive(client)
                        if died:
                            break
                    elif (error := _error_of(cell, index)) is not None:
                        errors.append(error)
                    cell.outputs = []  # judged already; a flood of output is not kept
                for request in probes():
                    run = _run_probe(client, request, probedir, deadline, config, died)
                    runs[request.question] = run
                    died = died or run.status == "kernel_died"
        finally:
            kill_leftovers(launch["env"][MARKER_VARIABLE])
    status = (
        "kernel_died" if died else "timeout" if timed_out else "cell_errors" if errors else "ok"
    )
    seconds = time.monotonic() - started
    return ExecutionResult(status, seconds, tuple(errors), _message(status, errors, config)), runs


@contextlib.contextmanager
def _started_kernel(client: NotebookClient, launch: dict[str, Any]) -> Iterator[None]:
    """nbclient's `setup_kernel`, started again when the kernel dies before it first answers.

    Kernels that start at the same moment (a batch, parallel tests) can pick the same free port,
    and then one of them exits with "Address already in use" (jupyter_client#487). Nothing of the
    notebook has run yet, and nbclient has cleaned the dead kernel up, so starting afresh is safe.
    """
    with contextlib.ExitStack() as stack:
        for attempt in range(1, KERNEL_START_ATTEMPTS + 1):
            try:
                stack.enter_context(client.setup_kernel(**launch))
                break
            except RuntimeError as error:  # "Kernel died before replying to kernel_info"
                if "died" not in str(error) or attempt == KERNEL_START_ATTEMPTS:
                    raise
        yield


def _message(status: str, errors: list[ExecutionError], config: ExecutionConfig) -> str:
    """One line for a human: what happened to the notebook."""
    limit = f"{config.memory_limit / 2**30:g} GiB" if config.memory_limit else "no limit"
    if any(e.kind == "MemoryError" for e in errors):
        first = next(e for e in errors if e.kind == "MemoryError")
        return f"Cell {first.cell} exceeded the memory limit ({limit}); what ran was graded."
    return {
        "ok": "The notebook ran without errors.",
        "cell_errors": f"The notebook ran; {len(errors)} cell(s) raised an error.",
        "timeout": "The notebook ran over its time limit; what ran was graded.",
        "kernel_died": (
            f"The notebook's kernel died or stopped answering (a crash, an exit, or the memory "
            f"limit of {limit}); "
            "what ran was graded."
        ),
    }[status]


def _execute(
    client: NotebookClient, cell: nbformat.NotebookNode, index: int, **kwargs: Any
) -> bool:
    """Execute one cell; True when it ran over its timeout (nbclient has then interrupted it)."""
    replies: list[dict[str, Any]] = []
    client.on_cell_executed = lambda **hook: replies.append(hook["execute_reply"])
    client.execute_cell(cell, index, **kwargs)
    return any(r.get("content", {}).get("ename") == TIMEOUT_ERROR for r in replies)


def _execute_extra(client: NotebookClient, source: str) -> tuple[nbformat.NotebookNode, bool]:
    """Run grader code in the kernel as a cell appended to the (in-memory) notebook; the cell, and
    whether it ran over its timeout."""
    cell = nbformat.v4.new_code_cell(source)
    client.nb.cells.append(cell)  # nbclient writes each executed cell back by its index
    return cell, _execute(client, cell, len(client.nb.cells) - 1, store_history=False)


def _responsive(client: NotebookClient) -> bool:
    """After an interrupt: True when the kernel answers again within a few seconds."""
    client.timeout = RESPONSE_TIMEOUT
    try:
        return not _execute_extra(client, "pass")[1]
    except Exception:  # noqa: BLE001 - a kernel that cannot answer is treated as dead
        return False


def _run_probe(
    client: NotebookClient,
    request: ProbeRequest,
    probedir: Path,
    deadline: float,
    config: ExecutionConfig,
    died: bool,
) -> ProbeRun:
    if died:
        return ProbeRun(
            request.question, "kernel_died", {}, "the kernel had died before this check"
        )
    remaining = deadline - time.monotonic()
    if remaining <= 1:
        return ProbeRun(request.question, "timeout", {}, "no time was left for this check")
    stem = probedir / request.question.lower()
    inputs_path, out = artefact_io.probe_files(stem)
    artefact_io.save(inputs_path, request.inputs)
    call = (
        '__import__("grader.kernel_side", fromlist=["run"])'
        f".run(globals(), {request.question!r}, {str(stem)!r})"
    )
    client.timeout = max(1, int(min(config.probe_timeout, remaining)))
    try:
        cell, ran_over = _execute_extra(client, call)
    except DeadKernelError:
        return ProbeRun(request.question, "kernel_died", {}, "the kernel died during this check")
    if ran_over:
        message = f"stopped after {client.timeout} s"
        status: ProbeStatus = "timeout" if _responsive(client) else "kernel_died"
        return ProbeRun(request.question, status, {}, message)
    try:
        outputs = artefact_io.load(out)
    except ValueError as error:
        kernel_error = _error_of(cell, -1)
        why = f"{kernel_error.kind}: {kernel_error.message}" if kernel_error else str(error)
        return ProbeRun(request.question, "error", {}, why)
    return ProbeRun(request.question, "ok", outputs)
