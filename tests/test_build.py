"""The authoring layer: the student notebook is generated from the solution notebook."""

from __future__ import annotations

import ast
import re
import shutil
from pathlib import Path

import nbformat
import pytest
from lab3 import DEFAULT_SOLUTION, DEFAULT_STUDENT
from nbclient import NotebookClient
from nbclient.exceptions import CellExecutionError
from nbformat.v4 import new_code_cell, new_markdown_cell, new_notebook

from grader.answers.declared import MARKERS
from grader.authoring import (
    MarkerError,
    build_student_notebook,
    is_up_to_date,
    write_student_notebook,
)
from grader.cli.build import main

FIXTURES = Path(__file__).parent / "fixtures" / "authoring"
CALLS_SIMPLE_POLICY = re.compile(r"(?<!def )\bsimple_policy\(")
STUBBED_FUNCTIONS = [
    "simple_policy",
    "collect_data",
    "train_step",
    "train_model",
    "mse_loss",
    "custom_loss",
    "collect_long_data",
]


@pytest.fixture(scope="module")
def solution() -> nbformat.NotebookNode:
    return nbformat.read(DEFAULT_SOLUTION, as_version=4)


@pytest.fixture(scope="module")
def student() -> nbformat.NotebookNode:
    return nbformat.read(DEFAULT_STUDENT, as_version=4)


def regions(notebook: nbformat.NotebookNode) -> tuple[list[list[str]], set[str]]:
    # The stripped lines inside each region, and the stripped lines outside every region.
    inside: list[list[str]] = []
    outside: set[str] = set()
    for cell in notebook.cells:
        begin, end = MARKERS.get(cell.cell_type, (None, None))
        current: list[str] | None = None
        for line in (line.strip() for line in cell.source.splitlines()):
            if line == begin:
                current = []
            elif line == end and current is not None:
                inside.append(current)
                current = None
            elif current is not None:
                current.append(line)
            else:
                outside.add(line)
    return inside, outside


# --- The committed student notebook is exactly what build makes -------------------------------


def test_committed_student_notebook_is_up_to_date(capsys: pytest.CaptureFixture[str]) -> None:
    assert is_up_to_date(DEFAULT_SOLUTION, DEFAULT_STUDENT)
    assert main(["--check"]) == 0
    assert "is up to date" in capsys.readouterr().out


