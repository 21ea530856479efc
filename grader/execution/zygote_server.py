"""The zygote: a parent that has imported a kernel's heavy modules once, and forks kernels into
sandboxes that bubblewrap has built.

Run by the grader, as root, as a script (`python zygote_server.py SOCKET MODULE...`): it imports
nothing of the grader, so its memory, which every kernel it forks inherits, holds ipykernel, the
lab's libraries (torch, gymnasium, numpy) and nothing else: no answer, no reference, no verdict. It
runs no submission's code and starts no Python thread (a fork copies only the calling thread: a lock held
by another would stay locked in the kernel forever).

bubblewrap cannot be applied to a running process, but it can build the sandbox around a
placeholder. For each request ("start this kernel in the sandbox whose placeholder is PID p") the
zygote forks; the child joins the grading's cgroup, enters the placeholder's namespaces with setns(2): mount, IPC, network, UTS,
cgroup and PID while still in the grader's user namespace (which owns the sandbox's mount
namespace), the sandbox's own user namespace last. It forks again, so that the kernel is inside the
PID namespace (and dies with the sandbox), and reports the kernel's PID. The kernel drops every
capability and sets no_new_privs (what bubblewrap's `--cap-drop ALL` does), leaves the zygote's
session, closes every file the zygote had open (a directory descriptor from outside would be a way
out of the mount namespace), takes the kernel's environment, working directory, memory limit and
command line, and runs ipykernel as `python -m ipykernel_launcher` would.

What a fork cannot give as a fresh process would: the hash seed is the zygote's (numpy's global
random state is seeded afresh; Python's `random` reseeds itself after a fork), and modules
imported by the zygote read their environment variables when it imported them: it is started with
the kernels' environment for that reason.

Requests and replies are one JSON line each on a Unix socket in a folder only the grader can
reach. The zygote ends when the grader that started it does.
"""

from __future__ import annotations

import atexit
import ctypes
import importlib
import json
import os
import resource
import runpy
import select
import signal
import socket
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

# Entered in this order: the sandbox's user namespace last (see above).
NAMESPACES = {
    "mnt": 0x00020000,
    "ipc": 0x08000000,
    "net": 0x40000000,
    "uts": 0x04000000,
    "cgroup": 0x02000000,
    "pid": 0x20000000,
    "user": 0x10000000,
}
PR_SET_PDEATHSIG, PR_SET_DUMPABLE, PR_CAPBSET_DROP = 1, 4, 24
PR_SET_NO_NEW_PRIVS, PR_SET_CHILD_SUBREAPER = 38, 36
CAPABILITY_VERSION_3 = 0x20080522
REQUEST_TIMEOUT = 30.0  # seconds a client has to send its request
KERNEL_READY_TIMEOUT = 30.0  # seconds a kernel has to be in its sandbox and ready to run ipykernel
READY = "ready"  # the zygote's first line on stdout, once it serves
LIBC = ctypes.CDLL(None, use_errno=True)


class _CapHeader(ctypes.Structure):
    _fields_ = [("version", ctypes.c_uint32), ("pid", ctypes.c_int)]


class _CapData(ctypes.Structure):
    _fields_ = [
        ("effective", ctypes.c_uint32),
        ("permitted", ctypes.c_uint32),
        ("inheritable", ctypes.c_uint32),
    ]


def _check(result: int, what: str) -> None:
    if result != 0:
        errno = ctypes.get_errno()
        raise OSError(errno, f"{what}: {os.strerror(errno)}")


def drop_capabilities() -> None:
    """Every capability out of the bounding, effective, permitted and inheritable sets, and
    no_new_privs: nothing can be gained back, not even by running a setuid program."""
    last = int(Path("/proc/sys/kernel/cap_last_cap").read_text())
    for capability in range(last + 1):
        _check(LIBC.prctl(PR_CAPBSET_DROP, capability, 0, 0, 0), f"drop capability {capability}")
    header, data = _CapHeader(CAPABILITY_VERSION_3, 0), (_CapData * 2)()
    _check(LIBC.capset(ctypes.byref(header), data), "capset")
    _check(LIBC.prctl(PR_SET_NO_NEW_PRIVS, 1, 0, 0, 0), "no_new_privs")


