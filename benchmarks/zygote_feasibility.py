"""Issue 11 part 2's feasibility probe (not used by the grader): can a kernel start from a parent
that has imported ipykernel, torch, torch._dynamo, gymnasium, numpy and matplotlib once, and still
run inside a fresh bubblewrap sandbox of its own? And what would that save per submission?

bwrap cannot be applied to a running process, but it can build the sandbox around a placeholder
(`sleep`): its namespaces (mount, PID, network, IPC, UTS, cgroup, and the user namespace that maps
the sandbox's uid) can then be entered with setns(2) by a process forked from the preloaded parent.
The order matters: the mount namespace is owned by bwrap's first user namespace, so it (and the
others) are entered while still in the grader's user namespace, and the sandbox's own user namespace
last; the namespace files are opened before, since /proc changes with the mount namespace. A second
fork puts the kernel inside the PID namespace. setns(user) gives every capability in that namespace:
they are dropped (bounding set, then effective, permitted, inheritable) and no_new_privs set, as
bwrap's --cap-drop ALL does.

This script forks three such children, one sandbox each, and prints what each sees (its PID, uid,
capabilities, the root directory, whether the grader's checkout, the home, the network or the other
sandboxes are visible) and the CPU it spent on an optimiser step that a fresh kernel would pay
imports for. It asserts nothing; it runs as root on a machine with bwrap.

Run: .venv/bin/python benchmarks/zygote_feasibility.py
"""

from __future__ import annotations

import ctypes
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
PRELOAD = "ipykernel.kernelapp, ipykernel.ipkernel, torch, torch._dynamo, gymnasium, numpy"
NAMESPACES = {  # entered in this order: the sandbox's user namespace last
    "mnt": 0x00020000,
    "ipc": 0x08000000,
    "net": 0x40000000,
    "uts": 0x04000000,
    "cgroup": 0x02000000,
    "pid": 0x20000000,
    "user": 0x10000000,
}
PR_SET_NO_NEW_PRIVS, PR_CAPBSET_DROP = 38, 24
LIBC = ctypes.CDLL(None, use_errno=True)


def _cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def _check(result: int, what: str) -> None:
    if result != 0:
        raise OSError(ctypes.get_errno(), what)


class _CapHeader(ctypes.Structure):
    _fields_ = [("version", ctypes.c_uint32), ("pid", ctypes.c_int)]


class _CapData(ctypes.Structure):
    _fields_ = [("effective", ctypes.c_uint32), ("permitted", ctypes.c_uint32),
                ("inheritable", ctypes.c_uint32)]  # fmt: skip


def drop_capabilities() -> None:
    last = int(Path("/proc/sys/kernel/cap_last_cap").read_text())
    for cap in range(last + 1):
        _check(LIBC.prctl(PR_CAPBSET_DROP, cap, 0, 0, 0), f"drop capability {cap}")
    header, data = _CapHeader(0x20080522, 0), (_CapData * 2)()  # _LINUX_CAPABILITY_VERSION_3
    _check(LIBC.capset(ctypes.byref(header), data), "capset")
    _check(LIBC.prctl(PR_SET_NO_NEW_PRIVS, 1, 0, 0, 0), "no_new_privs")


def sandbox(scratch: Path) -> tuple[subprocess.Popen[bytes], int]:
    """A bwrap sandbox as the grader builds it, around a placeholder; its placeholder's PID."""
    from grader.execution.sandbox import bwrap_arguments, default_hidden, kernel_environment

    env = kernel_environment(dict(os.environ), {"HOME": str(scratch / "home")}, "bwrap")
    argv = bwrap_arguments(scratch, scratch / "work", [], default_hidden(), env)
    read, write = os.pipe()
    argv = [argv[0], "--info-fd", str(write), *argv[1:], "sleep", "600"]
    placeholder = subprocess.Popen(argv, pass_fds=[write])
    os.close(write)
    raw = b""
    while chunk := os.read(read, 4096):
        raw += chunk
    os.close(read)
    init = json.loads(raw)["child-pid"]  # bwrap's init, PID 1 inside; the placeholder is its child
    for _ in range(100):
        children = Path(f"/proc/{init}/task/{init}/children").read_text().split()
        if children:
            return placeholder, int(children[0])
        time.sleep(0.01)
    raise RuntimeError("the placeholder did not start")


