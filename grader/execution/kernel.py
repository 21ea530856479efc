"""One sandboxed kernel of a grading, and the nbclient client that talks to it: its start (again
when it dies before it first answers), its cells, its death (its settings: `config.ExecutionConfig`).

Timeouts go through nbclient's own `interrupt_on_timeout`: it interrupts the kernel and finishes the
cell with a made-up error reply, so that cell's output is still collected. (Letting nbclient raise
CellTimeoutError instead leaves that cell's output reader running, and it swallows the output of
the cells after it.)
"""

from __future__ import annotations

import contextlib
import math
import os
import signal
import subprocess
import time
from pathlib import Path
from typing import Any

import nbformat
from jsonschema import ValidationError
from nbclient import NotebookClient
from nbformat.corpus.words import generate_corpus_id
from traitlets.config import Config

from grader.execution import limits
from grader.execution.bounded import (
    DROPPED,
    ERROR_TEXT_CHARS,
    OUTPUT_FIELDS,
    OutputBound,
    output_node,
)
from grader.execution.bwrap import bwrap_arguments, default_unseen, sandbox_view
from grader.execution.config import ExecutionConfig
from grader.execution.home import warm_home
from grader.execution.isolation import (
    KERNEL_SETTINGS,
    MARKER_VARIABLE,
    hand_over,
    kernel_environment,
    kill_leftovers,
    new_marker,
    user_ids,
)
from grader.execution.manager import SandboxedKernelManager
from grader.execution.resources import Boundary
from grader.execution.scratch import PROBE_PACKAGE, Scratch, copy_limit, copy_submission
from grader.execution.zygote import zygote_can_serve
from grader.kernel_side import artefact_io
from grader.kernel_side.calls import DEADLINE

WARM_UP = '__import__("{package}").warm_up({modules!r})'
# Prints the functions of the last error's traceback (a hang's interrupt), leaving no name behind
LAST_FRAMES = """\
def _grader_frames(t, names):
    while t is not None:
        names.append(t.tb_frame.f_code.co_name)
        t = t.tb_next
    return names
__import__("sys").stdout.write(
    " ".join(_grader_frames(getattr(__import__("sys"), "last_traceback", None), [])) + "\\n"
)
del _grader_frames
"""
KERNEL_NAME = "python3"  # the kernel spec every grading's kernel is started from
TIMEOUT_ERROR = "GraderTimeout"  # the error nbclient reports for a cell it interrupted
RESPONSE_TIMEOUT = limits.RESPONSE_TIMEOUT  # (the tests shorten it here)
KERNEL_START_ATTEMPTS = 3  # a kernel that dies while starting is started again
MIN_CELL_TIME = 1.0  # seconds: with less budget left, no further cell is started
# Bytes of the probes' own folder in a sandbox: one probe's inputs and outputs at most (each
# output file is refused beyond artefact_io.MAX_ARTEFACT_BYTES), removed after each probe.
PROBES_SIZE = 4 * artefact_io.MAX_ARTEFACT_BYTES


def _reply_error(hook: dict[str, Any]) -> tuple[str, str]:
    """The error an execute reply reports: its name and its message's start ("" when none)."""
    content = hook["execute_reply"].get("content", {})
    if content.get("status") != "error" and not content.get("ename"):
        return "", ""
    return str(content.get("ename", "Error")), str(content.get("evalue", ""))[:ERROR_TEXT_CHARS]


def _grader_cell(source: str) -> nbformat.NotebookNode:
    """A code cell of the grader's own, as nbformat's `new_code_cell` makes it, without checking
    against the schema what is valid as made (0.6 ms a cell: a grading runs five or more)."""
    return nbformat.from_dict(
        {
            "id": generate_corpus_id(),
            "cell_type": "code",
            "metadata": {},
            "execution_count": None,
            "source": source,
            "outputs": [],
        }
    )


# ---- one kernel ----------------------------------------------------------------------------------


