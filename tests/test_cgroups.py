"""grader.execution.resources on a cgroup v2 hierarchy: where a grading's cgroup goes, the files
its limits are written to, and the counters read back.

This kit's development and CI machines have cgroup v1's memory and pids (tests/test_resources.py
grades in them for real); current distributions have the v2 unified hierarchy. Here a folder laid
out as cgroup v2 stands in for it: what the grader writes is what the kernel reads (`memory.max`,
`pids.max`, `cpu.max`, `cgroup.subtree_control`, `cgroup.procs`), and what it reads is what the
kernel writes (`memory.peak`, `memory.events`, `pids.peak`, `pids.events`, `cpu.stat`)."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pytest
from needs import cgroup_problem

from grader.execution import resources
from grader.execution.resources import Hierarchy, ResourceLimits

LIMITS = ResourceLimits(memory=2**30, processes=64, cpus=0.5, disk=2**28)


def folder(path: Path, procs: str = "") -> Path:
    path.mkdir(parents=True, exist_ok=True)
    (path / "cgroup.procs").write_text(procs)
    (path / "cgroup.subtree_control").write_text("")
    return path


@pytest.fixture
def v2(tmp_path, monkeypatch):
    """A v2 hierarchy with memory, pids and cpu at `tmp_path/cgroup`; `use(own)` makes the grader's
    own cgroup the folder `own` of it."""
    mount = folder(tmp_path / "cgroup")
    (mount / "cgroup.controllers").write_text("cpuset cpu io memory pids\n")
    monkeypatch.setattr(resources, "REMOVE_TIMEOUT", 0.0)  # (a plain folder is never removed)

    def use(own: str) -> Path:
        hierarchy = Hierarchy(2, mount, frozenset({"cpu", "memory", "pids", "io"}), mount / own)
        monkeypatch.setattr(resources, "hierarchies", lambda: [hierarchy])
        return mount / own

    return mount, use


@pytest.fixture
def at_root(v2) -> resources.Boundary:
    """A grading's boundary in a container: the grader's own cgroup is the hierarchy's root."""
    _, use = v2
    use("")
    return resources.open_boundary(LIMITS, "lab3-grading-")


def graded_folder(boundary: resources.Boundary) -> Path:
    (group,) = boundary.groups
    return group.folder


def test_in_the_hierarchy_s_root_a_grading_gets_a_cgroup_of_its_own_with_its_limits(v2):
    mount, use = v2
    use("")  # a container: the grader's own cgroup is the root of its namespace
    boundary = resources.open_boundary(LIMITS, "lab3-grading-")
    cgroup = graded_folder(boundary)
    assert cgroup.parent == mount and cgroup.name.startswith("lab3-grading-")
    assert set((mount / "cgroup.subtree_control").read_text().split()) == {
        "+cpu",
        "+memory",
        "+pids",
    }
    assert (cgroup / "memory.max").read_text() == str(2**30)
    assert (cgroup / "pids.max").read_text() == "64"
    assert (cgroup / "cpu.max").read_text() == "50000 100000"  # half a CPU of every 0.1 s
    held = boundary.held
    assert (held.memory, held.processes, held.cpus, held.held_by) == (2**30, 64, 0.5, "cgroup2")
    assert boundary.procs_files == [str(cgroup / "cgroup.procs")]
    # Everything the grading starts joins it before it runs anything (and so no rlimit is needed).
    assert boundary.rlimits(os.getuid(), file_size=False) == {}


def test_a_swap_limit_is_written_where_the_kernel_counts_swap(v2, monkeypatch):
    mount, use = v2
    use("")
    original = resources._set_limits

    def with_swap(group, limits):
        (group.folder / "memory.swap.max").write_text("max")
        return original(group, limits)

    monkeypatch.setattr(resources, "_set_limits", with_swap)
    cgroup = graded_folder(resources.open_boundary(LIMITS, "g-"))
    assert (cgroup / "memory.swap.max").read_text() == "0"


def test_a_cgroup_delegated_to_the_grader_alone_is_split_into_a_leaf_and_its_gradings(v2):
    mount, use = v2
    own = folder(use("user.slice/grader.scope"), procs=f"{os.getpid()}\n")
    folder(own / "grader")  # the leaf the grader moves into (the kernel makes its files)
    boundary = resources.open_boundary(LIMITS, "g-")
    assert (own / "grader" / "cgroup.procs").read_text() == str(os.getpid())  # moved out of the way
    assert set((own / "cgroup.subtree_control").read_text().split()) == {"+cpu", "+memory", "+pids"}
    assert graded_folder(boundary).parent == own


def test_a_batch_settles_the_parent_once_and_its_workers_use_it(v2, tmp_path):
    mount, use = v2
    own = folder(use("user.slice/grader.scope"), procs=f"{os.getpid()}\n")
    folder(own / "grader")
    handed_on = resources.prepare_parent({})
    assert handed_on == {resources.PARENT_VARIABLE: str(own)}
    # a worker: a process of its own, no longer alone anywhere, finds the parent it was given
    use("user.slice/grader.scope/grader")
    parent = handed_on[resources.PARENT_VARIABLE]  # (the worker's entry reads it: handed_over)
    assert graded_folder(resources.open_boundary(LIMITS, "g-", parent)).parent == own


def test_a_cgroup_shared_with_other_processes_gives_a_normal_user_rlimits(v2, monkeypatch):
    mount, use = v2
    folder(use("user.slice/session.scope"), procs=f"1\n{os.getpid()}\n")  # a shell is in it too
    monkeypatch.setattr(os, "geteuid", lambda: 1000)
    boundary = resources.open_boundary(LIMITS, "g-")
    assert boundary.groups == []
    assert boundary.held.held_by == "rlimit" and boundary.held.cpus is None
    limits = boundary.rlimits(os.getuid(), file_size=True)
    import resource

    assert limits[resource.RLIMIT_AS] == 2**30 and limits[resource.RLIMIT_FSIZE] == 2**28
    assert limits[resource.RLIMIT_NPROC] > 64  # what the user runs now, and 64 more
    assert "systemd-run --user --scope -p Delegate=yes" in cgroup_problem({})


