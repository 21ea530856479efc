"""A grading by a normal user, where the machine delegates no cgroup: the fallback limits hold.

The grader runs as `nobody` for real, from a virtual environment made from the system's Python
(the development machines' default Python lives in root's home, which others cannot read) over
this checkout's installed packages. It grades the second, small lab (tests/labs/mini_lab: plain
numpy, so that its kernel, started afresh as a normal user's are, starts in a second). Without a cgroup, what holds is per process: the address space
(RLIMIT_AS), the user's processes (RLIMIT_NPROC) and, under bubblewrap, the sandbox's own sized
tmpfs folders; the report says so (`execution.limits.held_by` is "rlimit", `cpus` null). Needs
root (to become `nobody`) and bubblewrap usable by `nobody`; skipped without them, with why.
"""

from __future__ import annotations

import json
import os
import pwd
import shutil
import subprocess
import sys
import sysconfig
import tempfile
import textwrap
from pathlib import Path

import nbformat
import pytest
from needs import cgroup_problem

from grader.execution.isolation import bwrap_problem

USER = "nobody"
SYSTEM_PYTHON = Path("/usr/bin/python3")
GiB = 2**30


def _problem() -> str | None:
    if os.geteuid() != 0:
        return "becoming nobody needs root"
    try:
        pwd.getpwnam(USER)
    except KeyError:
        return "there is no user nobody"
    if not SYSTEM_PYTHON.exists():
        return f"there is no {SYSTEM_PYTHON}"
    wanted = f"{sys.version_info.major}.{sys.version_info.minor}"
    done = subprocess.run(
        [SYSTEM_PYTHON, "-c", "import sys; print(f'{sys.version_info[0]}.{sys.version_info[1]}')"],
        capture_output=True,
        text=True,
    )
    if done.stdout.strip() != wanted:
        return f"the system's Python is {done.stdout.strip()}, the checkout's packages are for {wanted}"
    return bwrap_problem(USER)


pytestmark = [
    pytest.mark.kernel,
    pytest.mark.skipif(_problem() is not None, reason=str(_problem())),
]


@pytest.fixture(scope="module")
def nobody_python():
    """A virtual environment of the system's Python that `nobody` can run: its site-packages is
    this environment's (a link), so it holds torch, the kit and everything else already
    installed."""
    home = Path(tempfile.mkdtemp(prefix="grader-nobody-"))
    home.chmod(0o755)
    venv = home / "venv"
    subprocess.run([SYSTEM_PYTHON, "-m", "venv", "--without-pip", venv], check=True)
    ours = Path(sysconfig.get_paths()["purelib"])
    (theirs,) = (venv / "lib").glob("python3*/site-packages")
    theirs.rmdir()
    theirs.symlink_to(ours, target_is_directory=True)
    python = venv / "bin" / "python"
    check = subprocess.run(
        [python, "-c", "import torch, grader.cli"], user=USER, capture_output=True, cwd="/"
    )
    if check.returncode != 0:  # this checkout (or its environment) is not readable by others
        shutil.rmtree(home)
        pytest.skip(f"{USER} cannot import the kit from here: {check.stderr.decode()[-200:]}")
    yield python, home
    shutil.rmtree(home, ignore_errors=True)


HOSTILE = [
    "hog = []\nwhile True:\n    hog.append(bytearray(2**27))",  # more memory than the limit
    """
import os, time
while True:  # more processes than the limit
    if os.fork() == 0:
        time.sleep(3600)
        os._exit(0)
""",
    """
with open("fill", "wb") as sink:  # more disk than the limit
    while True:
        sink.write(b"x" * 2**20)
""",
]


MINI_LAB = Path(__file__).parent / "labs" / "mini_lab"


def mini_submission(folder: Path, name: str, cells: list[str]) -> Path:
    """The mini lab's solution with `cells` at its end."""
    nb = nbformat.read(MINI_LAB / "mini_solution.ipynb", as_version=4)
    nb.cells += [nbformat.v4.new_code_cell(textwrap.dedent(cell)) for cell in cells]
    path = folder / name
    nbformat.write(nb, path)
    path.chmod(0o644)
    return path


def graded(python: Path, work: Path, path: Path, *options: str, user: str | None = USER) -> dict:
    report = work / "report.json"
    argv = [python, "-m", "grader", "--lab", MINI_LAB, "grade", path, "--json", report, *options]
    env = {"PATH": os.environ["PATH"], "HOME": str(work), "SDL_VIDEODRIVER": "dummy"}
    done = subprocess.run(
        argv, user=user, cwd=work, env=env, capture_output=True, text=True, timeout=600
    )
    assert done.returncode == 0, done.stderr[-2000:]
    return json.loads(report.read_text())


