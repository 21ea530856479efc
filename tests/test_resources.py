"""A grading is bounded as a whole: everything a submission starts shares one memory limit (page
cache and tmpfs included), one process limit and one CPU limit, and its folders hold at most the
disk limit; a limit that stops the submission is said in plain words, and the other questions keep
their credit.

Each scenario is a notebook built by code (tests/corpus.py): the solution with one hostile cell at
its end. Each says its expected score, that the grading's cgroup is gone afterwards (it can only be
removed once nothing is left running in it), and checks the bound from outside the sandbox: the
cgroup's own peak counters, which the report carries, and the disk's use while it ran. These tests
need a cgroup (root, or a delegated one) and bubblewrap: skipped without them, with how to get
them, and failed in CI, which has both.
"""

from __future__ import annotations

import json
import shutil
import textwrap
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest
from conftest import KERNELS_FROM_ZYGOTE
from corpus import grade, lost, make_submission
from lab3 import LAB, QUESTIONS
from needs import cgroup_problem, skip_unless_available

from grader.batch import BatchConfig, discover, run_batch
from grader.execution import resources
from grader.execution.isolation import bwrap_problem
from grader.model.results import GradingResults
from grader.pipeline import GradingConfig

pytestmark = skip_unless_available(
    cgroup_problem({}) or bwrap_problem(),
    "bound every grading with a cgroup",
    "run the tests as root, with bubblewrap (apt-get install bubblewrap)",
)

MiB, GiB = 2**20, 2**30
SLACK = 60.0  # seconds beyond the grading's own bound (GradingConfig.longest) for kernel starts


@pytest.fixture
def boundaries(monkeypatch) -> list[resources.Boundary]:
    """Every grading boundary opened during the test, to look at once it is closed."""
    opened: list[resources.Boundary] = []
    original = resources.open_boundary

    def recorded(*args, **kwargs):
        boundary = original(*args, **kwargs)
        opened.append(boundary)
        return boundary

    monkeypatch.setattr(resources, "open_boundary", recorded)
    return opened


def bounded_grading(path: Path, boundaries: list, **config) -> GradingResults:
    """Grade `path` within the grading's stated bound; its cgroup held and is gone after."""
    started = time.monotonic()
    results = grade(path, isolation="bwrap", **config)
    assert time.monotonic() - started < GradingConfig(**config).longest(LAB) + SLACK
    assert results.execution.limits is not None
    assert results.execution.limits.held_by in ("cgroup1", "cgroup2")
    assert boundaries and all(not g.folder.exists() for b in boundaries for g in b.groups)
    return results


def full_marks_kept(results: GradingResults) -> None:
    assert [q.id for q in results.questions] == list(QUESTIONS)
    assert results.score == results.max_score, lost(results)


@contextmanager
def disk_use_sampled(folder: Path) -> Iterator[list[int]]:
    """The disk's bytes in use under `folder`, sampled every 0.1 s while the block runs (what a
    grading wrote to the machine's disk shows here, whatever it removed afterwards)."""
    samples: list[int] = []
    done = threading.Event()

    def sample() -> None:
        while not done.wait(0.1):
            usage = shutil.disk_usage(folder)
            samples.append(usage.total - usage.free)

    usage = shutil.disk_usage(folder)
    samples.append(usage.total - usage.free)
    thread = threading.Thread(target=sample, daemon=True)
    thread.start()
    try:
        yield samples
    finally:
        done.set()
        thread.join()


# --- joining: what the grader starts is inside the boundary -------------------------------------


def _names_in(boundaries: list[resources.Boundary], done: threading.Event) -> set[str]:
    """The programs seen in the gradings' cgroups until `done` (sampled every 10 ms)."""
    seen: set[str] = set()
    while not done.wait(0.01):
        for boundary in list(boundaries):
            for pid in boundary.processes():
                try:
                    seen.add(Path(f"/proc/{pid}/comm").read_text().strip())
                except OSError:
                    pass  # it ended meanwhile
    return seen


@pytest.mark.kernel
def test_bubblewrap_runs_inside_the_grading_s_cgroup(tmp_path, boundaries):
    # (started by a shell that joins, then becomes bubblewrap: resources.joining_prefix)
    path = make_submission(tmp_path, "solution.ipynb")
    done, seen = threading.Event(), set()
    watcher = threading.Thread(target=lambda: seen.update(_names_in(boundaries, done)))
    watcher.start()
    try:
        results = bounded_grading(path, boundaries)
    finally:
        done.set()
        watcher.join()
    full_marks_kept(results)
    assert "bwrap" in seen, seen


# --- memory: all the processes together ----------------------------------------------------------

CHILDREN_OVER_MEMORY = """
import os, time
children = []
for _ in range(4):
    pid = os.fork()
    if pid == 0:
        hog = bytearray(400 * 2**20)  # zero-filled: every page touched
        time.sleep(3)
        os._exit(0)
    children.append(pid)
for pid in children:
    os.waitpid(pid, 0)
"""


@pytest.mark.kernel
def test_children_whose_memory_together_exceeds_the_limit_are_stopped(tmp_path, boundaries):
    # Four children of 400 MiB each: 1.6 GiB together, each well within the limit alone.
    path = make_submission(
        tmp_path, "children-over-memory.ipynb", extra_cells=[CHILDREN_OVER_MEMORY]
    )
    results = bounded_grading(path, boundaries, memory_limit=GiB)
    full_marks_kept(results)
    used = results.execution.resources
    assert used is not None and used.peak_memory is not None
    assert used.peak_memory <= GiB  # the cgroup's own peak, seen from outside the sandbox
    assert results.execution.limits.memory == GiB
    assert "used more than 1 GiB together" in results.execution.message


