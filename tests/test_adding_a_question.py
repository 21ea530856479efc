"""A question is added in three files: a copy of the mini lab gets a Q3 from its question module
(`questions/q3.py`), its probe (`probes/q3.py`) and its cells in the solution notebook, nothing
else, and every verb takes it from there: build writes the student notebook and the docs' lists,
grade and batch score it, the gradebook has its column, the Gradescope zip and the student kit
carry it, and the kit's self-check runs it. Each verb runs as a TA runs it, in its own process."""

from __future__ import annotations

import csv
import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import nbformat
import pytest
from test_gradescope import run_autograder

pytestmark = pytest.mark.kernel  # every test here starts kernels or grader processes

MINI = Path(__file__).resolve().parent / "labs" / "mini_lab"

QUESTION_MODULE = '''"""Q3 rescale(x): (x - min) / (max - min), the values spread over [0, 1]."""

from __future__ import annotations

from typing import Any

import numpy as np

from grader.checks.common import Judges, Verdict
from grader.kernel_side.artefact_io import as_data, as_record
from grader.model.lab import Question, Test
from mini_lab.probes.records import Q1Inputs, Returned

IN_RANGE = "spans [0, 1]"
VALUES = "equals (x - min) / (max - min)"


def make_inputs(rng: np.random.Generator, reference: Any) -> dict[str, Any]:
    cases = [rng.normal(5.0, 3.0, size=int(n)).tolist() for n in rng.integers(5, 20, size=4)]
    return as_data(Q1Inputs(int(rng.integers(2**31)), {"rescale": 10.0}, cases))


def check_rescale(inputs: Q1Inputs, outputs: Returned) -> list[Verdict]:
    cases = [np.asarray(c) for c in inputs.cases]
    returned = [np.asarray(r if r is not None else [np.nan], float) for r in outputs.returned]
    if len(returned) < len(cases):
        return [Verdict.failed(IN_RANGE, "rescale did not return for every x"),
                Verdict.failed(VALUES, "rescale did not return for every x")]
    spans = all(np.isclose(r.min(), 0) and np.isclose(r.max(), 1) for r in returned)
    right = all(
        r.shape == c.shape and np.allclose(r, (c - c.min()) / (c.max() - c.min()))
        for r, c in zip(returned, cases, strict=True)
    )
    return [
        Verdict.passed(IN_RANGE) if spans else Verdict.failed(
            IN_RANGE, "its smallest value should be 0 and its largest 1"
        ),
        Verdict.passed(VALUES) if right else Verdict.failed(
            VALUES, "subtract the minimum, then divide by the range (max - min)"
        ),
    ]


def judges(inputs: dict[str, Any]) -> Judges:
    asked = as_record(Q1Inputs, inputs)
    return {"rescale": lambda out: check_rescale(asked, as_record(Returned, out))}


QUESTION = Question(
    id="Q3",
    tests=(Test(IN_RANGE, "rescale", 0.5), Test(VALUES, "rescale", 1.0)),
    make_inputs=make_inputs,
    judges=judges,
    probe="q3",
)
'''

PROBE = '''"""Q3 in the kernel: call rescale on each of the grader's arrays."""

from __future__ import annotations

from typing import Any

import numpy as np

from ..artefact_io import as_data, as_record
from .q1 import returned_values
from .records import Q1Inputs, Returned


def probe(namespace: dict[str, Any], data: dict[str, Any]) -> dict[str, Any]:
    inputs = as_record(Q1Inputs, data)
    calls = [(np.asarray(case),) for case in inputs.cases]
    values, error = returned_values(namespace, "rescale", calls, inputs.call_timeout["rescale"])
    return as_data(Returned({"rescale": error} if error else {}, values))
'''

SOLUTION_CELLS = [
    nbformat.v4.new_markdown_cell("## Q3\n\n`rescale(x)` spreads `x` over [0, 1]."),
    nbformat.v4.new_code_cell(
        "def rescale(x):\n"
        "    ### BEGIN SOLUTION\n"
        "    x = np.asarray(x, dtype=float)\n"
        "    return (x - x.min()) / (x.max() - x.min())\n"
        "    ### END SOLUTION"
    ),
    nbformat.v4.new_code_cell('check("Q3")'),
]
WRONG_RESCALE = "def rescale(x):\n    x = np.asarray(x, dtype=float)\n    return x / x.max()"
# The files the question was added in, relative to the lab: nothing else of the copy changes by hand.
WRITTEN = ("questions/q3.py", "probes/q3.py", "mini_solution.ipynb")


@pytest.fixture(scope="module")
def lab(tmp_path_factory) -> Path:
    """The mini lab with a Q3, written in its three files, and the lab's build run once."""
    folder = tmp_path_factory.mktemp("q3") / "mini_lab"
    shutil.copytree(MINI, folder, ignore=shutil.ignore_patterns("__pycache__"))
    (folder / "questions" / "q3.py").write_text(QUESTION_MODULE)
    (folder / "probes" / "q3.py").write_text(PROBE)
    nb = nbformat.read(folder / "mini_solution.ipynb", as_version=4)
    nb.cells.extend(SOLUTION_CELLS)
    nbformat.write(nb, folder / "mini_solution.ipynb")
    built = grader(folder, "build")
    assert built.returncode == 0, built.stderr
    return folder


