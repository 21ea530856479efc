"""One resource boundary per grading, around everything its submission starts: a cgroup with a
memory limit (page cache and tmpfs pages counted, no swap), a process limit and a CPU limit, whose
own counters say what the grading used; where no cgroup can be had, per-process rlimits.

Where the controllers are (each on its own, as a machine may mix them):

- cgroup v2, the unified hierarchy of current distributions: one folder per grading, under a
  parent the grader may use: its own cgroup when it is the hierarchy's root (a container), a cgroup
  delegated to it that holds only its own processes (`systemd-run --user --scope -p Delegate=yes`,
  or a batch's: `prepare_parent` moves the batch into a leaf once and hands the parent on to its
  workers in `GRADER_CGROUP_PARENT`), or, for root, a folder of its own at the top;
- cgroup v1 (older machines, and this kit's development machines): one folder per grading in each
  controller's hierarchy, under the grader's own cgroup there, root only.

Everything the grading starts joins the folders before it runs anything (`Boundary.preexec`, in
the child between fork and exec, before it drops to the kernel's user; or, where that is all there
is to do, a shell that joins them and then becomes the command, `Boundary.joining_prefix`; a
zygote's kernel joins in the zygote, before it enters its sandbox), so no child escapes by forking
early. When the grading ends, whatever is left in it is killed and the folders are removed.

Without a cgroup (a normal user on a machine that delegates none) the limits are rlimits, which
hold per process: the address space (RLIMIT_AS), the user's processes (RLIMIT_NPROC, counted from
what the user runs when the grading starts) and a file's size (RLIMIT_FSIZE). The report says which
held (`execution.limits`).

The cgroup interface is a handful of files per controller; it is written here by hand because no
library handles both versions: cgroupspy and cgroup-utils know v1 only, libcgroup's Python
bindings are unmaintained since 2019, and systemd-run needs a running systemd (and costs a process
start per grading).
"""

from __future__ import annotations

import contextlib
import os
import resource
import signal
import time
import uuid
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

from grader.model.results import HeldBy, HeldLimits, Usage

PARENT_VARIABLE = "GRADER_CGROUP_PARENT"  # a batch's v2 parent, for the gradings of its workers
CGROUP_ROOT = Path("/sys/fs/cgroup")
CPU_PERIOD_US = 100_000  # the CPU limit's period: `cpus` CPUs' worth of every 0.1 s
TOP_LEVEL = "grader.slice"  # root's own parent at the top of a v2 hierarchy, when none is given
KILL_ROUNDS = 200  # rounds of SIGKILL over a v1 folder's processes (a fork loop refills it)
REMOVE_TIMEOUT = 10.0  # seconds for the killed processes to leave the folder
# `sh -c JOIN_THEN_EXEC join PROCS... -- COMMAND...`: the shell writes its PID into each cgroup
# folder's process list, then becomes COMMAND (exit status 126, COMMAND never run, when it cannot)
JOIN_THEN_EXEC = (
    'while [ "$1" != -- ]; do echo $$ > "$1" || exit 126; shift; done; shift; exec "$@"'
)


@dataclass(frozen=True)
class ResourceLimits:
    """What one grading may use, all that it starts together (None: no limit)."""

    memory: int | None = None  # bytes of memory, page cache and tmpfs included, no swap
    processes: int | None = None  # processes (and threads) at once
    cpus: float | None = None  # CPUs' worth of time
    disk: int | None = None  # bytes the working folder may hold


@dataclass(frozen=True)
class Events:
    """How often a limit stopped something, so far."""

    oom_kills: int = 0  # processes the memory limit killed
    memory_full: int = 0  # times the memory limit was reached
    processes_refused: int = 0  # forks the process limit refused


# ---- where the controllers are -------------------------------------------------------------------


@dataclass(frozen=True)
class Hierarchy:
    """A mounted cgroup hierarchy: v2 (`controllers` those it has) or a v1 one."""

    version: int
    mount: Path
    controllers: frozenset[str]
    own: Path  # the grader's own cgroup in it, as a folder under `mount`


def _mounts() -> list[tuple[str, Path, set[str]]]:
    """(filesystem type, mount point, options) of the cgroup mounts this process sees."""
    found = []
    try:
        lines = Path("/proc/self/mountinfo").read_text().splitlines()
    except OSError:
        return []
    for line in lines:
        before, _, after = line.partition(" - ")
        parts, rest = before.split(), after.split()
        if len(parts) < 5 or len(rest) < 3 or rest[0] not in ("cgroup", "cgroup2"):
            continue
        found.append((rest[0], Path(parts[4]), set(rest[2].split(","))))
    return found


