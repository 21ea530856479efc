"""The Gradescope autograder zip, and its `run_autograder` run end to end in a folder laid out like
/autograder (source/ from the zip, submission/, results/), checked against Gradescope's format."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import zipfile
from importlib import metadata
from pathlib import Path

import jsonschema
import nbformat
import pytest
from lab3 import DEFAULT_SOLUTION, LAB, max_score
from nbformat.v4 import new_code_cell, new_notebook

from grader.answers import solution_answers
from grader.cli import gradescope_zip
from grader.gradescope import autograde
from grader.gradescope.results import gradescope_results
from grader.model import results as report

SCHEMA = json.loads(
    (Path(__file__).parent / "schemas" / "gradescope-results.schema.json").read_text()
)
BASH = shutil.which("bash") or "/bin/bash"


def validate(results: dict) -> None:
    jsonschema.Draft202012Validator(SCHEMA).validate(results)


@pytest.fixture(scope="module")
def autograder_zip(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("zip") / "autograder.zip"
    assert gradescope_zip.main([str(out)]) == 0
    return out


@pytest.fixture
def root(tmp_path, autograder_zip) -> Path:
    """/autograder as Gradescope lays it out: the zip unpacked in source/, and empty folders."""
    root = tmp_path / "autograder"
    with zipfile.ZipFile(autograder_zip) as archive:
        archive.extractall(root / "source")
    for name in ("submission", "results"):
        (root / name).mkdir()
    return root


def run_autograder(root: Path, **env: str) -> dict:
    """Run the zip's own run_autograder with bash; the grader is imported from source/ only."""
    environ = {
        "PATH": os.environ["PATH"],
        "HOME": os.environ.get("HOME", "/tmp"),
        "AUTOGRADER_ROOT": str(root),
        "GRADER_PYTHON": sys.executable,
        "GRADER_RUN_AS": "",  # tests may run as root, but there is no `student` user here
        "PYTHONPATH": str(root / "source"),
        **env,
    }
    environ = {k: v for k, v in environ.items() if v is not None}
    script = root / "source" / "run_autograder"
    done = subprocess.run(
        [BASH, str(script)], cwd=root, env=environ, capture_output=True, timeout=900
    )
    assert done.returncode == 0, done.stderr.decode()
    results = json.loads((root / "results" / "results.json").read_text(encoding="utf-8"))
    validate(results)
    return results


# ---- the zip -------------------------------------------------------------------------------


def test_the_zip_has_the_scripts_at_its_root_and_the_kit_beside_them(autograder_zip):
    with zipfile.ZipFile(autograder_zip) as archive:
        infos = {i.filename: i for i in archive.infolist()}
    for script in ("setup.sh", "run_autograder"):
        assert (infos[script].external_attr >> 16) & 0o111, f"{script} is not executable"
    for name in [
        "pyproject.toml",
        "solutions/lab3_solution.ipynb",
        "grader/__init__.py",
        "grader/cli/grade.py",
        "grader/gradescope/autograde.py",
        "grader/labs/lab3/questions/q2.py",
        "grader/model/lab.py",
        "grader-lab",
        "tested-versions.txt",
    ]:
        assert name in infos, name
    assert not [n for n in infos if "__pycache__" in n or n.endswith(".pyc")]
    allowed = ("setup.sh", "run_autograder", "pyproject.toml", "README.md", "grader", "solutions/")
    allowed += ("tested-versions.txt",)
    assert all(n.startswith(allowed) for n in infos), sorted(infos)


def test_the_zip_is_the_same_every_time(tmp_path, autograder_zip):
    again = tmp_path / "again.zip"
    assert gradescope_zip.main([str(again)]) == 0
    assert again.read_bytes() == autograder_zip.read_bytes()


@pytest.mark.kernel
def test_the_scripts_are_valid_bash(root):
    for script in ("setup.sh", "run_autograder"):
        done = subprocess.run([BASH, "-n", str(root / "source" / script)], capture_output=True)
        assert done.returncode == 0, done.stderr.decode()


def test_the_zip_pins_the_versions_this_environment_grades_with(root):
    pins = (root / "source" / "tested-versions.txt").read_text().splitlines()
    wanted = {
        name: metadata.version(name).split("+")[0] for name in ("torch", "numpy", "gymnasium")
    }
    for name, version in wanted.items():
        assert f"{name}=={version}" in pins  # torch's local label (+cpu) left to pip's match


PIP_RECORDER = """#!/usr/bin/env bash
# a stand-in for the venv's python: records `-m pip ...` calls, runs nothing else
if [[ "$1" == "-m" && "$2" == "pip" ]]; then echo "${@:3}" >> "$PIP_CALLS"; exit 0; fi
exit 0
"""


