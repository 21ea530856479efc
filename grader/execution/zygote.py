"""Kernels forked from a preloaded parent: the grader's side of `zygote_server`.

A fresh kernel spends most of its start importing ipykernel, torch, gymnasium and matplotlib (about
4 of the 6.4 CPU seconds a batch spends on a submission here; 2.2 with the zygote). A batch starts
one zygote, which imports them once, and each of its gradings asks it for kernels: each is still a
process of its own that has run no other submission's code, inside a bubblewrap sandbox of its own,
with the same limits (see `zygote_server` for how, and `SandboxedKernelManager` for how a kernel's
start uses it).

The zygote needs what setns(2) needs, root; it serves kernels sandboxed by bubblewrap and run as
the grader's user (no `--run-as`). Elsewhere, and whenever a kernel cannot be had from it, kernels
start afresh as before. The batch hands its zygote to its gradings by the `GRADER_ZYGOTE` variable;
`GRADER_ZYGOTE=off` turns it off.
"""

from __future__ import annotations

import contextlib
import json
import os
import select
import shutil
import socket
import subprocess
import tempfile
import time
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

from grader.execution.isolation import KERNEL_SETTINGS, PYTHON, bwrap_problem, kernel_environment
from grader.model.results import Isolation

ZYGOTE_VARIABLE = "GRADER_ZYGOTE"  # a running zygote's socket, for the gradings of a batch
OFF = "off"  # GRADER_ZYGOTE=off: no zygote, every kernel starts afresh (to compare, to debug)
SERVER = Path(__file__).with_name("zygote_server.py")
# What every kernel imports, whatever the lab (ipykernel's application and kernel).
KERNEL_MODULES = ("ipykernel.kernelapp", "ipykernel.ipkernel")
IMPORT_TIMEOUT = 120.0  # seconds the zygote has to import its modules (a busy machine: several)
REQUEST_TIMEOUT = 60.0  # seconds for one kernel's fork into its sandbox


class ZygoteError(RuntimeError):
    """No kernel could be had from the zygote; the message says why."""


def zygote_socket(env: Mapping[str, str]) -> str | None:
    """The zygote the gradings of this environment use, if any."""
    value = env.get(ZYGOTE_VARIABLE)
    return value if value and value != OFF else None


def zygote_can_serve(isolation: Isolation, run_as: str | None) -> bool:
    """Whether a grading's kernels can come from a zygote: bubblewrap's, run as the grader's own
    user (the zygote forks them as the grader's user, into sandboxes bubblewrap has built)."""
    return isolation == "bwrap" and not run_as


def zygote_problem() -> str | None:
    """Why no zygote can serve kernels here (None when one can)."""
    if os.environ.get(ZYGOTE_VARIABLE) == OFF:
        return f"{ZYGOTE_VARIABLE}={OFF}"
    if os.geteuid() != 0:
        return "the zygote enters the sandboxes' namespaces, which needs root"
    if (problem := bwrap_problem()) is not None:
        return problem
    return None


class Zygote:
    """A running zygote, started by this process and ending with it (or at `close`)."""

    def __init__(self, modules: Sequence[str], base: Mapping[str, str]) -> None:
        self.folder = Path(tempfile.mkdtemp(prefix="grader-zygote-"))  # 0700: the grader's only
        self.socket = str(self.folder / "zygote.sock")
        # The kernels' environment from the gradings' `base` (less what differs between kernels):
        # what the modules read while they are imported (thread counts) is what a fresh one reads.
        settings = {"HOME": str(self.folder), **KERNEL_SETTINGS}
        env = kernel_environment(base, settings, "bwrap")
        self.process = subprocess.Popen(
            [PYTHON, str(SERVER), self.socket, *dict.fromkeys([*KERNEL_MODULES, *modules])],
            env=env,
            cwd="/",
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            start_new_session=True,  # Ctrl-C reaches the grader, which stops it
        )

    def wait_ready(self, timeout: float = IMPORT_TIMEOUT) -> None:
        """Return once the zygote serves; ZygoteError when it died or took too long."""
        assert self.process.stdout is not None and self.process.stderr is not None
        ready, _, _ = select.select([self.process.stdout], [], [], timeout)
        line = self.process.stdout.readline().decode(errors="replace").strip() if ready else ""
        if line != "ready":
            self.close()
            why = self.process.stderr.read().decode(errors="replace").strip().splitlines()
            raise ZygoteError(f"the zygote did not start: {(why or ['no answer'])[-1]}")
        self.process.stderr.close()  # nothing more is read from it (the kernels' go elsewhere)

    def close(self) -> None:
        if self.process.poll() is None:
            self.process.kill()
        self.process.wait()
        if self.process.stdout is not None:
            self.process.stdout.close()
        shutil.rmtree(self.folder, ignore_errors=True)


