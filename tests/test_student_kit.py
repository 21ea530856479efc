"""`python -m grader student-kit OUT.zip`: the notebook and the self-check for students, with no
solution and no hidden test in it, and a self-check that works from the kit alone."""

from __future__ import annotations

import ast
import re
import subprocess
import sys
import textwrap
import zipfile
from pathlib import Path

import nbformat
import pytest
from lab3 import DEFAULT_SOLUTION, DEFAULT_STUDENT, GRADED_FUNCTIONS, LAB, REPO_ROOT

from grader.answers import declared_answers
from grader.answers.declared import MARKERS
from grader.authoring import student_kit
from grader.cli import main
from grader.model.lab import Question
from grader.reference import load_reference

pytestmark = pytest.mark.kernel  # kernels' work: the kit's processes, or probes run here

HIDDEN_TESTS = LAB.root / "hidden"


@pytest.fixture(scope="module")
def kit_zip(tmp_path_factory) -> Path:
    """The kit as the CLI writes it (built once: each build imports the self-check afresh)."""
    out = tmp_path_factory.mktemp("kit") / "lab3-student-kit.zip"
    assert main(["student-kit", str(out)]) == 0
    return out


@pytest.fixture(scope="module")
def kit(kit_zip) -> Path:
    """The kit, unzipped into a folder of its own."""
    folder = kit_zip.parent / "unzipped"
    with zipfile.ZipFile(kit_zip) as archive:
        archive.extractall(folder)
    return folder


def kit_texts(kit: Path) -> dict[str, str]:
    return {p.relative_to(kit).as_posix(): p.read_text() for p in kit.rglob("*") if p.is_file()}


def test_the_kit_holds_the_student_notebook_a_readme_and_the_self_check(kit):
    names = set(kit_texts(kit))
    assert {
        "lab3.ipynb",
        "README.md",
        "grader/selfcheck.py",
        "grader/labs/lab3/questions/q5.py",
        "grader/labs/lab3/probes/q5.py",
    } <= names
    assert (kit / "lab3.ipynb").read_bytes() == DEFAULT_STUDENT.read_bytes()
    assert not [n for n in names if n.startswith(("grader/reference", "grader/labs/lab3/hidden"))]
    assert not [n for n in names if n.startswith(("solutions", "grader/cli", "grader/gradescope"))]


def solution_lines() -> set[str]:
    """The solution's own code: every line between the solution notebook's markers that is long
    enough to be told apart from the grader's feedback (which quotes `loss.item()` and the like)."""
    begin, end = MARKERS["code"]
    lines, inside = set(), False
    for cell in nbformat.read(DEFAULT_SOLUTION, as_version=4).cells:
        if cell.cell_type != "code":
            continue
        for line in cell.source.splitlines():
            stripped = line.strip()
            if stripped in (begin, end):
                inside = stripped == begin
            elif inside and len(stripped) > 30 and not stripped.startswith("#"):
                lines.add(stripped)
    return lines


def test_no_answer_of_the_solution_is_in_the_kit(kit):
    answers = solution_lines()
    assert len(answers) > 10  # the solution does have answers to look for
    # The notebook is the student notebook (the first test), whose stubs test_build checks.
    texts = {name: text for name, text in kit_texts(kit).items() if name != "lab3.ipynb"}
    leaked = {(name, line) for name, text in texts.items() for line in answers if line in text}
    assert leaked == set()
    for function in GRADED_FUNCTIONS:
        source = load_reference(LAB).functions[function]
        assert not any(source in text for text in texts.values()), function


MARKER_LINES = {marker for pair in MARKERS.values() for marker in pair}


def slices(text: str, width: int = 40) -> list[str]:
    """Distinctive 40-character slices of `text`, whitespace collapsed: its start, middle, end."""
    flat = " ".join(text.split())
    if len(flat) <= width:
        return [flat]
    middle = (len(flat) - width) // 2
    return [flat[:width], flat[middle : middle + width], flat[-width:]]