def enter_and_run(target: int, scratch: Path, others: list[Path], report: int) -> None:
    """In a forked child: enter the sandbox of `target`, fork into its PID namespace, drop every
    capability, and report what the grandchild sees there. Never returns."""
    try:
        for fd in range(3, 1024):  # nothing of the grader's open files goes in
            if fd != report:
                try:
                    os.close(fd)
                except OSError:
                    pass
        files = {kind: os.open(f"/proc/{target}/ns/{kind}", os.O_RDONLY) for kind in NAMESPACES}
        for kind, flag in NAMESPACES.items():
            _check(LIBC.setns(files[kind], flag), f"setns {kind}")
            os.close(files[kind])
        if os.fork() != 0:
            os._exit(0)  # the grandchild is reparented to the sandbox's init
        os.setsid()
        drop_capabilities()
        os.chdir(scratch / "work")
        started = _cpu()
        import torch

        model = torch.nn.Linear(4, 4)
        optimiser = torch.optim.Adam(model.parameters())
        optimiser.zero_grad()
        model(torch.zeros(1, 4)).sum().backward()
        optimiser.step()
        status = Path("/proc/self/status").read_text().splitlines()
        seen: dict[str, Any] = {
            "pid": os.getpid(),
            "uid": os.getuid(),
            "capabilities": [line.split()[1] for line in status if line.startswith("Cap")],
            "root": sorted(os.listdir("/")),
            "checkout visible": (ROOT / "grader").exists(),
            "home": sorted(os.listdir(Path.home())) if Path.home().is_dir() else None,
            "network interfaces": sorted(os.listdir("/sys/class/net"))
            if Path("/sys/class/net").is_dir()
            else None,
            "other sandboxes visible": [str(o) for o in others if o.exists()],
            "optimiser step CPU-s": round(_cpu() - started, 3),
        }
        os.write(report, json.dumps(seen).encode())
        os._exit(0)
    except BaseException as error:  # noqa: BLE001 - reported to the parent, whatever it is
        os.write(report, json.dumps({"error": repr(error)}).encode())
        os._exit(1)


def main() -> None:
    started = _cpu()
    exec(f"import {PRELOAD}")
    import matplotlib.pyplot  # noqa: F401

    preload = _cpu() - started
    print(f"the parent's preload ({PRELOAD}, matplotlib.pyplot): {preload:.2f} CPU-s, once")
    sys.path.insert(0, str(ROOT))  # only to build bwrap's arguments as the grader does
    with tempfile.TemporaryDirectory(prefix="zygote-probe-") as tmp:
        scratches = [Path(tmp, f"s{i}").resolve() for i in range(3)]
        for scratch in scratches:
            for sub in ("work", "home"):
                (scratch / sub).mkdir(parents=True)
        for scratch in scratches:
            placeholder, target = sandbox(scratch)
            read, write = os.pipe()
            forked_at = _cpu()
            child = os.fork()
            if child == 0:
                os.close(read)
                enter_and_run(target, scratch, [s for s in scratches if s != scratch], write)
            os.close(write)
            os.waitpid(child, 0)
            raw = b""
            while chunk := os.read(read, 65536):
                raw += chunk
            os.close(read)
            placeholder.kill()
            placeholder.wait()
            print(f"sandbox {scratch.name}: {raw.decode()}")
            print(f"  parent's CPU for the fork: {_cpu() - forked_at:.3f} s")
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    print(
        f"children's CPU, all three (bwrap and the intermediates): "
        f"{children.ru_utime + children.ru_stime:.2f} s; a fresh kernel would import "
        f"{preload:.2f} CPU-s of that preload each"
    )


if __name__ == "__main__":
    main()