class BoundedClient(NotebookClient):
    """nbclient's client, but the outputs a cell keeps are bounded as they arrive (`bound`, one a
    grading, shared by its kernels): past its caps an output is counted and dropped, as is an
    output, or any message, that is not what its kind says (bounded.py)."""

    def __init__(self, nb: nbformat.NotebookNode, bound: OutputBound, **kw: Any) -> None:
        super().__init__(nb, **kw)
        self.bound = bound
        self.reading = 0  # the cell whose message is being read (an update's is charged to it)
        # No widget's frontend is mimicked: nbclient's Output widget keeps what it captures
        # unbounded, and sends all of it back to the kernel at each output. What a notebook
        # prints inside one is the cell's output, bounded as any.
        self.comm_open_handlers = {}

    def process_message(
        self, msg: dict[str, Any], cell: nbformat.NotebookNode, cell_index: int
    ) -> nbformat.NotebookNode | None:
        self.reading = cell_index
        try:
            return super().process_message(msg, cell, cell_index)
        except (AttributeError, KeyError, TypeError, ValueError, ValidationError, RecursionError):
            # its content is not what its kind's is (a status without its state, a display's
            # update that is no display, data nested past what nbformat's reading of an output
            # recurses, ...): the kernel's doing, dropped and counted
            self.bound.count_malformed(cell_index)
            return None

    def _admitted(
        self, kind: str, content: Any, arrived: int, cell_index: int
    ) -> nbformat.NotebookNode | None:
        """The output `content` makes, if it is one (else counted malformed) and the bound keeps
        it (`arrived`: the bytes its message's summary dropped); charged to cell `cell_index`."""
        output = output_node(kind, content)
        if output is None:
            self.bound.count_malformed(cell_index)
            return None
        return output if self.bound.admit(output, arrived, cell_index) else None

    def _update_display_id(self, display_id: str, msg: dict[str, Any]) -> None:
        """nbclient's, but an update's data (a whole display's again, which nbclient kept
        unbounded: 150 updates of 3 MiB took the grader's memory 460 MB up) is checked and
        bounded as a new output is, charged to the cell that sent it, before it replaces the
        data of every output shown with its display id."""
        shown = self._display_id_map.get(display_id)
        if not shown:
            return
        content = msg.get("content")
        arrived = content.pop(DROPPED, 0) if isinstance(content, dict) else 0
        update = self._admitted("display_data", content, arrived, self.reading)
        if update is None:
            return
        for cell_index, indices in shown.items():
            outputs = self.nb["cells"][cell_index]["outputs"]
            for index in indices:
                outputs[index]["data"] = update["data"]
                outputs[index]["metadata"] = update["metadata"]

    def output(
        self,
        outs: list[nbformat.NotebookNode],
        msg: dict[str, Any],
        display_id: str | None,
        cell_index: int,
    ) -> nbformat.NotebookNode | None:
        content = msg.get("content", {})
        kind = msg.get("msg_type")
        if kind not in OUTPUT_FIELDS:
            return super().output(outs, msg, display_id, cell_index)
        arrived = content.pop(DROPPED, 0) if isinstance(content, dict) else 0
        if kind == "stream" and arrived:
            self.bound.dropped[cell_index] = self.bound.dropped.get(cell_index, 0) + arrived
            return None
        output = self._admitted(kind, content, arrived, cell_index)
        if output is None:
            return None
        # What nbclient's own `output` does with the output it made (its `output_from_msg`)
        if self.clear_before_next_output:
            outs[:] = []
            self.clear_display_id_mapping(cell_index)
            self.clear_before_next_output = False
        if display_id:
            cell_map = self._display_id_map.setdefault(display_id, {})
            cell_map.setdefault(cell_index, []).append(len(outs))
        outs.append(output)
        return output


