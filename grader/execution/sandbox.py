"""Where a submission's kernel runs: the isolation it gets, its environment and its limits.

Three kinds of isolation (`--isolation`), strongest first:

- `bwrap`: the kernel runs under bubblewrap, in namespaces of its own. Its file system is a new root
  holding only the system (`/usr`, `/etc` without its secrets), the Python environment (read-only)
  and the grading's scratch folder (the only writable place, with a private `/tmp`): the kit's
  checkout, the grader's package with the reference and hidden checks, the solution, the grader
  user's home and a batch's other submissions and reports are not there at all. It has its own PID
  namespace and dies with the grader, so every process it starts ends with its grading; no network
  (the grader talks to it over IPC sockets in the scratch folder); no capabilities.
- `user`: the kernel runs as another, unprivileged user (the grader must be root): the grader's
  files are protected only by their permissions, and leftovers are found by a marker variable.
- `none`: the kernel runs as the grader's user and can read whatever the grader can. A warning
  says so wherever a score is shown.

`auto` takes the first that works here. Every kind keeps the memory limit (RLIMIT_AS): a blow-up
raises MemoryError in the student's cell, or kills the kernel, instead of making the machine swap.
"""

from __future__ import annotations

import asyncio
import functools
import json
import math
import os
import pwd
import queue
import shutil
import signal
import site
import subprocess
import sys
import time
import uuid
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any, Literal

from jupyter_client.asynchronous import AsyncKernelClient
from jupyter_client.manager import AsyncKernelManager
from traitlets import Bool, Dict, DottedObjectName, Integer, List, Type, Unicode

from grader.model.results import Isolation

