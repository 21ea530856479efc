"""A second lab (tests/labs/mini_lab: two numpy questions) through every verb, with the engine as
it is: `python -m grader --lab tests/labs/mini_lab VERB`. Each runs in its own process, as a TA
runs it, so that this lab and Lab 3 never share one."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import nbformat
import pytest
from corpus import replace_function
from test_gradescope import run_autograder

pytestmark = pytest.mark.kernel  # every test here starts kernels or grader processes

MINI = Path(__file__).resolve().parent / "labs" / "mini_lab"
SOLUTION = MINI / "mini_solution.ipynb"
STUDENT = MINI / "student" / "mini.ipynb"
WRONG_STANDARDISE = (
    "def standardise(x):\n    x = np.asarray(x, dtype=float)\n    return x - x.mean()"
)


def grader(
    *args: str, cwd: Path | None = None, env: dict | None = None
) -> subprocess.CompletedProcess:
    environ = {k: v for k, v in os.environ.items() if k != "GRADER_LAB"}
    return subprocess.run(
        [sys.executable, "-m", "grader", "--lab", str(MINI), *args],
        capture_output=True,
        text=True,
        timeout=600,
        cwd=cwd,
        env={**environ, **(env or {})},
    )


def submission(path: Path, **functions: str) -> Path:
    """The solution notebook with some functions replaced by other code."""
    nb = nbformat.read(SOLUTION, as_version=4)
    for name, source in functions.items():
        replace_function(nb, name, source)
    path.parent.mkdir(parents=True, exist_ok=True)
    nbformat.write(nb, path)
    return path


def test_build_check_finds_the_second_labs_student_notebook_up_to_date():
    done = grader("build", "--check")
    assert done.returncode == 0, done.stderr
    assert "is up to date" in done.stdout


def test_grade_gives_the_solution_full_marks_and_titles_the_page_with_the_lab(tmp_path):
    done = grader(
        "grade",
        str(SOLUTION),
        "--json",
        str(tmp_path / "r.json"),
        "--html",
        str(tmp_path / "r.html"),
    )
    assert done.returncode == 0, done.stderr
    report = json.loads((tmp_path / "r.json").read_text())
    assert (report["score"], report["max_score"]) == (4.0, 4.0)
    assert [q["id"] for q in report["questions"]] == ["Q1", "Q2"]
    assert [a["id"] for a in report["answers"]] == ["Q2.window"]
    assert (
        "<title>Mini lab feedback: mini_solution.ipynb</title>" in (tmp_path / "r.html").read_text()
    )


def test_a_mistake_costs_its_own_question_only_because_the_grader_lends_its_callee(tmp_path):
    notebook = submission(tmp_path / "mini.ipynb", standardise=WRONG_STANDARDISE)
    done = grader("grade", str(notebook), "--json", str(tmp_path / "r.json"))
    assert done.returncode == 0, done.stderr
    report = json.loads((tmp_path / "r.json").read_text())
    q1, q2 = report["questions"]
    values = next(t for t in q1["tests"] if t["name"] == "equals (x - mean) / std")
    assert values["status"] == "failed" and "divide by the standard deviation" in values["feedback"]
    assert (
        q2["score"] == q2["max_score"] == 2.0
    )  # moving_average ran with the reference standardise


def test_batch_writes_the_second_labs_gradebook(tmp_path):
    folder, out = tmp_path / "class", tmp_path / "graded"
    submission(folder / "ann" / "mini.ipynb")
    submission(folder / "ben" / "mini.ipynb", standardise=WRONG_STANDARDISE)
    done = grader("batch", str(folder), "--out", str(out), "-j", "2")
    assert done.returncode == 0, done.stdout + done.stderr
    with (out / "gradebook.csv").open(newline="") as source:
        rows = {row["file"]: row for row in csv.DictReader(source)}
    assert list(next(iter(rows.values())))[:5] == ["file", "Q1", "Q2", "total", "max"]
    assert "Q2.window" in next(iter(rows.values()))
    assert (rows["ann/mini.ipynb"]["total"], rows["ben/mini.ipynb"]["total"]) == ("4", "2.5")


def test_gradescope_zip_carries_the_lab_and_its_autograder_grades_with_it(tmp_path):
    out = tmp_path / "autograder.zip"
    done = grader("gradescope-zip", str(out))
    assert done.returncode == 0, done.stderr
    root = tmp_path / "autograder"
    with zipfile.ZipFile(out) as archive:
        names = set(archive.namelist())
        archive.extractall(root / "source")
    assert {"grader-lab", "labs/mini_lab/__init__.py", "labs/mini_lab/mini_solution.ipynb"} <= names
    assert (root / "source" / "grader-lab").read_text().strip() == "labs/mini_lab"
    for name in ("submission", "results"):
        (root / name).mkdir()
    submission(root / "submission" / "mini.ipynb", standardise=WRONG_STANDARDISE)
    results = run_autograder(root)  # as test_gradescope runs it: exit 0, a valid results.json
    assert results["score"] == 2.5
    assert any(t["name"].startswith("Q1: ") for t in results["tests"])


@pytest.fixture(scope="module")
def kit(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("mini-kit")
    done = grader("student-kit", str(folder / "kit.zip"))
    assert done.returncode == 0, done.stderr
    with zipfile.ZipFile(folder / "kit.zip") as archive:
        archive.extractall(folder / "kit")
    return folder / "kit"


def test_the_student_kit_holds_the_public_lab_and_no_hidden_test_or_solution(kit):
    names = {p.relative_to(kit).as_posix() for p in kit.rglob("*") if p.is_file()}
    assert {"mini.ipynb", "README.md", "grader/selfcheck.py", "mini_lab/questions/q1.py"} <= names
    assert {"mini_lab/probes/q1.py", "mini_lab/probes/q2.py"} <= names
    assert "mini_lab/hidden.py" not in names
    assert not [n for n in names if n.startswith("grader/reference") or "solution" in n]
    assert (kit / "mini.ipynb").read_bytes() == STUDENT.read_bytes()


def test_the_kits_self_check_runs_the_second_labs_public_tests(kit):
    code = (
        "import sys\n"
        "sys.meta_path[:] = [f for f in sys.meta_path if 'Editable' not in getattr(f, '__name__', '')]\n"
        "import os; os.environ['GRADER_LAB'] = 'mini_lab'\n"
        "import numpy as np\n"
        f"{WRONG_STANDARDISE}\n"
        "def moving_average(x, k):\n"
        "    return np.convolve(standardise(x), np.ones(k) / k, mode='valid')\n"
        "from grader.selfcheck import check\n"
        "import grader; print('grader from', grader.__file__)\n"
        "check('Q1'); check('Q2')\n"
    )
    environ = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "GRADER_LAB")}
    done = subprocess.run(
        [sys.executable, "-c", code],
        cwd=kit,
        capture_output=True,
        text=True,
        timeout=300,
        env=environ,
    )
    assert done.returncode == 0, done.stderr
    assert f"grader from {kit}" in done.stdout
    assert "Q1 self-check: 1 of 2 tests passed" in done.stdout
    assert (
        "Q2 self-check: 0 of 1 tests passed (1 more, hidden, run when you are graded)"
        in done.stdout
    )
    assert "likely cause: your standardise, which fails its own check" in done.stdout