def test_no_model_answer_marking_note_or_marker_is_in_any_file_of_the_kit(kit_zip):
    specs = declared_answers(nbformat.read(DEFAULT_SOLUTION, as_version=4))
    secrets = {}
    for spec in specs:
        assert spec.model_answer and spec.notes, spec.id  # the solution has them to look for
        for part, text in (("model answer", spec.model_answer), ("notes", spec.notes)):
            for piece in slices(text):
                secrets[piece] = f"{spec.id} {part}"
    assert len(specs) >= 7 and len(secrets) >= 3 * len(specs)
    # Every file of the zip itself, read as bytes and as the JSON-escaped text a notebook holds.
    with zipfile.ZipFile(kit_zip) as archive:
        files = {name: archive.read(name).decode("utf-8") for name in archive.namelist()}
    assert {"lab3.ipynb", "README.md", "grader/selfcheck.py", "grader/answers/extract.py"} <= set(
        files
    )
    leaks = []
    for name, raw in files.items():
        texts = [" ".join(raw.split())]
        if name.endswith(".ipynb"):  # the notebook's cells as the student sees them, too
            nb = nbformat.reads(raw, as_version=4)
            texts.append(" ".join(" ".join(c.source for c in nb.cells).split()))
            texts.append(" ".join(str(nb.metadata).split()))
        for text in texts:
            leaks += [(name, why) for piece, why in secrets.items() if piece in text]
        if not name.endswith(".py") and "BEGIN SOLUTION" in raw:
            leaks.append((name, "solution marker"))
        # The answer modules name the markers (to strip them); none holds a marker line, the
        # way build reads a region's start or end.
        leaks += [
            (name, "marker line") for line in raw.splitlines() if line.strip() in MARKER_LINES
        ]
    assert leaks == []


def test_the_secret_scan_would_see_a_leak():
    # The slices are what a leak would contain: a notebook cell holding a model answer has them.
    (spec, *_) = declared_answers(nbformat.read(DEFAULT_SOLUTION, as_version=4))
    leaked = " ".join(f"some words {spec.model_answer} more words".split())
    assert all(piece in leaked for piece in slices(spec.model_answer))
    assert all(len(piece) == 40 for piece in slices(spec.model_answer))
    solution_cell = next(
        c.source for c in nbformat.read(DEFAULT_SOLUTION, as_version=4).cells if "BEGIN" in c.source
    )
    assert any(line.strip() in MARKER_LINES for line in solution_cell.splitlines())


def test_no_hidden_test_is_in_the_kit(kit):
    hidden_names = set()
    for module in HIDDEN_TESTS.glob("q*.py"):
        for node in ast.parse(module.read_text()).body:
            if isinstance(node, ast.FunctionDef) and node.name not in ("make_inputs", "judges"):
                hidden_names.add(node.name)
            if isinstance(node, ast.Assign):
                hidden_names.update(t.id for t in node.targets if isinstance(t, ast.Name))
    assert {"predicts_well_verdict", "custom_trains_verdict", "GOOD_MODEL"} <= hidden_names
    code = "\n".join(t for n, t in kit_texts(kit).items() if n.endswith(".py"))
    assert sorted(name for name in hidden_names if name in code) == []


# A student's script in the kit's folder: the editable install of the full kit is taken off the
# import path first, as on a student's machine, where only the kit is.
STUDENT_SCRIPT = """
import importlib.util
import sys

sys.meta_path[:] = [f for f in sys.meta_path if "Editable" not in getattr(f, "__name__", "")]
import grader
from grader.selfcheck import check

print("grader from", grader.__file__)
for name in ("grader.reference", "grader.labs.lab3.hidden"):
    assert importlib.util.find_spec(name) is None, name

{functions}

for question in {questions}:
    check(question)

{mistakes}

check("Q5")
check("answers")
check("env")
"""


def all_public_passed(question: Question) -> str:
    """The self-check's first line for `question` when every public test passed."""
    public = sum(not t.hidden for t in question.tests)
    hidden = len(question.tests) - public
    more = f" ({hidden} more, hidden, run when you are graded)" if hidden else ""
    return f"{question.id} self-check: {public} of {public} tests passed{more}"


NO_ZERO_GRAD = """
def train_step(model, optimiser, loss_fn, inputs, targets):
    loss = loss_fn(model(inputs), targets)
    loss.backward()
    optimiser.step()
    return loss.item()
"""


