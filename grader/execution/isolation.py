"""Choosing the isolation a submission's kernel gets, the user it runs as, its leftovers, and its
environment.

Three kinds of isolation (`--isolation`), strongest first:

- `bwrap`: the kernel runs under bubblewrap, in namespaces of its own. Its file system is a new root
  holding only the system (`/usr`, `/etc` without its secrets), the Python environment (read-only)
  and the grading's scratch folder (the only writable place, with a private `/tmp`): the kit's
  checkout, the grader's package with the reference and hidden checks, the solution, the grader
  user's home and a batch's other submissions and reports are not there at all. It has its own PID
  namespace and dies with the grader, so every process it starts ends with its grading; no network
  (the grader talks to it over IPC sockets in the scratch folder); no capabilities. (Its command
  line is `bwrap`'s.)
- `user`: the kernel runs as another, unprivileged user (the grader must be root): the grader's
  files are protected only by their permissions, and leftovers are found by a marker variable.
- `none`: the kernel runs as the grader's user and can read whatever the grader can. A warning
  says so wherever a score is shown.

`auto` takes the first that works here. Every kind keeps the memory limit (RLIMIT_AS): a blow-up
raises MemoryError in the student's cell, or kills the kernel, instead of making the machine swap.
"""

from __future__ import annotations

import functools
import os
import pwd
import shutil
import signal
import subprocess
import sys
import uuid
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Literal

from grader.model.results import Isolation

IsolationChoice = Literal["auto", "bwrap", "user", "none"]
ISOLATION_CHOICES: tuple[IsolationChoice, ...] = ("auto", "bwrap", "user", "none")
DEFAULT_USER = "nobody"  # whom `user` isolation runs the kernel as when no --run-as is given
# The interpreter the kernel runs, its `..` resolved: started as `../.venv/bin/python` from a folder
# of the checkout, sys.executable goes through that folder, which the sandbox hides (symlinks stay,
# so a virtual environment remains itself).
PYTHON = os.path.abspath(sys.executable)
MARKER_VARIABLE = "GRADER_GRADING_RUN"  # how user/none isolation finds a grading's leftovers
NO_ISOLATION_WARNING = (
    "WARNING: this grading ran without isolation: the student's code could read the grader's "
    "files (install bubblewrap, or grade as root with --run-as USER)"
)
# Variables a kernel keeps from the grader's environment (locale, time zone, BLAS and thread
# settings: some processors need OPENBLAS_CORETYPE, or OpenBLAS computes wrong results).
KEPT_VARIABLES = ("LANG", "LC_ALL", "LC_CTYPE", "TZ", "SDL_VIDEODRIVER")
KEPT_PREFIXES = ("OPENBLAS_", "OMP_", "MKL_", "GOTO_")
# Every kernel's settings: no display, figures inline, no debugger warning about frozen modules.
KERNEL_SETTINGS = {
    "SDL_VIDEODRIVER": "dummy",
    "MPLBACKEND": "module://matplotlib_inline.backend_inline",
    "PYDEVD_DISABLE_FILE_VALIDATION": "1",
}


class IsolationUnavailable(RuntimeError):
    """The isolation asked for cannot be had on this machine; the message says why and what to do."""


# ---- choosing the isolation ----------------------------------------------------------------------


def as_user(uid: int, gid: int) -> dict[str, Any]:
    """subprocess's arguments that run a command as the user `uid`, group `gid`, and no other
    groups."""
    return {"user": uid, "group": gid, "extra_groups": []}


def no_isolation_warning(note: str = "") -> str:
    """The warning for a grading without isolation, with why there is none (`note`) if given."""
    return NO_ISOLATION_WARNING + (f" ({note})" if note else "")