def _own_paths() -> dict[str, str]:
    """The grader's cgroup in each hierarchy, by controller ("" for v2's unified one)."""
    own: dict[str, str] = {}
    try:
        lines = Path("/proc/self/cgroup").read_text().splitlines()
    except OSError:
        return own
    for line in lines:
        _, controllers, path = line.split(":", 2)
        for controller in controllers.split(",") if controllers else [""]:
            own[controller.removeprefix("name=")] = path
    return own


V1_CONTROLLERS = ("memory", "pids", "cpu", "cpuacct")


def hierarchies() -> list[Hierarchy]:
    """The hierarchies that hold the controllers a grading uses."""
    own = _own_paths()
    found = []
    for kind, mount, options in _mounts():
        if kind == "cgroup2":
            path = own.get("")
            if path is None:
                continue
            folder = mount / path.lstrip("/")
            try:
                controllers = frozenset((mount / "cgroup.controllers").read_text().split())
            except OSError:
                continue
            found.append(Hierarchy(2, mount, controllers, folder))
        else:
            controllers = frozenset(c for c in V1_CONTROLLERS if c in options)
            if controllers:
                path = own.get(sorted(controllers)[0], "/")
                found.append(Hierarchy(1, mount, controllers, mount / path.lstrip("/")))
    return found


# ---- a grading's cgroup --------------------------------------------------------------------------


def _write(path: Path, value: str) -> None:
    path.write_text(value)


def _read_int(path: Path) -> int | None:
    try:
        return _integer(path.read_text())
    except OSError:
        return None


def _integer(text: str) -> int | None:
    text = text.strip()
    return int(text) if text.isdigit() else None


def _read_keyed(path: Path, key: str) -> int:
    """`key N` from a flat keyed file (memory.events, pids.events, memory.oom_control)."""
    try:
        return _keyed(path.read_text(), key)
    except OSError:
        return 0


def _keyed(text: str, key: str) -> int:
    for line in text.splitlines():
        name, _, value = line.partition(" ")
        if name == key and value.strip().isdigit():
            return int(value)
    return 0


@dataclass
class _Group:
    """One folder of a grading's cgroup, in one hierarchy."""

    version: int
    folder: Path
    controllers: frozenset[str]