def test_setup_installs_the_tested_cpu_torch_then_the_kit_pinned_alike(root, tmp_path):
    # setup.sh's install steps, run with pip recorded instead of run (and the rest of the image's
    # steps, apt-get and the smoke test, left out).
    text = (root / "source" / "setup.sh").read_text()
    start, end = text.index("PINS="), text.index("# 3. The unprivileged user")
    venv = tmp_path / "venv"
    (venv / "bin").mkdir(parents=True)
    python = venv / "bin" / "python"
    python.write_text(PIP_RECORDER)
    python.chmod(0o755)
    calls = tmp_path / "pip-calls"
    script = f"SOURCE={root / 'source'}\nVENV={venv}\n" + text[start:end]
    done = subprocess.run(
        [BASH, "-euo", "pipefail", "-c", script],
        env={"PIP_CALLS": str(calls), "PATH": "/usr/bin:/bin"},
    )
    assert done.returncode == 0
    torch_pin = f"torch=={metadata.version('torch').split('+')[0]}"
    assert calls.read_text().splitlines() == [
        f"install {torch_pin} --index-url https://download.pytorch.org/whl/cpu",
        f"install -c {root / 'source' / 'tested-versions.txt'} -e {root / 'source'}",
    ]
    assert "useradd" in text and "student" in text
    assert "--fail-under" in text  # the image build fails if the solution loses points


def test_a_report_names_the_versions_that_differ_from_the_tested_ones(tmp_path):
    from grader.reports.environment import TESTED_FILE, fingerprint

    assert "untested" not in fingerprint(
        root=tmp_path
    )  # no record of what was tested: nothing said
    numpy_now = metadata.version("numpy")
    (tmp_path / TESTED_FILE).write_text(
        f"numpy==0.0.1\ntorch=={metadata.version('torch').split('+')[0]}\n"
    )
    found = fingerprint(root=tmp_path)
    assert found["untested"] == f"numpy {numpy_now} (tested with 0.0.1)"


def test_outside_a_checkout_the_zip_is_refused(tmp_path):
    with pytest.raises(FileNotFoundError, match="not a checkout"):
        gradescope_zip.write_zip(tmp_path / "x.zip", LAB, kit=tmp_path)


# ---- the schema itself ---------------------------------------------------------------------


def test_the_schema_is_valid_and_not_vacuous():
    jsonschema.Draft202012Validator.check_schema(SCHEMA)
    good = {"score": 1.0, "tests": [{"name": "t", "score": 1, "visibility": "after_published"}]}
    validate(good)
    for bad in [
        {"tests": [{"name": "no score anywhere"}]},
        {"score": 1, "visibility": "sometimes"},
        {"score": 1, "tests": [{"score": 1, "status": "ok"}]},
        {"score": "1"},
        {"score": 1, "scroe": 2},
    ]:
        with pytest.raises(jsonschema.ValidationError):
            validate(bad)


# ---- run_autograder, end to end ------------------------------------------------------------


def written(results: dict) -> list[dict]:
    """The written answers' entries of a results.json (the rest are the rubric's tests)."""
    return [t for t in results["tests"] if t["name"].startswith("Written ")]


@pytest.mark.kernel
def test_the_solution_gets_full_marks_with_hidden_tests_after_publication(root):
    shutil.copy(DEFAULT_SOLUTION, root / "submission" / "lab3.ipynb")
    results = run_autograder(root)
    names = {t["name"]: t for t in results["tests"] if t not in written(results)}
    assert len(names) == len(LAB.tests)
    specs, _ = solution_answers(DEFAULT_SOLUTION)
    answers = written(results)
    assert [t["name"].split(":")[0] for t in answers] == [f"Written {s.id}" for s in specs]
    assert all(t["status"] == "passed" and t["output"] for t in answers)
    for declared, item in LAB.tests:
        test = names[f"{declared.id}: {item.name}"]
        assert test["visibility"] == ("after_published" if item.hidden else "visible")
        assert test["max_score"] == item.points
    assert results["score"] == max_score(), [t for t in results["tests"] if t["status"] != "passed"]


@pytest.mark.kernel
def test_no_notebook_still_gives_a_result_with_a_visible_message(root):
    (root / "submission" / "lab3.py").write_text("print('wrong file')\n")
    results = run_autograder(root)
    assert results["score"] == 0
    assert "No notebook" in results["output"] and results["visibility"] == "visible"


