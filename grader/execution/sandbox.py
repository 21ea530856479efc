"""What keeps a submission's kernel in its place: a memory limit, another user, and no leftovers.

- The kernel's address space is capped (RLIMIT_AS), so a memory blow-up raises MemoryError in the
  student's cell (or kills the kernel) instead of making the machine swap.
- Run as root, the grader can start the kernel as an unprivileged user (`run_as`), so student code
  cannot read the grader's own files; the scratch folder and connection file are handed to it.
- Every process the kernel starts inherits a marker in its environment; after grading, any process
  still carrying it (even one that left the process group with setsid) is killed.
"""

from __future__ import annotations

import os
import pwd
import resource
import signal
import uuid
from collections.abc import Callable
from pathlib import Path
from typing import Any

from jupyter_client.manager import AsyncKernelManager
from traitlets import Integer

MARKER_VARIABLE = "LAB3_GRADING_RUN"


class SandboxedKernelManager(AsyncKernelManager):
    """A kernel manager that hands the connection file to the kernel's user before launching."""

    kernel_uid = Integer(-1, help="uid the kernel runs as (-1: the grader's own)").tag(config=True)
    kernel_gid = Integer(-1, help="gid the kernel runs as").tag(config=True)

    async def _async_pre_start_kernel(self, **kw: Any) -> tuple[list[str], dict[str, Any]]:
        cmd, kw = await super()._async_pre_start_kernel(**kw)
        if self.kernel_uid >= 0:
            os.chown(self.connection_file, self.kernel_uid, self.kernel_gid)
        return cmd, kw


def new_marker() -> str:
    return uuid.uuid4().hex


def user_ids(name: str) -> tuple[int, int]:
    """uid and gid of a user; KeyError names the user when it does not exist."""
    try:
        entry = pwd.getpwnam(name)
    except KeyError:
        raise KeyError(f"no such user: {name}") from None
    return entry.pw_uid, entry.pw_gid


def hand_over(folder: Path, uid: int, gid: int) -> None:
    """Give a folder and everything in it to the kernel's user."""
    for path in [folder, *folder.rglob("*")]:
        os.lchown(path, uid, gid)


def memory_limiter(limit_bytes: int | None) -> Callable[[], None] | None:
    """A Popen preexec_fn capping the kernel's address space (inherited by its children)."""
    if not limit_bytes:
        return None

    def limit() -> None:
        resource.setrlimit(resource.RLIMIT_AS, (limit_bytes, limit_bytes))

    return limit


def _carries_marker(pid: int, marker: str) -> bool:
    try:
        environ = Path(f"/proc/{pid}/environ").read_bytes()
    except OSError:  # gone already, or not ours to read
        return False
    return f"{MARKER_VARIABLE}={marker}".encode() in environ.split(b"\0")


def kill_leftovers(marker: str) -> int:
    """Kill every process still carrying the marker; returns how many there were."""
    killed = 0
    own = os.getpid()
    for entry in Path("/proc").iterdir():
        if (
            entry.name.isdigit()
            and int(entry.name) != own
            and _carries_marker(int(entry.name), marker)
        ):
            try:
                os.kill(int(entry.name), signal.SIGKILL)
                killed += 1
            except OSError:
                pass
    return killed