@dataclass
class Boundary:
    """One grading's boundary: its cgroup folders (none under rlimits) and the limits it holds."""

    limits: ResourceLimits
    held: HeldLimits
    groups: list[_Group] = field(default_factory=list)
    _closed: bool = False
    _open: dict[Path, int] = field(default_factory=dict, repr=False)  # counters files: `_counter`

    # -- joining --

    @property
    def procs_files(self) -> list[str]:
        """The files a process writes its PID to, to join the grading (a zygote's kernel)."""
        return [str(g.folder / "cgroup.procs") for g in self.groups]

    def rlimits(self, uid: int, file_size: bool) -> dict[int, int]:
        """The rlimits every process of the grading gets, run as `uid`: with `file_size` (where
        no sized tmpfs holds the disk limit) a file's size; where no cgroup holds, the address
        space (not memory: a CUDA build of torch reserves gigabytes of it, which is why a cgroup
        sets none) and the user's processes (RLIMIT_NPROC counts all of the user's, so the limit
        is what the user runs now and `processes` more)."""
        held = self._held_by_rlimits(file_size)
        limits: dict[int, int] = {}
        if "disk" in held:
            limits[resource.RLIMIT_FSIZE] = held["disk"]
        if "memory" in held:
            limits[resource.RLIMIT_AS] = held["memory"]
        if "processes" in held:
            limits[resource.RLIMIT_NPROC] = _user_tasks(uid) + held["processes"]
        return limits

    def _held_by_rlimits(self, file_size: bool) -> dict[str, int]:
        """The limits that rlimits hold (no cgroup folder, no sized tmpfs does), by name."""
        held = {
            "disk": self.limits.disk if file_size else None,
            "memory": self.limits.memory if self._group("memory") is None else None,
            "processes": self.limits.processes if self._group("pids") is None else None,
        }
        return {name: value for name, value in held.items() if value}

    def joining_prefix(
        self, become: tuple[int, int] | None = None, file_size: bool = True
    ) -> list[str] | None:
        """The start of a command line that joins the cgroup folders, then runs the rest of it
        in the same process (`exec`): what `preexec` does, when that is all it does (no rlimits,
        no other user); None when it is not. Without a preexec_fn, subprocess starts the child
        with vfork instead of a copy of the whole grader (a forked batch worker holds 300 MB):
        the copy, its exec's unmapping and the parent's faults on its own pages after the fork
        cost a batch's worker about 0.02 CPU-s a kernel. The shell writes its own PID (that of
        the program it becomes) before it runs anything else, as `preexec` would."""
        if become is not None or self._held_by_rlimits(file_size):
            return None
        if not self.groups:
            return []
        return ["/bin/sh", "-c", JOIN_THEN_EXEC, "join", *self.procs_files, "--"]

    def preexec(
        self, become: tuple[int, int] | None = None, file_size: bool = True
    ) -> Callable[[], None]:
        """What a child of the grader runs between fork and exec: join the cgroup, set the
        rlimits (see `rlimits`), and then (as root) become the kernel's user `become` (uid,
        gid)."""
        procs = self.procs_files
        rlimits = self.rlimits(os.getuid() if become is None else become[0], file_size)

        def enter() -> None:
            join(procs)
            for kind, value in rlimits.items():
                resource.setrlimit(kind, (value, value))
            if become is not None:
                uid, gid = become
                os.setgroups([])
                os.setgid(gid)
                os.setuid(uid)

        return enter

    # -- reading --

    def _group(self, controller: str) -> _Group | None:
        return next((g for g in self.groups if controller in g.controllers), None)

    def events(self) -> Events:
        """The counters so far (read after every cell: see `_counter`)."""
        memory, pids = self._group("memory"), self._group("pids")
        oom = full = refused = 0
        if memory is not None and memory.version == 2:
            text = self._counter(memory.folder / "memory.events")
            oom, full = _keyed(text, "oom_kill"), _keyed(text, "max")
        elif memory is not None:
            oom = _keyed(self._counter(memory.folder / "memory.oom_control"), "oom_kill")
            full = _integer(self._counter(memory.folder / "memory.failcnt")) or 0
        if pids is not None:
            refused = _keyed(self._counter(pids.folder / "pids.events"), "max")
        return Events(oom, full, refused)

    def _counter(self, path: Path) -> str:
        """A counters file's text ("" when it cannot be read), through a descriptor kept open
        until the boundary closes: a cgroup file is made anew at each read from its start, and
        opening the three a grading reads after every cell cost 0.17 ms a cell (0.005 with one
        read each)."""
        try:
            if self._closed:  # (a last read after the end keeps nothing open)
                return path.read_text()
            if path not in self._open:
                self._open[path] = os.open(path, os.O_RDONLY | os.O_CLOEXEC)
            return os.pread(self._open[path], 4096, 0).decode(errors="replace")
        except OSError:
            return ""

    def usage(self) -> Usage:
        memory, pids = self._group("memory"), self._group("pids")
        peak_memory = peak_processes = None
        cpu_seconds = None
        if memory is not None:
            name = "memory.peak" if memory.version == 2 else "memory.max_usage_in_bytes"
            peak_memory = _read_int(memory.folder / name)
        if pids is not None:
            peak_processes = _read_int(pids.folder / "pids.peak")
        acct = self._group("cpuacct")
        if acct is not None and acct.version == 2:
            cpu_seconds = _read_keyed(acct.folder / "cpu.stat", "usage_usec") / 1e6
        elif acct is not None:
            usage_ns = _read_int(acct.folder / "cpuacct.usage")
            cpu_seconds = None if usage_ns is None else usage_ns / 1e9
        return Usage(peak_memory, peak_processes, cpu_seconds)

    def processes(self) -> list[int]:
        """The PIDs in the grading's cgroup now."""
        pids: set[int] = set()
        for group in self.groups:
            try:
                pids.update(int(p) for p in (group.folder / "cgroup.procs").read_text().split())
            except OSError:
                pass
        return sorted(pids)

    # -- ending --

    def kill(self) -> None:
        """Kill every process of the grading (the kernel, the sandbox, all they started)."""
        for group in self.groups:
            if group.version == 2 and (group.folder / "cgroup.kill").exists():
                with contextlib.suppress(OSError):
                    _write(group.folder / "cgroup.kill", "1")
        for _ in range(KILL_ROUNDS):
            left = self.processes()
            if not left:
                return
            for pid in left:
                with contextlib.suppress(OSError):
                    os.kill(pid, signal.SIGKILL)
            time.sleep(0.005)

    def close(self) -> None:
        """Kill what is left and remove the folders (a folder still busy is left, not raised)."""
        if self._closed:
            return
        self._closed = True
        for fd in self._open.values():
            os.close(fd)
        self._open.clear()
        if not self.groups:
            return
        self.kill()
        deadline = time.monotonic() + REMOVE_TIMEOUT
        for group in self.groups:
            while True:
                try:
                    group.folder.rmdir()
                    break
                except FileNotFoundError:
                    break
                except OSError:  # processes still leaving it
                    if time.monotonic() > deadline:
                        break
                    self.kill()
                    time.sleep(0.01)