@pytest.mark.kernel
def test_a_notebook_that_kills_its_grader_still_gives_a_result(root):
    # Only an unisolated kernel can reach its grader: this stands for a grader that crashes.
    cell = new_code_cell("import os, signal\nos.kill(os.getppid(), signal.SIGKILL)")
    nbformat.write(new_notebook(cells=[cell]), root / "submission" / "lab3.ipynb")
    results = run_autograder(root, GRADER_ISOLATION="none")
    assert results["score"] == 0 and "could not be graded" in results["output"]
    rubric_tests = [t for t in results["tests"] if t not in written(results)]
    assert len(rubric_tests) == len(LAB.tests) and all(t["score"] == 0 for t in results["tests"])


@pytest.mark.kernel
def test_without_python_the_shell_still_writes_a_result(root):
    shutil.copy(DEFAULT_SOLUTION, root / "submission" / "lab3.ipynb")
    results = run_autograder(root, PATH=str(root / "no-such-bin"), GRADER_PYTHON=None)
    assert results["score"] == 0 and "autograder itself failed" in results["output"]


@pytest.mark.kernel
def test_a_broken_kit_still_gives_a_result(root):
    shutil.copy(DEFAULT_SOLUTION, root / "submission" / "lab3.ipynb")
    (root / "source" / "grader" / "gradescope" / "autograde.py").write_text("raise SystemExit(3)\n")
    results = run_autograder(root)
    assert results["score"] == 0 and "exit status 3" in results["output"]


# ---- the Python side, in process -----------------------------------------------------------


def test_the_kernel_runs_as_student_only_when_the_grader_is_root():
    assert autograde.run_as({}, euid=0) == "student"
    assert autograde.run_as({"GRADER_RUN_AS": "nobody"}, euid=0) == "nobody"
    assert autograde.run_as({"GRADER_RUN_AS": ""}, euid=0) is None
    assert autograde.run_as({}, euid=1000) is None
    argv = autograde.grade_command(Path("nb.ipynb"), Path("r.json"), LAB, "student")
    assert argv[-2:] == ["--run-as", "student"] and "--gradescope" in argv


def test_with_several_notebooks_lab3_is_graded_and_the_student_told(tmp_path):
    for name in [
        "scratch.ipynb",
        "lab3.ipynb",
        "old/lab3-v1.ipynb",
        ".ipynb_checkpoints/lab3.ipynb",
    ]:
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text("{}")
    chosen, note = autograde.find_notebook(tmp_path, LAB)
    assert chosen == tmp_path / "lab3.ipynb"
    assert "3 notebooks" in note and "graded lab3.ipynb" in note
    assert autograde.find_notebook(tmp_path / "old", LAB) == (
        tmp_path / "old" / "lab3-v1.ipynb",
        "",
    )


# ---- written answers in results.json -------------------------------------------------------

ATTACK = "Yes <script>alert(1)</script> [x](javascript:alert(1))\n\n$\\theta$ grows"


def graded_with_answers() -> report.GradingResults:
    tests = (report.TestResult("sensible action", 2.0, 2.0, "passed"),)
    answers = (
        report.WrittenAnswer(
            "Q5.believable", "**Question.** Does it look believable?", ATTACK, "answered"
        ),
        report.WrittenAnswer("Q5.uses", "**Question.** Where could it be used?", "", "unanswered"),
        report.WrittenAnswer("Q6.best_loss", "**Question.** Which loss wins?", "", "not_found"),
    )
    execution = report.ExecutionResult("ok", 2.0, isolation="bwrap")
    return report.GradingResults(
        "lab3.ipynb", (report.QuestionResult("Q2", tests),), execution, "0.1.0", answers
    )


def test_each_written_answer_is_a_zero_point_visible_entry_for_manual_grading():
    results = gradescope_results(graded_with_answers())
    validate(results)
    assert results["score"] == 2.0  # the written answers move no automatic point
    by_name = {t["name"]: t for t in results["tests"]}
    believable = by_name["Written Q5.believable: Does it look believable?"]
    assert believable["output"] == ATTACK  # as typed ...
    assert believable["output_format"] == "text"  # ... and shown as text: nothing in it renders
    assert (believable["score"], believable["max_score"], believable["status"]) == (0, 0, "passed")
    unanswered = by_name["Written Q5.uses: Where could it be used?"]
    assert unanswered["status"] == "failed"
    assert unanswered["output"] == "unanswered: still the placeholder"
    not_found = by_name["Written Q6.best_loss: Which loss wins?"]
    assert not_found["status"] == "failed" and not_found["output"].startswith("not found:")
    assert all(t["visibility"] == "visible" for t in written(results))
    assert [t["name"] for t in results["tests"]][0] == "Q2: sensible action"  # the rubric's first


def test_a_report_without_answers_has_no_written_entries():
    results = gradescope_results(
        report.GradingResults("lab3.ipynb", (), report.ExecutionResult("invalid_notebook", 0.0))
    )
    validate(results)
    assert written(results) == []