def _close_open_files(keep: int) -> None:
    """Close every descriptor but 0, 1, 2 and `keep`."""
    for name in os.listdir("/proc/self/fd"):
        fd = int(name)
        if fd > 2 and fd != keep:
            try:
                os.close(fd)
            except OSError:  # the descriptor of the listing itself, gone already
                pass


def _become_kernel(request: dict[str, Any], report: int) -> None:
    """In the kernel (inside the sandbox's namespaces): drop privileges, take the kernel's world,
    tell the zygote all went well by closing `report`, and run ipykernel. Never returns."""
    os.setsid()
    drop_capabilities()
    _check(LIBC.prctl(PR_SET_DUMPABLE, 1, 0, 0, 0), "dumpable")  # as a fresh process is
    for kind, value in request.get("rlimits", {}).items():  # as the grader's own kernels get
        resource.setrlimit(int(kind), (int(value), int(value)))
    os.chdir(request["cwd"])
    null = os.open("/dev/null", os.O_RDWR)
    for fd in (0, 1, 2):
        os.dup2(null, fd)
    os.close(null)
    for number in (signal.SIGTERM, signal.SIGCHLD, signal.SIGHUP, signal.SIGPIPE):
        signal.signal(number, signal.SIG_DFL if number != signal.SIGPIPE else signal.SIG_IGN)
    signal.signal(signal.SIGINT, signal.default_int_handler)
    env = {**request["env"], "PWD": os.getcwd()}  # (bubblewrap's --chdir sets PWD too)
    os.environ.clear()
    os.environ.update(env)
    # sys.path as `python -m ipykernel_launcher` with this environment has it: the working
    # directory, then PYTHONPATH, then the interpreter's own (the zygote's, its script's folder
    # taken out at start).
    extra = [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p]
    sys.path[:] = [os.getcwd(), *extra, *BASE_PATH]
    tempfile.tempdir = None  # found again from TMPDIR
    if "numpy" in sys.modules:
        sys.modules["numpy"].random.seed()  # a fresh process seeds it from the OS
    sys.argv = ["ipykernel_launcher", *request["args"]]
    os.close(report)  # all is well: the zygote's read ends
    status = 0
    try:
        runpy.run_module("ipykernel_launcher", run_name="__main__", alter_sys=True)
    except SystemExit as stop:
        status = stop.code if isinstance(stop.code, int) else 0 if stop.code is None else 1
    except BaseException:  # noqa: BLE001 - a kernel that fails exits as Python would
        status = 1
    atexit._run_exitfuncs()
    os._exit(status)


def _enter(request: dict[str, Any], report: int) -> None:
    """In the zygote's child: enter the sandbox, fork the kernel into its PID namespace, report
    the kernel's PID. Never returns."""
    try:
        _close_open_files(keep=report)
        # Into the grading's cgroup first, while its folders can still be named (the sandbox's
        # mount namespace has no /sys/fs/cgroup): the kernel forked below starts inside it.
        pid = str(os.getpid()).encode()
        for procs in request.get("cgroup_procs", []):
            fd = os.open(procs, os.O_WRONLY)
            try:
                os.write(fd, pid)
            finally:
                os.close(fd)
        target = int(request["target"])
        files = {kind: os.open(f"/proc/{target}/ns/{kind}", os.O_RDONLY) for kind in NAMESPACES}
        for kind, flag in NAMESPACES.items():
            _check(LIBC.setns(files[kind], flag), f"setns {kind}")
            os.close(files[kind])
        kernel = os.fork()
        if kernel == 0:
            try:
                _become_kernel(request, report)
            except BaseException as error:  # noqa: BLE001 - reported, whatever it is
                os.write(report, f"error {type(error).__name__}: {error}\n".encode())
            os._exit(1)
        os.write(report, f"pid {kernel}\n".encode())
        os._exit(0)
    except BaseException as error:  # noqa: BLE001 - reported, whatever it is
        os.write(report, f"error {type(error).__name__}: {error}\n".encode())
        os._exit(1)