@functools.cache
def bwrap_problem(run_as: str | None = None) -> str | None:
    """Why bubblewrap cannot sandbox a kernel here (None when it can): tried once per process."""
    bwrap = shutil.which("bwrap")
    if bwrap is None:
        return "bubblewrap is not installed (Debian/Ubuntu: apt-get install bubblewrap)"
    launch: dict[str, Any] = {}
    if run_as is not None:
        launch = as_user(*user_ids(run_as))
    # (--size, which bounds the sandbox's own folders, came with bubblewrap 0.5)
    argv = [bwrap, "--unshare-all", "--die-with-parent", "--ro-bind", "/", "/"]
    argv += ["--size", "1048576", "--tmpfs", "/tmp", "true"]
    try:
        done = subprocess.run(argv, capture_output=True, text=True, timeout=30, **launch)
    except (OSError, subprocess.SubprocessError) as error:
        return f"bubblewrap could not be started: {error}"
    if done.returncode != 0:
        why = (done.stderr.strip().splitlines() or ["no message"])[-1]
        return f"bubblewrap cannot create its namespaces here ({why}): are user namespaces enabled?"
    return None


@functools.cache
def user_problem(run_as: str) -> str | None:
    """Why a kernel cannot run as `run_as` here (None when it can): the user must be able to
    start this Python and import ipykernel (a Python environment in root's home cannot be read)."""
    try:
        done = subprocess.run(
            [sys.executable, "-c", "import ipykernel"],
            capture_output=True,
            timeout=60,
            cwd="/",
            **as_user(*user_ids(run_as)),
        )
    except (OSError, subprocess.SubprocessError) as error:
        return f"{run_as} cannot start {sys.executable}: {error}"
    if done.returncode != 0:
        return f"{run_as} cannot run this Python environment ({sys.prefix})"
    return None


def resolve_isolation(
    choice: IsolationChoice, run_as: str | None
) -> tuple[Isolation, str | None, str]:
    """The isolation a grading gets, the user its kernel runs as, and a note for a human ("" when
    all is well). Raises IsolationUnavailable when `choice` names one that cannot be had."""
    root = os.geteuid() == 0
    if run_as is not None and not root:
        raise IsolationUnavailable("--run-as needs the grader to run as root")
    if run_as is not None:
        user_ids(run_as)  # KeyError names a user that does not exist
    if choice in ("auto", "bwrap"):
        problem = bwrap_problem(run_as)
        if problem is None:
            return "bwrap", run_as, ""
        if choice == "bwrap":
            raise IsolationUnavailable(f"--isolation bwrap: {problem}")
    if choice == "user" and not root:
        raise IsolationUnavailable("--isolation user needs the grader to run as root")
    if choice in ("auto", "user"):
        user = run_as or DEFAULT_USER
        problem = user_problem(user) if root else "the grader is not root"
        if problem is None:
            return "user", user, ""
        if choice == "user":
            raise IsolationUnavailable(f"--isolation user: {problem}")
        return "none", None, f"no isolation: {bwrap_problem(run_as)}, and {problem}"
    return "none", None, ""


# ---- users and leftovers -------------------------------------------------------------------------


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


def new_marker() -> str:
    return uuid.uuid4().hex


def _carries_marker(pid: int, marker: str) -> bool:
    try:
        environ = Path(f"/proc/{pid}/environ").read_bytes()
    except OSError:  # gone already, or not ours to read
        return False
    return f"{MARKER_VARIABLE}={marker}".encode() in environ.split(b"\0")


def kill_leftovers(marker: str) -> int:
    """Kill every process still carrying the marker; returns how many there were. (Under bubblewrap
    the PID namespace ends them all; this is what `user` and `none` isolation have.)"""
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


# ---- the kernel's environment --------------------------------------------------------------------


def kernel_environment(
    base: Mapping[str, str], settings: Mapping[str, str], isolation: Isolation
) -> dict[str, str]:
    """The kernel's variables: without isolation the grader's own plus `settings`; isolated, only
    the locale, thread and BLAS settings of the grader's, a plain PATH and `settings`."""
    if isolation == "none":
        return {**base, **settings}
    kept = {k: v for k, v in base.items() if k in KEPT_VARIABLES or k.startswith(KEPT_PREFIXES)}
    path = os.pathsep.join([str(Path(PYTHON).parent), "/usr/local/bin", "/usr/bin", "/bin"])
    return {**kept, "PATH": path, "LANG": base.get("LANG", "C.UTF-8"), **settings}