IsolationChoice = Literal["auto", "bwrap", "user", "none"]
ISOLATION_CHOICES: tuple[IsolationChoice, ...] = ("auto", "bwrap", "user", "none")
DEFAULT_USER = "nobody"  # whom `user` isolation runs the kernel as when no --run-as is given
SANDBOX_UID = 65534  # the kernel's uid and gid inside bubblewrap's user namespace ("nobody")
# The interpreter the kernel runs, its `..` resolved: started as `../.venv/bin/python` from a folder
# of the checkout, sys.executable goes through that folder, which the sandbox hides (symlinks stay,
# so a virtual environment remains itself).
PYTHON = os.path.abspath(sys.executable)
MARKER_VARIABLE = "GRADER_GRADING_RUN"  # how user/none isolation finds a grading's leftovers
NO_ISOLATION_WARNING = (
    "WARNING: this grading ran without isolation: the student's code could read the grader's "
    "files (install bubblewrap, or grade as root with --run-as USER)"
)
GRADER_PACKAGE = Path(__file__).resolve().parents[1]  # .../grader
# What of /etc a kernel must not read: password hashes, sudo rules, host keys.
ETC_SECRETS = (
    "shadow",
    "shadow-",
    "gshadow",
    "gshadow-",
    "sudoers",
    "sudoers.d",
    "ssh",
    "ssl/private",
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


def _as_user(uid: int, gid: int) -> dict[str, Any]:
    return {"user": uid, "group": gid, "extra_groups": []}


@functools.cache
def bwrap_problem(run_as: str | None = None) -> str | None:
    """Why bubblewrap cannot sandbox a kernel here (None when it can): tried once per process."""
    bwrap = shutil.which("bwrap")
    if bwrap is None:
        return "bubblewrap is not installed (Debian/Ubuntu: apt-get install bubblewrap)"
    launch: dict[str, Any] = {}
    if run_as is not None:
        launch = _as_user(*user_ids(run_as))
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
            **_as_user(*user_ids(run_as)),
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


# ---- users, limits, leftovers ----------------------------------------------------------------------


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


# ---- the kernel's environment ----------------------------------------------------------------------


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


# ---- bubblewrap ------------------------------------------------------------------------------------


def python_dirs() -> list[Path]:
    """What the kernel's interpreter needs to see: its prefixes and site-packages folders."""
    dirs = [sys.prefix, sys.base_prefix, sys.exec_prefix, sys.base_exec_prefix]
    dirs += site.getsitepackages()
    if site.ENABLE_USER_SITE and site.getusersitepackages():
        dirs.append(site.getusersitepackages())
    dirs.append(str(Path(sys.executable).resolve().parent))
    return [Path(d).resolve() for d in dict.fromkeys(dirs) if Path(d).is_dir()]


def _inside(path: Path, folder: Path) -> bool:
    return path == folder or folder in path.parents


def bwrap_arguments(
    scratch: Path,
    workdir: Path,
    private: Iterable[Path],
    readonly: Iterable[Path],
    unseen: Iterable[Path],
    env: Mapping[str, str],
    disk: int | None = None,
    apart: Mapping[Path, int] | None = None,
) -> list[str]:
    """bubblewrap's command line (up to and including `--`) for a kernel that sees only the system,
    the Python environment and its grading's folder `scratch`.

    The kernel writes only to tmpfs mounts of its own, each holding at most `disk` bytes (a
    memory cgroup counts their pages too): `scratch` itself, with the `private` folders made in
    it (its working copy, home, temporary folder, the probes' files, its sockets), `/tmp` and
    `/dev/shm`. The folders `apart` are tmpfs mounts of their own, of the sizes given (the probes'
    files: a submission that fills its folder does not stop the grader writing the next probe's
    inputs). Filling one fails with ENOSPC in the kernel; the grading goes on, and the mounts
    vanish with the sandbox. The `readonly` folders (the kernel-side package, the connection
    files) are the grader's, bound into `scratch` read-only. Everything else, the sandbox's own
    root and `/dev` included, is read-only.

    `unseen` folders (the checkout, the grader's package, homes, a batch's folders) are covered by
    an empty read-only tmpfs wherever they lie inside something the kernel sees: a grader installed
    into site-packages, a checkout under /usr. Mounts are made parents first, so that a Python
    environment inside a hidden folder (a checkout's .venv) is bound back over its cover.
    """
    sized = ["--size", str(disk)] if disk else []
    args = ["bwrap", "--unshare-all", "--die-with-parent", "--new-session", "--cap-drop", "ALL"]
    args += ["--uid", str(SANDBOX_UID), "--gid", str(SANDBOX_UID)]
    covers: list[str] = []  # tmpfs mounts that only hide: read-only once made
    for top in ("/bin", "/sbin", "/lib", "/lib32", "/lib64", "/libx32"):
        if os.path.islink(top):
            args += ["--symlink", os.readlink(top), top]
        elif os.path.isdir(top):
            args += ["--ro-bind", top, top]
    args += ["--ro-bind", "/usr", "/usr", "--ro-bind", "/etc", "/etc"]
    for secret in ETC_SECRETS:
        path = Path("/etc") / secret
        if path.is_dir():
            args += ["--tmpfs", str(path)]
            covers.append(str(path))
        elif path.exists():
            args += ["--ro-bind", "/dev/null", str(path)]
    args += ["--ro-bind-try", "/sys/devices/system/cpu", "/sys/devices/system/cpu"]
    args += ["--proc", "/proc", "--dev", "/dev", *sized, "--tmpfs", "/dev/shm"]
    args += [*sized, "--tmpfs", "/tmp"]
    # (depth, order, arguments): parents before children, and at one path a cover before a bind.
    mounts: list[tuple[int, int, list[str]]] = []
    seen = python_dirs()
    for folder in seen:
        mounts.append((len(folder.parts), 1, ["--ro-bind", str(folder), str(folder)]))
    visible = [*seen, Path("/usr"), Path("/etc")]
    for folder in {Path(h).resolve() for h in unseen}:
        if folder.exists() and any(_inside(folder, v) for v in visible):
            mounts.append((len(folder.parts), 0, ["--tmpfs", str(folder)]))
            covers.append(str(folder))
    scratch = scratch.resolve()
    mounts.append((len(scratch.parts), 1, [*sized, "--tmpfs", str(scratch)]))
    for folder in private:
        folder = folder.resolve()
        mounts.append((len(folder.parts), 2, ["--dir", str(folder)]))
    for folder, size in (apart or {}).items():
        folder = folder.resolve()
        mounts.append((len(folder.parts), 2, ["--size", str(size), "--tmpfs", str(folder)]))
    for folder in readonly:
        folder = folder.resolve()
        mounts.append((len(folder.parts), 2, ["--ro-bind", str(folder), str(folder)]))
    for _, _, mount in sorted(mounts, key=lambda m: (m[0], m[1])):
        args += mount
    for read_only in [*covers, "/dev", "/"]:
        args += ["--remount-ro", read_only]
    args += ["--clearenv"]
    for key, value in env.items():
        args += ["--setenv", key, value]
    return [*args, "--chdir", str(workdir.resolve()), "--"]


def sandbox_view(init: int, path: Path) -> Path:
    """Where the grader reaches `path` of the sandbox whose first process is `init`: through that
    process's root, since the sandbox's own folders are mounts no one else sees."""
    return Path(f"/proc/{init}/root") / path.relative_to("/")


def default_unseen() -> list[Path]:
    """What no kernel may see, whatever the grading: the grader's package and the checkout around
    it, and the grader user's home."""
    unseen = [GRADER_PACKAGE, Path.home()]
    if (GRADER_PACKAGE.parent / "pyproject.toml").is_file():  # a checkout, not site-packages
        unseen.append(GRADER_PACKAGE.parent)
    return unseen


class PromptKernelClient(AsyncKernelClient):
    """jupyter_client's client, but ready as soon as the kernel has answered.

    jupyter_client's `wait_for_ready` ends by reading IOPub until it has been silent for 0.2 s: a
    fifth of a second of idle kernel in every grading's start. Here what IOPub already holds is
    drained, without waiting for more: nbclient reads only the messages of its own requests.
    """

    async def wait_for_ready(self, timeout: float | None = None) -> None:  # type: ignore[override]
        deadline = time.monotonic() + (math.inf if timeout is None else timeout)
        while True:
            self.kernel_info()
            try:
                reply = await self.shell_channel.get_msg(timeout=1)
            except queue.Empty:
                reply = None
            if reply is not None and reply["msg_type"] == "kernel_info_reply":
                try:  # IOPub connected too? (its status messages of this request arrive)
                    await self.iopub_channel.get_msg(timeout=0.2)
                except queue.Empty:
                    pass
                else:
                    self._handle_kernel_info_reply(reply)
                    break
            if not await self._async_is_alive():
                raise RuntimeError("Kernel died before replying to kernel_info")
            if time.monotonic() > deadline:
                raise RuntimeError(f"Kernel didn't respond in {timeout:g} seconds")
        while True:
            try:
                await self.iopub_channel.get_msg(timeout=0)
            except queue.Empty:
                return


class SandboxedKernelManager(AsyncKernelManager):
    """A kernel manager that starts the kernel inside the grading's sandbox.

    `sandbox_argv` (bubblewrap's command line) is put before the kernel's command; interrupts then
    travel as messages on the control channel (a signal would reach bubblewrap, not the kernel).
    The kernel's sockets are in the sandbox's own folder: once it has started, the grader's client
    reaches them through the sandbox's first process (`sandbox_init`, from bubblewrap's
    --info-fd). The connection file is handed to the kernel's user when it runs as another one.
    """

    sandbox_argv = List(Unicode(), help="command line the kernel's command is wrapped in").tag(
        config=True
    )
    interrupt_by_message = Bool(False, help="interrupt through the control channel").tag(
        config=True
    )
    kernel_uid = Integer(-1, help="uid the kernel runs as (-1: the grader's own)").tag(config=True)
    kernel_gid = Integer(-1, help="gid the kernel runs as").tag(config=True)
    zygote = Unicode("", help="a zygote's socket: the kernel is forked from it").tag(config=True)
    kernel_env = Dict(help="the kernel's environment, for a zygote's kernel").tag(config=True)
    kernel_cwd = Unicode("", help="the kernel's working directory, for a zygote's").tag(config=True)
    cgroup_procs = List(Unicode(), help="the grading's cgroup, for a zygote's kernel").tag(
        config=True
    )
    kernel_rlimits = Dict(help="rlimits (resource number: value), for a zygote's kernel").tag(
        config=True
    )
    client_class = DottedObjectName("grader.execution.sandbox.PromptKernelClient")
    client_factory = Type(PromptKernelClient, klass=AsyncKernelClient)
    sandbox_init = 0  # the sandbox's first process, once started (0: not sandboxed)

    async def _async_wait(self, pollinterval: float = 0.1) -> None:
        """After a kill, jupyter_client looks every 0.1 s whether the kernel is gone: at least a
        tenth of a second at the end of every grading. A killed kernel is gone within milliseconds."""
        await super()._async_wait(pollinterval=min(pollinterval, 0.01))

    async def _async_pre_start_kernel(self, **kw: Any) -> tuple[list[str], dict[str, Any]]:
        cmd, kw = await super()._async_pre_start_kernel(**kw)
        if self.kernel_uid >= 0:
            os.chown(self.connection_file, self.kernel_uid, self.kernel_gid)
        if self.interrupt_by_message and self.kernel_spec is not None:
            self.kernel_spec.interrupt_mode = "message"
        cmd = [PYTHON if arg == sys.executable else arg for arg in cmd]
        return cmd, kw

    async def _async_launch_kernel(self, kernel_cmd: list[str], **kw: Any) -> None:
        """Under bubblewrap: with a zygote, bubblewrap builds the sandbox around a placeholder and
        the zygote forks the kernel into it; when the zygote cannot, or without one, the kernel
        starts afresh in a sandbox of its own. Either way the client then connects through the
        sandbox's first process."""
        if not self.sandbox_argv:
            await super()._async_launch_kernel(kernel_cmd, **kw)
            return
        if self.zygote:
            try:
                await self._launch_from_zygote(kernel_cmd, **kw)
                return
            except Exception as error:  # noqa: BLE001 - any failure: the fresh start below
                why = f"{type(error).__name__}: {error}"
                print(f"grader: a kernel starts afresh: {why}", file=sys.stderr)
                if self.provisioner is not None and self.provisioner.has_process:
                    await self.provisioner.kill()
                    await self.provisioner.wait()
        info, init = await self._launch_sandboxed(kernel_cmd, **kw)
        self._connect_through(info, init)

    async def _launch_sandboxed(self, command: list[str], **kw: Any) -> tuple[dict, int]:
        """bubblewrap running `command` in the sandbox; the connection info, and the PID of the
        sandbox's first process."""
        assert self.provisioner is not None
        read, write = os.pipe()
        try:
            bwrap, *rest = self.sandbox_argv
            argv = [bwrap, "--info-fd", str(write), *rest, *command]
            info = await self.provisioner.launch_kernel(argv, pass_fds=(write,), **kw)
            os.close(write)
            write = -1
            init = json.loads(await asyncio.to_thread(_read_all, read))["child-pid"]
        finally:
            os.close(read)
            if write >= 0:
                os.close(write)
        return info, int(init)

    def _connect_through(self, info: dict, init: int) -> None:
        """Take the launch's connection info, then point this manager's client at the sockets as
        the grader reaches them: inside the sandbox whose first process is `init`."""
        self._reconcile_connection_info(info)
        self.sandbox_init = init
        self.ip = str(sandbox_view(init, Path(self.ip)))

    async def _launch_from_zygote(self, kernel_cmd: list[str], **kw: Any) -> None:
        from grader.execution import zygote

        if kernel_cmd[1:3] != ["-m", "ipykernel_launcher"]:
            raise zygote.ZygoteError(f"not an ipykernel command: {kernel_cmd}")
        info, init = await self._launch_sandboxed(zygote.placeholder_command(), **kw)
        target = await asyncio.to_thread(zygote.placeholder_of, init)
        await asyncio.to_thread(
            zygote.spawn,
            self.zygote,
            target,
            kernel_cmd[3:],
            self.kernel_env,
            self.kernel_cwd,
            list(self.cgroup_procs),
            {int(k): int(v) for k, v in self.kernel_rlimits.items()},
        )
        self._connect_through(info, init)


def _read_all(fd: int) -> bytes:
    data = b""
    while chunk := os.read(fd, 4096):
        data += chunk
    return data