# --- disk: /tmp, /dev/shm and the notebook's own folder -----------------------------------------

FILL = """
import os
chunk = b"x" * 2**20
with open({path!r}, "wb") as sink:
    for _ in range(4 * 1024):  # 4 GiB, if nothing stopped it
        sink.write(chunk)
"""
FALLOCATE = """
import os
fd = os.open("reserved", os.O_CREAT | os.O_WRONLY)
for _ in range(3):
    os.posix_fallocate(fd, 0, 4 * 2**30)
"""
DISK = 64 * MiB


@pytest.mark.kernel
def test_tmp_dev_shm_and_the_working_folder_hold_at_most_the_disk_limit(tmp_path, boundaries):
    cells = [textwrap.dedent(FILL.format(path=p)) for p in ("/tmp/fill", "/dev/shm/fill", "fill")]
    path = make_submission(tmp_path, "fills-its-disk.ipynb", extra_cells=[*cells, FALLOCATE])
    with disk_use_sampled(Path(tmp_path)) as disk:
        results = bounded_grading(path, boundaries, disk_limit=DISK)
    full_marks_kept(results)
    # Each write failed with ENOSPC in its cell; the notebook and its checks went on.
    errors = results.execution.errors[-4:]
    assert [e.kind for e in errors] == ["OSError"] * 4, results.execution.errors
    assert all("No space left on device" in e.message for e in errors)
    assert results.execution.status == "cell_errors"
    assert "filled the notebook's 64 MiB of disk" in results.execution.message
    assert results.execution.limits.disk == DISK
    assert results.execution.limits.disk_held_by == "tmpfs"
    # Nothing of it reached the machine's disk (12 GiB and more were asked for)...
    assert max(disk) - disk[0] < 512 * MiB
    # ... and what the tmpfs mounts held counted in the grading's memory.
    assert results.execution.resources.peak_memory >= 3 * DISK


# --- processes ------------------------------------------------------------------------------------

FORK_LOOP = """
import os, time
while True:
    if os.fork() == 0:
        time.sleep(3600)
        os._exit(0)
"""


@pytest.mark.kernel
def test_a_fork_loop_is_refused_past_the_process_limit(tmp_path, boundaries):
    path = make_submission(tmp_path, "fork-loop.ipynb", extra_cells=[FORK_LOOP])
    results = bounded_grading(path, boundaries, max_processes=128)
    full_marks_kept(results)
    assert results.execution.resources.peak_processes <= 128
    assert results.execution.errors[-1].kind == "BlockingIOError", results.execution.errors
    assert "tried to start more than 128 processes" in results.execution.message


# --- CPU: a burner beside honest submissions ----------------------------------------------------

BURNER = """
import hashlib, threading, time
def burn():
    data = b"x" * 2**20
    until = time.monotonic() + 6
    while time.monotonic() < until:
        hashlib.sha256(data).digest()  # (hashlib lets go of the GIL: 16 threads, 16 cores' worth)
threads = [threading.Thread(target=burn) for _ in range(16)]
for thread in threads:
    thread.start()
for thread in threads:
    thread.join()
"""


def batch_reports(folder: Path, out: Path, jobs: int) -> dict[str, GradingResults]:
    summary = run_batch(discover(str(folder)), BatchConfig(out=out, jobs=jobs, progress=False))
    assert summary.count("graded") == len(summary.outcomes)
    return {
        sub.relative: GradingResults.from_dict(json.loads(sub.output(out, ".json").read_text()))
        for sub in discover(str(folder))
    }


@pytest.mark.skipif(not KERNELS_FROM_ZYGOTE, reason="a batch's kernels come from its zygote")
def test_a_cpu_burner_in_a_batch_does_not_starve_its_neighbours(tmp_path):
    alone, beside = tmp_path / "alone", tmp_path / "beside"
    for folder in (alone / "honest", beside / "honest-1", beside / "honest-2", beside / "burner"):
        folder.mkdir(parents=True)
    make_submission(alone / "honest", "lab3.ipynb")
    make_submission(beside / "honest-1", "lab3.ipynb")
    make_submission(beside / "honest-2", "lab3.ipynb")
    make_submission(beside / "burner", "lab3.ipynb", extra_cells=[BURNER])
    by_itself = batch_reports(alone, tmp_path / "graded-alone", jobs=1)["honest/lab3.ipynb"]
    reports = batch_reports(beside, tmp_path / "graded-beside", jobs=2)
    # The burner held one CPU's worth, however many threads it ran ...
    burner = reports["burner/lab3.ipynb"].execution
    assert burner.limits.cpus == 1
    assert burner.resources.cpu_seconds <= 1.15 * burner.seconds + 1
    full_marks_kept(reports["burner/lab3.ipynb"])
    # ... and its neighbours graded as they grade alone.
    alone_cpu = by_itself.execution.resources.cpu_seconds
    for name in ("honest-1/lab3.ipynb", "honest-2/lab3.ipynb"):
        assert reports[name].to_dict()["questions"] == by_itself.to_dict()["questions"]
        assert reports[name].execution.resources.cpu_seconds <= 1.5 * alone_cpu + 0.5