def grader(lab: Path, *args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    environ = {k: v for k, v in os.environ.items() if k != "GRADER_LAB"}
    return subprocess.run(
        [sys.executable, "-m", "grader", "--lab", str(lab), *args],
        capture_output=True,
        text=True,
        timeout=600,
        cwd=cwd,
        env=environ,
    )


def submission(lab: Path, path: Path, rescale: str | None = None) -> Path:
    """The lab's solution notebook, with rescale replaced when given."""
    nb = nbformat.read(lab / "mini_solution.ipynb", as_version=4)
    for cell in nb.cells:
        if rescale and cell.cell_type == "code" and cell.source.startswith("def rescale("):
            cell.source = rescale
    path.parent.mkdir(parents=True, exist_ok=True)
    nbformat.write(nb, path)
    return path


def test_only_the_three_files_were_written_by_hand(lab):
    """Besides the three files, the copy differs from the mini lab only where build wrote."""
    changed = {
        p.relative_to(lab).as_posix()
        for p in lab.rglob("*")
        if p.is_file()
        and "__pycache__" not in p.parts
        and (
            not (MINI / p.relative_to(lab)).is_file()
            or (MINI / p.relative_to(lab)).read_bytes() != p.read_bytes()
        )
    }
    assert changed == {*WRITTEN, "student/mini.ipynb", "README.md"}


def test_build_writes_the_student_notebook_and_the_lists(lab):
    student = nbformat.read(lab / "student" / "mini.ipynb", as_version=4)
    sources = [c.source for c in student.cells]
    assert any(
        s.startswith("def rescale(x):") and "raise NotImplementedError" in s for s in sources
    )
    assert 'check("Q3")' in sources
    assert not any("x.max() - x.min()" in s for s in sources)
    readme = (lab / "README.md").read_text()
    assert "5.5 in all: Q1 2, Q2 2, Q3 1.5" in readme
    assert '`check("Q1")` (and Q2, Q3)' in readme
    assert "file,Q1,Q2,Q3,total,max," in readme
    done = grader(lab, "build", "--check")
    assert done.returncode == 0, done.stderr


def test_grade_scores_the_new_question(lab, tmp_path):
    right = grader(
        lab,
        "grade",
        str(submission(lab, tmp_path / "a" / "mini.ipynb")),
        "--json",
        str(tmp_path / "a.json"),
    )
    assert right.returncode == 0, right.stderr
    report = json.loads((tmp_path / "a.json").read_text())
    assert [q["id"] for q in report["questions"]] == ["Q1", "Q2", "Q3"]
    assert (report["score"], report["max_score"]) == (5.5, 5.5)
    assert "Q3" in right.stdout

    wrong = submission(lab, tmp_path / "b" / "mini.ipynb", WRONG_RESCALE)
    done = grader(lab, "grade", str(wrong), "--json", str(tmp_path / "b.json"))
    assert done.returncode == 0, done.stderr
    q3 = json.loads((tmp_path / "b.json").read_text())["questions"][2]
    assert q3["score"] == 0
    feedback = {t["name"]: t["feedback"] for t in q3["tests"]}
    assert "subtract the minimum" in feedback["equals (x - min) / (max - min)"]


def test_batch_and_gradebook_have_its_column(lab, tmp_path):
    folder, out = tmp_path / "class", tmp_path / "graded"
    submission(lab, folder / "ann" / "mini.ipynb")
    submission(lab, folder / "ben" / "mini.ipynb", WRONG_RESCALE)
    done = grader(lab, "batch", str(folder), "--out", str(out), "-j", "2")
    assert done.returncode == 0, done.stdout + done.stderr
    again = grader(lab, "gradebook", str(out))
    assert again.returncode == 0, again.stderr
    with (out / "gradebook.csv").open(newline="") as source:
        rows = {row["file"]: row for row in csv.DictReader(source)}
    assert list(rows["ann/mini.ipynb"])[:6] == ["file", "Q1", "Q2", "Q3", "total", "max"]
    assert (rows["ann/mini.ipynb"]["Q3"], rows["ben/mini.ipynb"]["Q3"]) == ("1.5", "0")


def test_the_gradescope_zip_carries_it_and_grades_it(lab, tmp_path):
    out = tmp_path / "autograder.zip"
    done = grader(lab, "gradescope-zip", str(out))
    assert done.returncode == 0, done.stderr
    root = tmp_path / "autograder"
    with zipfile.ZipFile(out) as archive:
        names = set(archive.namelist())
        archive.extractall(root / "source")
    assert {"labs/mini_lab/questions/q3.py", "labs/mini_lab/probes/q3.py"} <= names
    for name in ("submission", "results"):
        (root / name).mkdir()
    submission(lab, root / "submission" / "mini.ipynb", WRONG_RESCALE)
    results = run_autograder(root)
    assert results["score"] == 4.0
    assert any(t["name"].startswith("Q3: ") for t in results["tests"])


def test_the_student_kit_carries_it_and_its_self_check_runs_it(lab, tmp_path):
    done = grader(lab, "student-kit", str(tmp_path / "kit.zip"))
    assert done.returncode == 0, done.stderr
    kit = tmp_path / "kit"
    with zipfile.ZipFile(tmp_path / "kit.zip") as archive:
        archive.extractall(kit)
    assert (kit / "mini_lab" / "questions" / "q3.py").is_file()
    assert (kit / "mini_lab" / "probes" / "q3.py").is_file()
    assert "lab's questions: Q1, Q2 and Q3" in (kit / "README.md").read_text()
    code = (
        "import sys\n"
        "sys.meta_path[:] = [f for f in sys.meta_path if 'Editable' not in getattr(f, '__name__', '')]\n"
        "import os; os.environ['GRADER_LAB'] = 'mini_lab'\n"
        "import numpy as np\n"
        f"{WRONG_RESCALE}\n"
        "from grader.selfcheck import check\n"
        "check('Q3')\n"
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
    assert "Q3 self-check: 0 of 2 tests passed" in done.stdout
    assert "subtract the minimum" in done.stdout
