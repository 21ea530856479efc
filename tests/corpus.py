"""Build test submissions from the solution notebook by code: swap one function's source, delete
or rename a function, or add cells. Every corpus notebook differs from the solution only there."""

from __future__ import annotations

import ast
import os
import textwrap
from pathlib import Path

import nbformat
from lab3 import DEFAULT_SOLUTION

from grader.model.results import GradingResults
from grader.pipeline import GradingConfig, grade_notebook, handed_over


def solution() -> nbformat.NotebookNode:
    return nbformat.read(DEFAULT_SOLUTION, as_version=4)


def _function_span(source: str, name: str) -> tuple[int, int] | None:
    """0-based [start, end) line span of the top-level `def name` in a cell, decorators included."""
    try:
        tree = ast.parse(source)
    except SyntaxError:
        return None
    for node in tree.body:
        if isinstance(node, ast.FunctionDef) and node.name == name:
            start = min([node.lineno] + [d.lineno for d in node.decorator_list]) - 1
            return start, node.end_lineno or node.lineno
    return None


def solution_function(name: str) -> str:
    """The solution notebook's top-level `def name`, as its cell has it."""
    for cell in solution().cells:
        span = _function_span(cell.source, name) if cell.cell_type == "code" else None
        if span is not None:
            return "\n".join(cell.source.splitlines()[span[0] : span[1]])
    raise KeyError(f"no top-level def {name} in the solution notebook")


def mutated(name: str, old: str, new: str) -> str:
    """The solution's `def name` with its one occurrence of `old` changed to `new`: a mutant of the
    solution, as a student's single mistake (`old` must occur exactly once, so the change is the
    one meant)."""
    source = solution_function(name)
    found = source.count(old)
    if found != 1:
        raise ValueError(f"{old!r} occurs {found} times in the solution's {name}, not once")
    return source.replace(old, new)


def without_body(name: str) -> str:
    """The solution's `def name` with its body gone (`pass`: it returns None)."""
    source = solution_function(name)
    node = ast.parse(source).body[0]
    assert isinstance(node, ast.FunctionDef)
    header = source.splitlines()[: node.body[0].lineno - 1]
    return "\n".join([*header, "    pass"])


def replace_function(nb: nbformat.NotebookNode, name: str, new_source: str) -> None:
    """Replace the top-level definition of `name` (in whichever cell has it) by `new_source`."""
    for cell in nb.cells:
        if cell.cell_type != "code":
            continue
        span = _function_span(cell.source, name)
        if span is not None:
            lines = cell.source.splitlines()
            replacement = textwrap.dedent(new_source).strip("\n").splitlines()
            cell.source = "\n".join(lines[: span[0]] + replacement + lines[span[1] :])
            return
    raise KeyError(f"no top-level def {name} in the solution notebook")


def make_submission(
    folder: Path,
    filename: str,
    functions: dict[str, str] | None = None,
    extra_cells: list[str] | None = None,
    early_cells: list[str] | None = None,
) -> Path:
    """Write a corpus notebook: the solution with `functions` (name -> new source; "" deletes),
    `early_cells` right after its imports cell and `extra_cells` at its end."""
    nb = solution()
    for name, source in (functions or {}).items():
        replace_function(nb, name, source)
    imports = next(i for i, c in enumerate(nb.cells) if "import torch" in c.source)
    for source in reversed(early_cells or []):
        nb.cells.insert(imports + 1, nbformat.v4.new_code_cell(textwrap.dedent(source)))
    for source in extra_cells or []:
        nb.cells.append(nbformat.v4.new_code_cell(textwrap.dedent(source)))
    path = folder / filename
    nbformat.write(nb, path)
    return path


def grade(path: Path, **config: object) -> GradingResults:
    """Grade in this process, as the `grade` command would here (with the session's zygote, which
    the environment hands over as it does a batch's)."""
    given = {**handed_over(os.environ), **config}
    return grade_notebook(path, GradingConfig(**given))  # type: ignore[arg-type]


def scores(results: GradingResults) -> dict[str, float]:
    """Score of every test, keyed "Q2: name"."""
    return {f"{q.id}: {t.name}": t.score for q in results.questions for t in q.tests}


def lost(results: GradingResults) -> dict[str, str]:
    """The tests that lost points, with their feedback."""
    return {
        f"{q.id}: {t.name}": (t.detail or t.feedback)
        for q in results.questions
        for t in q.tests
        if t.score < t.max_score
    }