def test_a_normal_user_s_grading_holds_its_rlimits(nobody_python):
    python, home = nobody_python
    work = Path(tempfile.mkdtemp(prefix="submission-", dir=home))
    work.chmod(0o777)
    path = mini_submission(work, "hostile-as-nobody.ipynb", HOSTILE)
    data = graded(
        python,
        work,
        path,
        "--memory-limit",
        "3GiB",
        "--max-processes",
        "128",
        "--disk-limit",
        "64MiB",
        "--isolation",
        "bwrap",
    )
    execution = data["execution"]
    assert execution["isolation"] == "bwrap"
    assert execution["limits"] == {
        "memory": 3 * GiB,
        "processes": 128,
        "cpus": None,
        "disk": 64 * 2**20,
        "held_by": "rlimit",
        "disk_held_by": "tmpfs",
    }
    kinds = [e["kind"] for e in execution["errors"]]
    assert kinds[-3:] == ["MemoryError", "BlockingIOError", "OSError"], execution["errors"]
    message = execution["message"]
    assert "exceeded the memory limit (3 GiB)" in message
    assert "tried to start more than 128 processes" in message
    assert "filled the notebook's 64 MiB of disk" in message
    assert [q["id"] for q in data["questions"]] == ["Q1", "Q2"]
    assert data["score"] == data["max_score"], data["questions"]


def test_a_kernel_run_as_another_user_joins_the_grading_s_cgroup(nobody_python):
    # As root with `--isolation user`: the kernel drops to `nobody` after it has joined the
    # grading's cgroup (a normal user could not join it any more), so the cgroup's limits hold.
    if cgroup_problem({}) is not None:
        pytest.skip(f"no cgroup here: {cgroup_problem({})}")
    python, home = nobody_python
    work = Path(tempfile.mkdtemp(prefix="submission-", dir=home))
    path = mini_submission(work, "forks-as-nobody.ipynb", [HOSTILE[1]])
    options = ["--isolation", "user", "--run-as", USER, "--max-processes", "128"]
    data = graded(python, work, path, *options, "--disk-limit", "64MiB", user=None)
    execution = data["execution"]
    assert execution["isolation"] == "user"
    assert execution["limits"]["held_by"] in ("cgroup1", "cgroup2")
    assert (
        execution["limits"]["processes"] == 128 and execution["limits"]["disk_held_by"] == "rlimit"
    )
    assert execution["resources"]["peak_processes"] <= 128
    assert "tried to start more than 128 processes" in execution["message"]
    assert data["score"] == data["max_score"], execution


def test_a_normal_user_grades_a_class_in_shards_and_merges_them(nobody_python):
    """The sharded path as a TA on a shared cluster runs it (not root): two shards, each a batch of
    its own, then the merge; every submission is graded once, under bubblewrap."""
    python, home = nobody_python
    work = Path(tempfile.mkdtemp(prefix="class-", dir=home))
    work.chmod(0o777)
    folder = work / "class"
    for name in ("ann", "ben", "cat", "dev"):
        (folder / name).mkdir(parents=True)
        mini_submission(folder / name, "mini.ipynb", [])
    folder.chmod(0o755)
    for sub in folder.iterdir():
        sub.chmod(0o755)
    env = {"PATH": os.environ["PATH"], "HOME": str(work), "SDL_VIDEODRIVER": "dummy"}
    out = work / "graded"

    def run(*argv: str) -> subprocess.CompletedProcess:
        command = [python, "-m", "grader", "--lab", MINI_LAB, *argv]
        return subprocess.run(
            command, user=USER, cwd=work, env=env, capture_output=True, text=True, timeout=600
        )

    for k in range(2):
        done = run("batch", str(folder), "--out", str(out), "--shard", f"{k}/2", "-j", "1")
        assert done.returncode == 0, done.stderr[-2000:]
    merged = run("merge", str(out))
    assert merged.returncode == 0, merged.stderr[-2000:]
    rows = (out / "gradebook.csv").read_text().splitlines()[1:]
    assert sorted(row.split(",")[0] for row in rows) == [
        f"{name}/mini.ipynb" for name in ("ann", "ben", "cat", "dev")
    ]
    reports = [json.loads(p.read_text()) for p in out.glob("*-*.json") if "." not in p.stem]
    assert len(reports) == 4
    assert all(r["execution"]["isolation"] == "bwrap" and r["score"] == 4.0 for r in reports)