def fork_kernel(request: dict[str, Any], listener: socket.socket, client: socket.socket) -> dict:
    """Start one kernel; its PID as the grader sees it, or why it could not be started."""
    read, write = os.pipe()
    child = os.fork()
    if child == 0:
        os.close(read)
        listener.close()  # closed as objects first: closing their descriptors under them
        client.close()  # would let a later close hit whatever reused the number
        _enter(request, write)
    os.close(write)
    lines = b""
    deadline = time.monotonic() + KERNEL_READY_TIMEOUT
    while (left := deadline - time.monotonic()) > 0 and select.select([read], [], [], left)[0]:
        chunk = os.read(read, 4096)  # b"" once the child and the kernel have closed it
        if not chunk:
            break
        lines += chunk
    else:
        lines += b"error the kernel did not start in time\n"
        os.kill(child, signal.SIGKILL)
    os.close(read)
    os.waitpid(child, 0)
    pid, errors = None, []
    for line in lines.decode(errors="replace").splitlines():
        kind, _, rest = line.partition(" ")
        if kind == "pid":
            pid = int(rest)
        else:
            errors.append(rest)
    if errors or pid is None:
        if pid is not None:
            try:
                os.kill(pid, signal.SIGKILL)
            except OSError:
                pass
        return {"error": "; ".join(errors) or "the kernel was not started"}
    return {"pid": pid}


def _reap() -> None:
    """Collect the kernels that have ended: they are the zygote's children once the child that
    forked them has gone (it is their subreaper), and would stay zombies otherwise."""
    while True:
        try:
            pid, _ = os.waitpid(-1, os.WNOHANG)
        except ChildProcessError:
            return
        if pid == 0:
            return


def serve(path: str) -> None:
    listener = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    listener.bind(path)
    listener.listen(8)
    listener.settimeout(1.0)
    print(READY, flush=True)
    while True:
        _reap()
        try:
            client, _ = listener.accept()
        except TimeoutError:
            continue
        client.setblocking(True)
        with client:
            client.settimeout(REQUEST_TIMEOUT)
            try:
                line = client.makefile("rb").readline()
                reply = fork_kernel(json.loads(line), listener, client)
            except (OSError, ValueError, KeyError) as error:
                reply = {"error": f"{type(error).__name__}: {error}"}
            try:
                client.sendall(json.dumps(reply).encode() + b"\n")
            except OSError:
                pass


def main(argv: list[str]) -> None:
    _check(LIBC.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0), "parent-death signal")
    _check(LIBC.prctl(PR_SET_CHILD_SUBREAPER, 1, 0, 0, 0), "subreaper")
    # Not dumpable: no process of the grader's uid may ptrace it or read its memory (a kernel
    # could not name it anyway, from inside its PID namespace).
    _check(LIBC.prctl(PR_SET_DUMPABLE, 0, 0, 0, 0), "not dumpable")
    path, *modules = argv
    for module in modules:
        importlib.import_module(module)
    # (Native thread pools may run: OpenBLAS's, started by numpy, stops and restarts around a
    # fork by itself, through pthread_atfork.)
    if threading.active_count() != 1:
        names = [thread.name for thread in threading.enumerate()]
        raise SystemExit(f"the preload started Python threads ({names}): no fork would be safe")
    serve(path)


BASE_PATH = sys.path[1:]  # the interpreter's own, without this script's folder
sys.path[:] = BASE_PATH

if __name__ == "__main__":
    main(sys.argv[1:])