def test_check_fails_on_a_stale_or_missing_copy(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    stale = tmp_path / "lab3.ipynb"
    stale.write_text(
        DEFAULT_STUDENT.read_text(encoding="utf-8").replace("Lab 3", "Lab 2"), encoding="utf-8"
    )
    assert not is_up_to_date(DEFAULT_SOLUTION, stale)
    assert main(["--check", "--student", str(stale)]) == 1
    assert "is out of date" in capsys.readouterr().err

    missing = tmp_path / "missing.ipynb"
    assert main(["--check", "--student", str(missing)]) == 1
    message = capsys.readouterr().err
    assert "is missing" in message and "python -m grader build" in message
    assert not missing.exists()  # --check writes nothing


def test_build_writes_once_then_is_up_to_date(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    target = tmp_path / "notebooks" / "lab3.ipynb"
    assert main(["--student", str(target)]) == 0
    assert capsys.readouterr().out.startswith("wrote ")
    assert target.read_bytes() == DEFAULT_STUDENT.read_bytes()
    assert main(["--student", str(target)]) == 0
    assert capsys.readouterr().out.strip().endswith("is up to date")
    assert write_student_notebook(DEFAULT_SOLUTION, target) is False


# --- What the student notebook contains -------------------------------------------------------


def test_no_solution_line_leaks(
    solution: nbformat.NotebookNode, student: nbformat.NotebookNode
) -> None:
    inside, outside = regions(solution)
    assert len(inside) == 14  # 7 code and 7 markdown regions (the written answers)
    student_lines = {line.strip() for cell in student.cells for line in cell.source.splitlines()}
    # A line is trivial if it is short or also appears outside the regions (e.g. `done = False`).
    leaks = [
        line
        for region in inside
        for line in region
        if len(line) > 3 and line not in outside and line in student_lines
    ]
    assert leaks == []
    assert "SOLUTION" not in DEFAULT_STUDENT.read_text(encoding="utf-8")


@pytest.mark.parametrize("name", STUBBED_FUNCTIONS)
def test_each_stubbed_function_exists_and_raises(student: nbformat.NotebookNode, name: str) -> None:
    functions = [
        node
        for cell in student.cells
        if cell.cell_type == "code" and f"def {name}(" in cell.source
        for node in ast.parse(cell.source).body
        if isinstance(node, ast.FunctionDef) and node.name == name
    ]
    assert len(functions) == 1, f"def {name}( should be in exactly one cell"
    # Run the definition alone: the stub needs nothing from the rest of the notebook.
    namespace: dict[str, object] = {}
    exec(compile(ast.Module(body=functions, type_ignores=[]), name, "exec"), namespace)
    with pytest.raises(NotImplementedError, match=rf"^\[Action required\] {name}$"):
        namespace[name](*[None] * len(functions[0].args.args))


def test_notebooks_are_valid_and_only_regions_and_outputs_change(
    solution: nbformat.NotebookNode, student: nbformat.NotebookNode
) -> None:
    nbformat.validate(solution)
    nbformat.validate(student)
    # the student notebook's metadata also lists its written questions, for the self-check
    assert {k: v for k, v in student.metadata.items() if k != "lab"} == solution.metadata
    assert [a["id"] for a in student.metadata["lab"]["answers"]] == [
        c.metadata["lab"]["answer"] for c in solution.cells if "answer" in c.metadata.get("lab", {})
    ]
    assert [cell.id for cell in student.cells] == [cell.id for cell in solution.cells]
    for before, after in zip(solution.cells, student.cells, strict=True):
        if "BEGIN SOLUTION" not in before.source:
            assert after.source == before.source
        if after.cell_type == "code":
            assert after.outputs == [] and after.execution_count is None
        # of a written answer's metadata, its id stays; the marking notes do not (and a code
        # cell's mark of an optional part stays as it is)
        if "answer" in before.metadata.get("lab", {}):
            assert before.metadata["lab"]["notes"]
        if "lab" in before.metadata:
            assert after.metadata["lab"] == {
                k: v for k, v in before.metadata["lab"].items() if k != "notes"
            }


def test_stub_format_indentation_and_surroundings() -> None:
    source = (
        "x = 1  \n"
        "def outer(\n"
        "    a,\n"
        "):\n"
        "    def inner():\n"
        "        pass\n"
        "\n"
        "    ### BEGIN SOLUTION\n"
        "    return a\n"
        "    ### END SOLUTION\n"
        "\n"
        "for i in range(3):\n"
        "  ### BEGIN SOLUTION\n"
        "  print(i)\n"
        "  ### END SOLUTION"
    )
    markdown = "Answer:\n<!-- BEGIN SOLUTION -->\nIt is 42.\n<!-- END SOLUTION -->\nThanks.\n"
    notebook = new_notebook(cells=[new_code_cell(source), new_markdown_cell(markdown)])
    notebook.cells[0].outputs = [nbformat.v4.new_output("stream", text="1\n")]
    notebook.cells[0].execution_count = 3

    built = build_student_notebook(notebook)

    assert built.cells[0].source == (
        "x = 1  \n"
        "def outer(\n"
        "    a,\n"
        "):\n"
        "    def inner():\n"
        "        pass\n"
        "\n"
        "    # [Action required] Replace these two lines with your code.\n"
        '    raise NotImplementedError("[Action required] outer")\n'
        "\n"
        "for i in range(3):\n"
        "  # [Action required] Replace these two lines with your code.\n"
        '  raise NotImplementedError("[Action required] complete this cell")'
    )
    assert (
        built.cells[1].source
        == "Answer:\n**[Action required]** *Write your answer here.*\nThanks.\n"
    )
    assert built.cells[0].outputs == [] and built.cells[0].execution_count is None
    assert notebook.cells[0].execution_count == 3  # build is pure: its input is untouched


# --- Malformed markers ------------------------------------------------------------------------

BAD_CELL = 'cell 3 (code, starts "def simple_policy(state, p_random):"): '
MALFORMED = {
    "begin-without-end": BAD_CELL + "### BEGIN SOLUTION at line 3 has no ### END SOLUTION",
    "end-without-begin": BAD_CELL
    + "### END SOLUTION at line 3 has no ### BEGIN SOLUTION before it",
    "nested-begin": BAD_CELL + "### BEGIN SOLUTION at line 4 is inside the region opened at line 2",
    "no-solution-regions": "the solution notebook has no ### BEGIN SOLUTION or "
    "<!-- BEGIN SOLUTION --> region: nothing to hide",
}


@pytest.mark.parametrize("scenario", sorted(MALFORMED))
def test_malformed_markers_are_rejected_naming_the_cell(
    scenario: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = FIXTURES / f"{scenario}.ipynb"
    with pytest.raises(MarkerError) as raised:
        build_student_notebook(nbformat.read(path, as_version=4))
    assert str(raised.value).startswith(MALFORMED[scenario])

    # The CLI turns it into exit 2 and one line on stderr, and writes nothing.
    target = tmp_path / "student.ipynb"
    assert main(["--solution", str(path), "--student", str(target)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and MALFORMED[scenario] in err and "Traceback" not in err
    assert not target.exists()


@pytest.mark.parametrize(
    ("cell", "message"),
    [
        (new_markdown_cell("<!-- BEGIN SOLUTION -->\nSecret."), "cell 1 (markdown, starts"),
        (new_markdown_cell("Hi.\n<!-- END SOLUTION -->"), "at line 2 has no <!-- BEGIN"),
        (new_markdown_cell("### BEGIN SOLUTION\nSecret.\n### END SOLUTION"), "other kind"),
        (new_code_cell("<!-- BEGIN SOLUTION -->\nx = 1\n<!-- END SOLUTION -->"), "other kind"),
    ],
)
def test_markdown_and_misplaced_markers_are_rejected(
    cell: nbformat.NotebookNode, message: str
) -> None:
    with pytest.raises(MarkerError, match=re.escape(message)):
        build_student_notebook(new_notebook(cells=[cell]))


def test_unreadable_notebook_is_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    broken = tmp_path / "broken.ipynb"
    broken.write_text("not json")
    for solution_path in (broken, tmp_path / "missing.ipynb"):
        assert main(["--solution", str(solution_path), "--student", str(tmp_path / "s")]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and solution_path.name in err and "Traceback" not in err


# --- The student notebook runs up to its first stub ---------------------------------------------


@pytest.mark.kernel
def test_student_notebook_runs_until_the_first_stub(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    copy = tmp_path / "lab3.ipynb"
    shutil.copy(DEFAULT_STUDENT, copy)
    notebook = nbformat.read(copy, as_version=4)
    code = [index for index, cell in enumerate(notebook.cells) if cell.cell_type == "code"]
    demo = next(index for index in code if "NUM_DEMO_EPISODES" in notebook.cells[index].source)
    # The Q2 demo cell is the first to call a stub (simple_policy), not merely to define one.
    calls = [index for index in code if CALLS_SIMPLE_POLICY.search(notebook.cells[index].source)]
    assert calls[0] == demo

    # The kernel inherits this environment: grading mode, and pygame without a screen.
    monkeypatch.setenv("LAB_GRADING", "1")
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    client = NotebookClient(
        notebook,
        timeout=120,
        kernel_name="python3",
        resources={"metadata": {"path": str(tmp_path)}},
    )
    with pytest.raises(CellExecutionError) as raised:
        client.execute()

    assert raised.value.ename == "NotImplementedError"
    failed = [
        index
        for index in code
        if any(output.output_type == "error" for output in notebook.cells[index].outputs)
    ]
    assert failed == [demo]
    assert all(notebook.cells[index].execution_count is not None for index in code if index <= demo)
    assert all(notebook.cells[index].execution_count is None for index in code if index > demo)