def test_the_self_check_runs_from_the_kit_alone(kit):
    functions = load_reference(LAB).source_of(*GRADED_FUNCTIONS)
    script = kit / "student.py"
    script.write_text(
        textwrap.dedent(STUDENT_SCRIPT).format(
            functions=functions, mistakes=NO_ZERO_GRAD, questions=LAB.question_ids
        )
    )
    done = subprocess.run(
        [sys.executable, str(script)], cwd=kit, capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 0, done.stderr
    out = done.stdout
    assert f"grader from {kit / 'grader' / '__init__.py'}" in out
    for line in [
        *map(all_public_passed, LAB.questions),
        "Q5 self-check: 4 of 5 tests passed",
        "FAIL train_step: second step matches (gradients reset)",
        "call optimiser.zero_grad() at the start of train_step",
        "here train_model calls your own train_step",
        # the kit's own untouched notebook, lab3.ipynb beside the script: nothing answered yet
        "Written answers in lab3.ipynb as last saved: 0 of 4 required answered; optional: 0 of 3",
        "TODO  Q5.believable: unanswered: still the placeholder",
        "This is your own kernel, running Python ",
    ]:
        assert line in out
    assert "could not run" not in out


def test_a_self_check_that_would_ship_hidden_tests_is_refused(monkeypatch, tmp_path):
    leaky = [*student_kit.self_check_modules(LAB), "grader.labs.lab3.hidden.q5"]
    monkeypatch.setattr(student_kit, "self_check_modules", lambda lab: leaky)
    with pytest.raises(student_kit.StudentKitError, match="grader.labs.lab3.hidden"):
        student_kit.write_student_kit(tmp_path / "kit.zip", LAB)
    assert not (tmp_path / "kit.zip").exists()


def test_the_same_kit_gives_the_same_zip(kit_zip, tmp_path):
    again = tmp_path / "again.zip"
    student_kit.write_student_kit(again, LAB)
    assert again.read_bytes() == kit_zip.read_bytes()


def test_the_cli_wants_a_zip_name(tmp_path, capsys):
    assert main(["student-kit", str(tmp_path / "kit")]) == 2
    assert "name it OUT.zip" in capsys.readouterr().err


def install_commands(text: str) -> list[str]:
    return [line.strip() for line in text.splitlines() if line.strip().startswith("pip install")]


NEEDED = ("torch>=2.4", "gymnasium[classic-control]", "moviepy", "matplotlib", "jupyterlab")


def test_the_kit_readme_installs_everything_with_one_command_and_torch_s_cpu_build(kit):
    text = (kit / "README.md").read_text()
    command, fallback = install_commands(text)
    # torch alone from torch's CPU index (no CUDA build), giving up on it soon, then the rest
    first, second = command.split(" && ")
    assert first.endswith('--index-url https://download.pytorch.org/whl/cpu "torch>=2.4"')
    assert "--timeout 10 --retries 1" in first
    assert "download.pytorch.org" not in second  # PyPI alone: never looked up package by package
    for needed in NEEDED:
        assert f'"{needed}"' in second or f" {needed}" in second, needed
    assert "cu1" not in text.lower()  # one line for every machine, none for a GPU
    assert "torch is usually installed already" in text  # and what to do in a course's Jupyter
    assert '%pip install "gymnasium[classic-control]" moviepy' in text


def test_beside_it_the_kit_readme_says_what_to_run_where_torch_s_index_is_out_of_reach(kit):
    text = " ".join((kit / "README.md").read_text().split())
    _, fallback = install_commands((kit / "README.md").read_text())
    assert "index" not in fallback and "download.pytorch.org" not in fallback
    for needed in NEEDED:
        assert needed in fallback, needed
    assert "If torch's index cannot be reached" in text
    assert "not retry for 20 minutes" in text  # why --timeout and --retries are there
    # the sizes, both builds, measured (torch 2.13's CPU wheel; 2.14's CUDA build with its libraries)
    assert "about 190 MB to download and 0.75 GB installed" in text
    assert "about 2.9 GB to download and 6 GB installed" in text
    assert "first cell says in one line which build" in text
    assert "too short to earn their marks" in text  # check("answers"), as it now says


def test_both_readmes_give_the_same_measured_run_time(kit):
    pattern = r"Running every cell takes about ([\w ]+?) on a 2-core laptop"
    kit_time = re.search(pattern, (kit / "README.md").read_text())
    repo_time = re.search(pattern, re.sub(r"\s+", " ", (REPO_ROOT / "README.md").read_text()))
    assert kit_time and repo_time and kit_time[1] == repo_time[1] == "30 seconds"