@contextlib.contextmanager
def running_zygote(modules: Sequence[str], base: Mapping[str, str]) -> Iterator[Zygote | None]:
    """A zygote for the block, for gradings run in the environment `base` (None when none can
    run here, or it failed to start: the kernels then start afresh). Gradings use it when
    `GRADER_ZYGOTE` names its socket in their environment."""
    if zygote_problem() is not None:
        yield None
        return
    zygote = Zygote(modules, base)
    try:
        zygote.wait_ready()
    except ZygoteError:
        yield None
        return
    try:
        yield zygote
    finally:
        zygote.close()


def request_kernel(
    zygote_socket: str,
    target: int,
    args: Sequence[str],
    env: Mapping[str, str],
    cwd: str,
    cgroup_procs: Sequence[str],
    rlimits: Mapping[int, int],
    timeout: float = REQUEST_TIMEOUT,
) -> int:
    """Ask the zygote for a kernel (run with `args`, as `python -m ipykernel_launcher ARGS`) in
    the sandbox whose placeholder is `target`, inside the grading's cgroup (`cgroup_procs`, its
    folders' process lists) and with its `rlimits`; the kernel's PID. ZygoteError when it cannot."""
    request: dict[str, Any] = {
        "target": target,
        "args": list(args),
        "env": dict(env),
        "cwd": cwd,
        "cgroup_procs": list(cgroup_procs),
        "rlimits": {str(kind): value for kind, value in rlimits.items()},
    }
    try:
        with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as client:
            client.settimeout(timeout)
            client.connect(zygote_socket)
            client.sendall(json.dumps(request).encode() + b"\n")
            reply = json.loads(client.makefile("rb").readline() or b"{}")
    except (OSError, ValueError) as error:
        raise ZygoteError(f"the zygote could not be asked: {error}") from None
    if "pid" not in reply:
        raise ZygoteError(reply.get("error", "the zygote gave no kernel"))
    return int(reply["pid"])


def placeholder_of(init: int, timeout: float = 30.0) -> int:
    """The PID of bubblewrap's placeholder: the one child of the sandbox's init (`init`, from
    bubblewrap's --info-fd)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            children = Path(f"/proc/{init}/task/{init}/children").read_text().split()
        except OSError:
            break  # the sandbox is gone
        if children:
            return int(children[0])
        time.sleep(0.002)
    raise ZygoteError("the sandbox's placeholder did not start")


# What bubblewrap runs in the sandbox while a zygote's kernel lives there: it reads the kernel's
# PID, as the sandbox numbers it, from its standard input (the grader writes it once the zygote has
# forked the kernel: `kernel_in_sandbox`), then waits for the kernel to end (`tail --pid`, looking
# every 0.05 s) and ends with it; at once when its input closes without a PID (no kernel came).
# bubblewrap then ends, the sandbox with it, and the grader sees the kernel as dead (as it would a
# fresh kernel's end). A shell and tail: 2 ms of CPU a grading, where a Python placeholder took 12.
PLACEHOLDER = 'read -r kernel && exec tail --pid="$kernel" -s 0.05 -f /dev/null'


def placeholder_command() -> list[str]:
    return ["/bin/sh", "-c", PLACEHOLDER]


def kernel_in_sandbox(pid: int) -> int | None:
    """The PID the sandbox's own namespace gives the process `pid` (its innermost, from the
    kernel's NSpid); None when it has ended."""
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return None
    line = next((ln for ln in status.splitlines() if ln.startswith("NSpid:")), "")
    numbers = line.split()[1:]
    return int(numbers[-1]) if numbers else None
