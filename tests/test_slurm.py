"""A class graded on a real Slurm cluster: a single-node cluster (munged, slurmctld, slurmd) runs
the kit's own job script, docs/cluster/grade-class.sbatch, as a 3-task array over a class of 10
(correct, buggy, blank, broken, one that hangs); `merge` joins the tasks' parts, and the result
equals, submission by submission and test by test, one `batch` of the same class on this machine.
Then every daemon the test started is stopped by its process id, and nothing of it is left.

The class is the mini lab's (tests/labs/mini_lab: plain numpy, so its kernels start in a fraction
of Lab 3's time); the split and the merge know nothing of a lab."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import nbformat
import pytest
from corpus import replace_function
from needs import skip_unless_available
from slurm_cluster import PACKAGES, SlurmCluster, slurm_problem

pytestmark = [
    pytest.mark.kernel,
    *skip_unless_available(slurm_problem(), "run a Slurm cluster", f"apt-get install {PACKAGES}"),
]

REPO = Path(__file__).resolve().parents[1]
MINI = REPO / "tests" / "labs" / "mini_lab"
SCRIPT = REPO / "docs" / "cluster" / "grade-class.sbatch"
TASKS = 3

CORRECT_AGAIN = (
    "def moving_average(x, k):\n"
    "    z = standardise(x)\n"
    "    return np.array([z[i : i + k].mean() for i in range(len(z) - k + 1)])"
)
WRONG_STANDARDISE = (
    "def standardise(x):\n    x = np.asarray(x, dtype=float)\n    return x - x.mean()"
)
WRONG_AVERAGE = "def moving_average(x, k):\n    return np.convolve(x, np.ones(k) / k, mode='valid')"
RAISES = "def standardise(x):\n    raise ValueError('not today')"
# hangs on the grader's series (10 values and more), not on the notebook's own call (4 values)
HANGS = (
    "def moving_average(x, k):\n"
    "    import time\n"
    "    if len(x) > 4:\n"
    "        time.sleep(600)\n"
    "    return np.convolve(standardise(x), np.ones(k) / k, mode='valid')"
)


def notebook(path: Path, **functions: str) -> None:
    """The mini lab's solution notebook with some functions replaced."""
    nb = nbformat.read(MINI / "mini_solution.ipynb", as_version=4)
    for name, source in functions.items():
        replace_function(nb, name, source)
    path.parent.mkdir(parents=True, exist_ok=True)
    nbformat.write(nb, path)


def a_class(folder: Path) -> Path:
    notebook(folder / "ann" / "mini.ipynb")
    notebook(folder / "bea" / "mini.ipynb", moving_average=CORRECT_AGAIN)
    notebook(folder / "cid" / "mini.ipynb")
    notebook(folder / "dan" / "mini.ipynb", standardise=WRONG_STANDARDISE)
    notebook(folder / "eve" / "mini.ipynb", moving_average=WRONG_AVERAGE)
    notebook(folder / "ivy" / "mini.ipynb", standardise=RAISES)
    notebook(folder / "hal" / "mini.ipynb", moving_average=HANGS)
    (folder / "fay").mkdir()
    (folder / "fay" / "mini.ipynb").write_bytes((MINI / "student" / "mini.ipynb").read_bytes())
    (folder / "gus").mkdir()
    (folder / "gus" / "mini.ipynb").write_text("{ this is not a notebook")
    (folder / "kim").mkdir()
    (folder / "kim" / "mini.ipynb").write_text("")
    return folder


def environment() -> dict[str, str]:
    """A TA's shell: none of this suite's own settings (its zygote, its lab)."""
    return {k: v for k, v in os.environ.items() if not k.startswith("GRADER_")}


def grader(*argv: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "grader", "--lab", str(MINI), *argv],
        capture_output=True,
        text=True,
        timeout=900,
        cwd=REPO,
        env=environment(),
    )


def gradebook(out: Path) -> dict[str, dict[str, str]]:
    """The gradebook's rows by file, without what a machine measures (memory, CPU)."""
    with (out / "gradebook.csv").open(newline="") as source:
        rows = {row["file"]: row for row in csv.DictReader(source)}
    measured = ("peak_memory_mib", "peak_processes", "cpu_seconds")
    return {f: {k: v for k, v in row.items() if k not in measured} for f, row in rows.items()}


def reported_tests(out: Path) -> dict[str, list]:
    """Every report's tests (name, score, status, feedback), by submission."""
    found = {}
    for meta in out.glob("*.meta.json"):
        source = json.loads(meta.read_text())["source"]
        report = json.loads(meta.with_name(meta.name.replace(".meta.json", ".json")).read_text())
        found[source] = [
            (q["id"], t["name"], t["score"], t["status"], t["feedback"])
            for q in report["questions"]
            for t in q["tests"]
        ]
    return found


@pytest.fixture
def cluster(tmp_path):
    started = SlurmCluster(tmp_path / "slurm", cpus=2, memory_mib=4000)
    try:
        started.start()
        yield started
    finally:
        alive = started.stop()
        assert alive == [], f"still running: {alive}"
        left = subprocess.run(
            ["pgrep", "-f", str(started.folder)], capture_output=True, text=True
        ).stdout.split()
        assert left == [], f"processes of the cluster left behind: {left}"


def test_a_slurm_array_grades_the_class_as_one_machine_does(cluster, tmp_path):
    folder = a_class(tmp_path / "class")
    single = tmp_path / "single"
    done = grader("batch", str(folder), "--out", str(single), "-j", "2")
    assert done.returncode == 0, done.stderr

    out = tmp_path / "sharded"
    env = {**environment(), "KIT": str(REPO), "PYTHON": sys.executable, "LAB": str(MINI)}
    submitted = cluster.sbatch(
        f"--array=0-{TASKS - 1}",
        "--wait",
        "--cpus-per-task=1",
        "--mem=1000",
        f"--output={tmp_path}/task-%a.log",
        str(SCRIPT),
        str(folder),
        str(out),
        env=env,
    )
    logs = "\n".join(p.read_text() for p in sorted(tmp_path.glob("task-*.log")))
    assert submitted.returncode == 0, f"{submitted.stderr}\n{logs}\n{cluster.logs()}"
    assert sorted(p.name for p in out.glob("shard-*")) == [f"shard-{k}-of-3" for k in range(3)]
    status = grader("merge", str(out), "--status")
    assert status.returncode == 0, status.stderr
    assert status.stdout.count("finished") == TASKS

    merged = grader("merge", str(out))
    assert merged.returncode == 0, merged.stderr
    assert gradebook(out) == gradebook(single)
    assert len(gradebook(out)) == 10
    assert reported_tests(out) == reported_tests(single)
    assert (out / "manual-scores.csv").read_text() == (single / "manual-scores.csv").read_text()
    assert (out / "answers" / "index.html").is_file()