class Kernel:
    """One sandboxed kernel and the nbclient client that talks to it."""

    def __init__(
        self,
        nb: nbformat.NotebookNode,
        scratch: Scratch,
        config: ExecutionConfig,
        number: int,
        boundary: Boundary,
        submission: tuple[Path, str],
        bound: OutputBound | None = None,
    ) -> None:
        self.config = config
        self.scratch = scratch
        self.boundary = boundary
        self.submission = submission  # (its folder, the notebook's name): copied in at start
        self.marker = new_marker()
        self.become = user_ids(config.run_as) if config.run_as else None
        settings = {
            "HOME": str(scratch.home),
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
        }
        manager = Config()
        settings_of = manager.SandboxedKernelManager
        sandboxed = config.isolation == "bwrap"
        # (a sandbox's folders are sized tmpfs mounts; elsewhere each file is bounded)
        joining = boundary.joining_prefix(self.become, file_size=False) if sandboxed else None
        if joining is not None:  # bubblewrap joins by a shell it becomes: vfork
            settings_of.launch_prefix = joining
        else:
            self.launch["preexec_fn"] = boundary.preexec(self.become, file_size=not sandboxed)
        settings_of.transport = "ipc"
        settings_of.ip = str(scratch.ipc / f"kernel{number}")
        settings_of.connection_file = str(scratch.connections / f"kernel{number}.json")
        if self.become is not None:
            settings_of.kernel_uid, settings_of.kernel_gid = self.become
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
            if config.zygote and zygote_can_serve(config.isolation, config.run_as):
                settings_of.zygote = config.zygote
                settings_of.kernel_env = env
                settings_of.kernel_cwd = str(scratch.work)
                settings_of.cgroup_procs = boundary.procs_files
                rlimits = boundary.rlimits(os.getuid(), file_size=False)
                settings_of.kernel_rlimits = {str(k): v for k, v in rlimits.items()}
        self.client = BoundedClient(
            nb,
            bound or OutputBound(),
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
            # no widget's state is kept: nbclient would keep all a kernel sends (100 widgets of
            # 3 MiB took the grader's memory 300 MB up), and the grader writes no notebook
            store_widget_state=False,
            # nor each cell's timings: nbclient formats every message's date into the cell's
            # metadata (3 ms of a grading's CPU), for that notebook too
            record_timing=False,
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
            copy_submission(folder, name, work, copy_limit(self.config))
            if self.become is not None:
                hand_over(work, *self.become)
        home = self.host(self.scratch.home)
        warm_home(self.config.home_template, home)
        if self.become is not None and self.config.home_template is not None:
            hand_over(home, *self.become)
        deadline = self.host(self.scratch.probes / "deadline")
        # (made anew, as every file the grader writes where a kernel writes: artefact_io)
        artefact_io.write_file(deadline, bytes(DEADLINE.size))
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
        errors: list[tuple[str, str]] = []  # the replies' errors (not their tracebacks)
        self.client.on_cell_executed = lambda **hook: errors.append(_reply_error(hook))
        started = time.monotonic()
        dropped = self._dropped()
        try:
            self.client.execute_cell(cell, index, **kw)
        finally:  # what the channels dropped meanwhile was the cell's doing (bounded.unreadable)
            if (meanwhile := self._dropped() - dropped) > 0:
                self.client.bound.count_malformed(index, meanwhile)
        self.client.bound.forget(index)
        ran_over = any(name == TIMEOUT_ERROR for name, _ in errors)
        name, value = errors[-1] if errors else ("", "")
        outputs = cell.get("outputs", [])
        if name and not ran_over and not any(o.get("output_type") == "error" for o in outputs):
            # its output was too large to be received: the reply still says which error it was
            cell.outputs.append(nbformat.v4.new_output("error", ename=name, evalue=value))
        if ran_over:  # nbclient interrupted the kernel then (and waited for its output since)
            self.interrupted_at = started + self.client.timeout
        return ran_over

    def _dropped(self) -> int:
        """The messages the client's channels have dropped so far as unreadable."""
        kc = self.client.kc
        channels = (kc.shell_channel, kc.iopub_channel) if kc is not None else ()
        return sum(getattr(channel, "malformed", 0) for channel in channels)

    def extra(self, source: str, timeout: float) -> tuple[nbformat.NotebookNode, bool]:
        """Run grader code in the kernel as a cell appended to the (in-memory) notebook; the cell,
        and whether it ran over its timeout."""
        cell = _grader_cell(source)
        self.client.nb.cells.append(cell)  # nbclient writes each executed cell back by its index
        ran_over = self.execute(cell, len(self.client.nb.cells) - 1, timeout, store_history=False)
        return cell, ran_over

    def last_frames(self) -> list[str]:
        """The functions of the last error's traceback, outermost first, as the kernel holds it
        (IPython's sys.last_traceback: the cells' own tracebacks are formatted without frames).
        Its words only: [] when the kernel does not say."""
        try:
            cell, ran_over = self.extra(LAST_FRAMES, timeout=RESPONSE_TIMEOUT)
        except Exception:  # noqa: BLE001 - a kernel that cannot say: no frames
            return []
        if ran_over:
            return []
        text = "".join(
            o.get("text", "") for o in cell.get("outputs", []) if o.get("output_type") == "stream"
        )
        return text.split()[-200:]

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
