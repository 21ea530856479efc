"""Build the student notebook from the solution notebook, the single source of the lab.

Answers in the solution notebook sit between nbgrader's markers: lines `### BEGIN SOLUTION` and
`### END SOLUTION` in code cells, `<!-- BEGIN SOLUTION -->` and `<!-- END SOLUTION -->` in markdown
cells. The student notebook is the same notebook with every such region replaced by a stub and with
no outputs; everything outside the regions, the cell ids and the metadata stay as they are, but for
the written answers' marking notes (cell metadata `lab.notes`), which stay in the solution. The
notebook's metadata `lab` lists the written questions and the notebook's own cells, for the
self-check (`grader.answers.declared.index_of`).
"""

from __future__ import annotations

import copy
import re
from pathlib import Path

import nbformat

from grader.answers.declared import MARKERS, index_of

# MARKERS (answers/declared.py): (begin, end) lines per cell type, compared stripped of whitespace.
CODE_STUB = (
    "{indent}# [Action required] Replace these two lines with your code.\n"
    '{indent}raise NotImplementedError("[Action required] {name}")'
)
MARKDOWN_STUB = "{indent}**[Action required]** *Write your answer here.*"
STUB_MESSAGE = "[Action required] {name}"  # what a stub raises: NotImplementedError(STUB_MESSAGE)
_STUB_RAISE = re.compile(r'raise NotImplementedError\("\[Action required\] (\w+)"\)')


def optional_stubs(nb: nbformat.NotebookNode) -> tuple[str, ...]:
    """What the stubs of a student notebook's optional parts raise (its code cells with metadata
    `lab.optional`, kept from the solution notebook): an error with one of these messages is an
    optional part not done yet."""
    found = (
        _STUB_RAISE.findall(c.source)
        for c in nb.cells
        if c.cell_type == "code" and c.get("metadata", {}).get("lab", {}).get("optional")
    )
    names = dict.fromkeys(name for names in found for name in names)
    return tuple(STUB_MESSAGE.format(name=name) for name in names)


_DEF = re.compile(r"(?:async\s+)?def\s+(\w+)\s*\(")


class MarkerError(ValueError):
    """The solution notebook's markers do not pair up, or it has no region to hide."""


def _describe(number: int, cell: nbformat.NotebookNode) -> str:
    # 'cell 11 (code, starts "def simple_policy(state, p_random):")', counting cells from 1.
    first = next((line.strip() for line in cell.source.splitlines() if line.strip()), "")
    if len(first) > 60:
        first = first[:57] + "..."
    return f'cell {number} ({cell.cell_type}, starts "{first}")'


def _indentation(line: str) -> str:
    return line[: len(line) - len(line.lstrip())]


def _enclosing_function(lines: list[str], marker: int) -> str:
    # The nearest preceding `def NAME(` line indented less than the marker; the walk stops at an
    # unindented statement that is not a def (module-level code), but not at a `):` or a decorator.
    depth = len(_indentation(lines[marker]))
    for line in reversed(lines[:marker]):
        stripped = line.strip()
        if not stripped or stripped.startswith("#") or len(_indentation(line)) >= depth:
            continue
        match = _DEF.match(stripped)
        if match:
            return match.group(1)
        if not line[0].isspace() and (stripped[0].isalpha() or stripped[0] == "_"):
            break
    return "complete this cell"


def _stub(lines: list[str], begin: int, cell_type: str) -> str:
    # The stub that replaces the region opened at lines[begin], at the BEGIN marker's indentation.
    indent = _indentation(lines[begin])
    if cell_type == "markdown":
        return MARKDOWN_STUB.format(indent=indent)
    return CODE_STUB.format(indent=indent, name=_enclosing_function(lines, begin))


def _hide_regions(source: str, cell_type: str, where: str) -> tuple[str, int]:
    # Replace each region (markers included) by its stub; returns the new source and region count.
    begin_marker, end_marker = MARKERS[cell_type]
    foreign = {marker for kind, pair in MARKERS.items() if kind != cell_type for marker in pair}
    lines = source.splitlines(keepends=True)
    kept: list[str] = []
    opened: int | None = None  # index of the BEGIN line of the region being read
    count = 0
    for index, line in enumerate(lines):
        marker = line.strip()
        if marker == begin_marker:
            if opened is not None:
                raise MarkerError(
                    f"{where}: {begin_marker} at line {index + 1} is inside the region opened "
                    f"at line {opened + 1} (regions cannot nest)"
                )
            opened = index
        elif marker == end_marker:
            if opened is None:
                raise MarkerError(
                    f"{where}: {end_marker} at line {index + 1} has no {begin_marker} before it"
                )
            line_ending = line[len(line.rstrip("\r\n")) :]
            kept.append(_stub(lines, opened, cell_type) + line_ending)
            opened = None
            count += 1
        elif marker in foreign:
            # Probably meant as a marker: refuse rather than leave the region visible.
            raise MarkerError(
                f"{where}: {marker} at line {index + 1} is a marker for the other kind of cell; "
                f"use {begin_marker} and {end_marker} in {cell_type} cells"
            )
        elif opened is None:
            kept.append(line)
    if opened is not None:
        raise MarkerError(f"{where}: {begin_marker} at line {opened + 1} has no {end_marker}")
    return "".join(kept), count


def build_student_notebook(solution: nbformat.NotebookNode) -> nbformat.NotebookNode:
    """The student notebook: the solution with every region stubbed and every output cleared."""
    student = copy.deepcopy(solution)
    hidden = 0
    for number, cell in enumerate(student.cells, start=1):
        # 1. Stub the regions of code and markdown cells (raw cells are left alone).
        if cell.cell_type in MARKERS:
            cell.source, count = _hide_regions(cell.source, cell.cell_type, _describe(number, cell))
            hidden += count
        # 2. Clear what running the solution left behind.
        if cell.cell_type == "code":
            cell.outputs = []
            cell.execution_count = None
        # 3. The marking notes of a written answer are for TAs only.
        lab = cell.get("metadata", {}).get("lab")
        if isinstance(lab, dict):
            lab.pop("notes", None)
    student.metadata["lab"] = index_of(student)
    if hidden == 0:
        raise MarkerError(
            "the solution notebook has no ### BEGIN SOLUTION or <!-- BEGIN SOLUTION --> region: "
            "nothing to hide"
        )
    return student


def read_notebook(path: Path) -> nbformat.NotebookNode:
    """Read and validate a notebook; any failure becomes a one-line ValueError naming the file."""
    try:
        notebook = nbformat.read(path, as_version=4)
        nbformat.validate(notebook)
    except (OSError, ValueError, nbformat.ValidationError) as error:
        reason = str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__
        raise ValueError(f"{path}: not a readable notebook: {reason}") from error
    return notebook


def student_notebook_text(solution_path: Path) -> str:
    """Exactly the text `write_student_notebook` writes: nbformat's serialisation plus a newline."""
    return nbformat.writes(build_student_notebook(read_notebook(solution_path))) + "\n"


def write_student_notebook(solution_path: Path, student_path: Path) -> bool:
    """Build the student notebook and write it if it differs; returns True if the file changed."""
    data = student_notebook_text(solution_path).encode("utf-8")
    if student_path.is_file() and student_path.read_bytes() == data:
        return False
    student_path.parent.mkdir(parents=True, exist_ok=True)
    student_path.write_bytes(data)
    return True


def is_up_to_date(solution_path: Path, student_path: Path) -> bool:
    """True if student_path holds exactly what building solution_path makes."""
    data = student_notebook_text(solution_path).encode("utf-8")
    return student_path.is_file() and student_path.read_bytes() == data