def join(procs_files: list[str]) -> None:
    """Move this process into the cgroup folders whose `cgroup.procs` files are given."""
    pid = str(os.getpid()).encode()
    for name in procs_files:
        fd = os.open(name, os.O_WRONLY)
        try:
            os.write(fd, pid)
        finally:
            os.close(fd)


def _user_tasks(uid: int) -> int:
    """How many processes and threads `uid` runs now (RLIMIT_NPROC counts them all)."""
    count = 0
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            status = (entry / "status").read_text()
        except OSError:
            continue
        fields = dict(line.split(":", 1) for line in status.splitlines() if ":" in line)
        if fields.get("Uid", "").split()[:1] == [str(uid)]:
            count += int(fields.get("Threads", "1").strip() or 1)
    return count


# ---- choosing where a grading's cgroup goes ------------------------------------------------------


class NoCgroup(Exception):
    """No cgroup can be had here; the message says why."""


def _writable(folder: Path) -> bool:
    return os.access(folder, os.W_OK) and os.access(folder / "cgroup.procs", os.W_OK)


def _enable(parent: Path, controllers: set[str]) -> None:
    """Enable `controllers` for the children of v2 folder `parent`."""
    enabled = set((parent / "cgroup.subtree_control").read_text().split())
    missing = controllers - enabled
    if missing:
        _write(parent / "cgroup.subtree_control", " ".join(f"+{c}" for c in sorted(missing)))


def _alone_in(folder: Path) -> bool:
    """Whether the only process in `folder` is this one."""
    try:
        procs = (folder / "cgroup.procs").read_text().split()
    except OSError:
        return False
    return procs == [str(os.getpid())]


WANTED = {"memory", "pids", "cpu"}


def _v2_parent(hierarchy: Hierarchy, given: str | None) -> Path:
    """A v2 folder under which a grading's cgroup may be created (`given`, a batch's, else found),
    with the controllers enabled for its children; NoCgroup when there is none."""
    wanted = WANTED & hierarchy.controllers
    if given:
        return Path(given)
    own = hierarchy.own
    if own == hierarchy.mount:  # the hierarchy's root (a container): no process rule applies
        _enable(own, wanted)
        return own
    if _writable(own) and _alone_in(own):  # delegated to this process alone: move into a leaf
        leaf = own / "grader"
        leaf.mkdir(exist_ok=True)
        join([str(leaf / "cgroup.procs")])
        _enable(own, wanted)
        return own
    if os.geteuid() == 0:  # root, in a cgroup shared with others: a parent of its own at the top
        _enable(hierarchy.mount, wanted)
        top = hierarchy.mount / TOP_LEVEL
        top.mkdir(exist_ok=True)
        _enable(top, wanted)
        return top
    raise NoCgroup(
        f"the grader's cgroup ({own}) is not delegated to it alone: run it under "
        "`systemd-run --user --scope -p Delegate=yes`, or as root"
    )


def prepare_parent(environ: dict[str, str]) -> dict[str, str]:
    """For a batch, before it starts its workers: settle the v2 parent once (moving the batch
    into a leaf of a cgroup delegated to it) and return the variables its workers' gradings need
    to find it. Nothing to do on v1 or without cgroups."""
    for hierarchy in hierarchies():
        if hierarchy.version == 2 and WANTED <= hierarchy.controllers:
            try:
                given = environ.get(PARENT_VARIABLE)
                return {PARENT_VARIABLE: str(_v2_parent(hierarchy, given))}
            except (NoCgroup, OSError):
                return {}
    return {}


def _held_by(groups: list[_Group]) -> HeldBy:
    """What holds the memory limit (the cgroup's version), else what holds the others."""
    memory = next((g for g in groups if "memory" in g.controllers), None)
    if memory is None:
        return "rlimit"
    return "cgroup2" if memory.version == 2 else "cgroup1"