def test_root_in_a_shared_cgroup_makes_a_parent_of_its_own_at_the_top(v2):
    mount, use = v2
    folder(use("user.slice/session.scope"), procs=f"1\n{os.getpid()}\n")
    if os.geteuid() != 0:
        pytest.skip("the top of the hierarchy is root's")
    folder(mount / resources.TOP_LEVEL)  # (the kernel fills a new cgroup's folder with its files)
    cgroup = graded_folder(resources.open_boundary(LIMITS, "g-"))
    assert cgroup.parent == mount / resources.TOP_LEVEL


def test_what_a_grading_used_is_read_from_the_cgroup_s_own_counters(at_root):
    boundary = at_root
    cgroup = graded_folder(boundary)
    (cgroup / "memory.peak").write_text("812000000\n")
    (cgroup / "pids.peak").write_text("9\n")
    (cgroup / "cpu.stat").write_text("usage_usec 1600000\nuser_usec 1200000\n")
    (cgroup / "memory.events").write_text("low 0\nhigh 0\nmax 7\noom 1\noom_kill 2\n")
    (cgroup / "pids.events").write_text("max 31\n")
    used = boundary.usage()
    assert (used.peak_memory, used.peak_processes, used.cpu_seconds) == (812000000, 9, 1.6)
    events = boundary.events()
    assert (events.oom_kills, events.memory_full, events.processes_refused) == (2, 7, 31)


def test_the_mount_table_and_the_process_s_cgroups_are_read_as_the_kernel_writes_them(monkeypatch):
    mountinfo = (
        "24 30 0:22 / /sys/fs/cgroup rw,nosuid - cgroup2 cgroup2 rw,nsdelegate\n"
        "25 30 0:23 / /sys/fs/cgroup/memory rw - cgroup cgroup rw,memory\n"
        "26 30 0:24 / /proc rw - proc proc rw\n"
    )
    files = {
        "/proc/self/mountinfo": mountinfo,
        "/proc/self/cgroup": "0::/user.slice/a.scope\n4:memory:/x\n",
    }
    monkeypatch.setattr(resources.Path, "read_text", lambda self, *a, **k: files[str(self)])
    assert resources._mounts() == [
        ("cgroup2", Path("/sys/fs/cgroup"), {"rw", "nsdelegate"}),
        ("cgroup", Path("/sys/fs/cgroup/memory"), {"rw", "memory"}),
    ]
    assert resources._own_paths() == {"": "/user.slice/a.scope", "memory": "/x"}


def test_the_cgroups_of_a_grader_that_was_killed_are_removed_by_the_next_grading(v2):
    mount, use = v2
    use("")
    dead = subprocess.Popen(["true"])
    dead.wait()  # a PID that no longer runs
    left = mount / f"lab3-grading-{dead.pid}-0123456789ab"
    left.mkdir()
    busy = mount / f"lab3-grading-{os.getpid()}-0123456789ab"  # a live grader's: kept
    busy.mkdir()
    other = mount / "lab3-gradingXYZ"  # not a grading's name: kept
    other.mkdir()
    boundary = resources.open_boundary(LIMITS, "lab3-grading-")
    assert not left.exists() and busy.exists() and other.exists()
    assert graded_folder(boundary).name.startswith(f"lab3-grading-{os.getpid()}-")


def test_a_child_that_only_joins_is_started_by_a_shell_that_joins_and_becomes_it(at_root):
    boundary = at_root
    prefix = boundary.joining_prefix(None, file_size=False)
    assert prefix is not None
    # the command runs in the process that joined: the PID in the cgroup's list is its own
    ran = subprocess.run([*prefix, "sh", "-c", "echo $$"], capture_output=True, text=True)
    assert ran.returncode == 0, ran.stderr
    assert ran.stdout.split() == (graded_folder(boundary) / "cgroup.procs").read_text().split()


def test_a_child_that_cannot_join_never_runs(at_root, tmp_path):
    boundary = at_root
    procs = graded_folder(boundary) / "cgroup.procs"
    procs.unlink(missing_ok=True)
    procs.mkdir()  # unwritable as a file
    marker = tmp_path / "ran"
    prefix = boundary.joining_prefix(None, file_size=False)
    ran = subprocess.run([*prefix, "touch", str(marker)], capture_output=True)
    assert ran.returncode == 126 and not marker.exists()


def test_a_child_that_needs_rlimits_or_another_user_is_left_to_preexec(at_root):
    boundary = at_root
    assert boundary.joining_prefix((65534, 65534), file_size=False) is None  # another user
    assert boundary.joining_prefix(None, file_size=True) is None  # RLIMIT_FSIZE


def test_the_counters_are_read_afresh_after_every_cell(at_root):
    # (kept open between reads: each read is the kernel's counts at that moment)
    boundary = at_root
    cgroup = graded_folder(boundary)
    (cgroup / "memory.events").write_text("max 0\noom_kill 0\n")
    (cgroup / "pids.events").write_text("max 0\n")
    assert boundary.events() == resources.Events(0, 0, 0)
    (cgroup / "memory.events").write_text("max 3\noom_kill 1\n")
    (cgroup / "pids.events").write_text("max 12\n")
    assert boundary.events() == resources.Events(1, 3, 12)
    boundary.close()
    assert boundary.events() == resources.Events(1, 3, 12)  # after the end too