def _set_limits(group: _Group, limits: ResourceLimits) -> set[str]:
    """Write the limits `group` holds; the controllers that now bound the grading."""
    folder, held = group.folder, set()
    v2 = group.version == 2
    if "memory" in group.controllers and limits.memory:
        if v2:
            _write(folder / "memory.max", str(limits.memory))
            if (folder / "memory.swap.max").exists():
                _write(folder / "memory.swap.max", "0")
        else:
            _write(folder / "memory.limit_in_bytes", str(limits.memory))
            if (folder / "memory.memsw.limit_in_bytes").exists():  # memory and swap: no swap
                _write(folder / "memory.memsw.limit_in_bytes", str(limits.memory))
        held.add("memory")
    if "pids" in group.controllers and limits.processes:
        _write(folder / "pids.max", str(limits.processes))
        held.add("pids")
    if "cpu" in group.controllers and limits.cpus:
        quota = max(1000, int(limits.cpus * CPU_PERIOD_US))
        if v2:
            _write(folder / "cpu.max", f"{quota} {CPU_PERIOD_US}")
        else:
            _write(folder / "cpu.cfs_period_us", str(CPU_PERIOD_US))
            _write(folder / "cpu.cfs_quota_us", str(quota))
        held.add("cpu")
    return held


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's: alive
        return True
    return True


def _sweep(parent: Path, prefix: str) -> None:
    """Remove the folders an earlier grading left in `parent` when its grader was killed before
    it could (each name holds its grader's PID; a folder is removed only once that process is
    gone, and only when empty, which the kernel checks)."""
    try:
        entries = list(parent.iterdir())
    except OSError:
        return
    for entry in entries:
        owner = entry.name[len(prefix) :].split("-", 1)[0]
        if entry.name.startswith(prefix) and owner.isdigit() and not _alive(int(owner)):
            with contextlib.suppress(OSError):
                entry.rmdir()


def _cgroup_groups(name: str, parent: str | None) -> list[_Group]:
    """Create the grading's folders, one per hierarchy that holds a controller it uses (v2
    first), named `name` with the grader's PID (and the leftovers of dead graders of the same
    name removed first); NoCgroup when none can be."""
    groups: list[_Group] = []
    covered: set[str] = set()
    problems = []
    for hierarchy in sorted(hierarchies(), key=lambda h: -h.version):
        if hierarchy.version == 2:
            wanted = WANTED & hierarchy.controllers
            if not wanted:
                continue
            try:
                under = _v2_parent(hierarchy, parent)
            except (NoCgroup, OSError) as error:
                problems.append(str(error))
                continue
            controllers = wanted | {"cpuacct"}  # (v2 counts CPU time in every cgroup.stat)
        else:
            if os.geteuid() != 0 or not _writable(hierarchy.own):
                continue
            under = hierarchy.own
            controllers = hierarchy.controllers
        controllers = frozenset(c for c in controllers if c not in covered)
        if not controllers:
            continue
        _sweep(under, name)
        folder = under / f"{name}{os.getpid()}-{uuid.uuid4().hex[:12]}"
        try:
            folder.mkdir()
        except OSError as error:
            problems.append(f"cannot create {folder}: {error}")
            continue
        groups.append(_Group(hierarchy.version, folder, controllers))
        covered |= controllers
    if not groups:
        raise NoCgroup("; ".join(problems) or "no cgroup hierarchy with memory or pids is writable")
    return groups


def open_boundary(limits: ResourceLimits, name: str, parent: str | None = None) -> Boundary:
    """The boundary of one grading named `name`: its cgroup where one can be had (under a batch's
    `parent`, else where the grader is allowed; its counters then say what the grading used,
    whatever limits are asked), else rlimits."""
    fallback = HeldLimits(limits.memory, limits.processes, None, limits.disk, "rlimit")
    try:
        groups = _cgroup_groups(name, parent)
    except NoCgroup:
        return Boundary(limits, fallback)
    held: set[str] = set()
    try:
        for group in groups:
            held |= _set_limits(group, limits)
    except OSError:  # a limit that cannot be written: not a cgroup to rely on
        Boundary(limits, fallback, groups).close()
        return Boundary(limits, fallback)
    with_memory = any("memory" in g.controllers for g in groups)
    with_pids = any("pids" in g.controllers for g in groups)
    held_limits = HeldLimits(  # (memory and processes no cgroup holds: rlimits, see `rlimits`)
        limits.memory if "memory" in held or not with_memory else None,
        limits.processes if "pids" in held or not with_pids else None,
        limits.cpus if "cpu" in held else None,
        limits.disk,
        _held_by(groups),
    )
    return Boundary(limits, held_limits, groups)


@contextlib.contextmanager
def bounded(limits: ResourceLimits, name: str, parent: str | None) -> Iterator[Boundary]:
    """A grading's boundary for the block (under a batch's cgroup `parent`): everything left in it
    is killed at the end."""
    boundary = open_boundary(limits, name, parent)
    try:
        yield boundary
    finally:
        boundary.close()
