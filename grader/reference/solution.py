"""Extract the graded functions and the imports they need from the solution notebook."""

from __future__ import annotations

import ast
import functools
from dataclasses import dataclass
from pathlib import Path

import nbformat

from grader.model.lab import Lab


def code_of(nb: nbformat.NotebookNode) -> str:
    """The notebook's code cells as one module; IPython magics and shell lines are dropped."""
    lines = []
    for cell in nb.cells:
        if cell.cell_type == "code":
            for line in cell.source.splitlines():
                lines.append("" if line.lstrip().startswith(("%", "!")) else line)
            lines.append("")
    return "\n".join(lines)


def top_level_functions(source: str) -> dict[str, str]:
    """Source of each top-level `def` of a module (the last definition wins, as in a notebook)."""
    tree = ast.parse(source)
    return {
        node.name: ast.get_source_segment(source, node) or ""
        for node in tree.body
        if isinstance(node, ast.FunctionDef)
    }


def imports_used_by(source: str, functions: list[str]) -> str:
    """The module's top-level imports that bind a name the given function sources use."""
    used = {n.id for f in functions for n in ast.walk(ast.parse(f)) if isinstance(n, ast.Name)}
    kept = []
    for node in ast.parse(source).body:
        if isinstance(node, ast.Import | ast.ImportFrom):
            bound = {(a.asname or a.name).split(".")[0] for a in node.names}
            if bound & used:
                kept.append(ast.get_source_segment(source, node) or "")
    return "\n".join(kept)


@dataclass(frozen=True)
class Reference:
    imports: str
    functions: dict[str, str]  # every graded function's source

    def source_of(self, *names: str) -> str:
        """A self-contained module defining `names` (with the solution's imports)."""
        return "\n\n".join([self.imports, *(self.functions[n] for n in names)]) + "\n"


def load_reference(lab: Lab) -> Reference:
    """The graded functions of the lab's solution notebook."""
    return _load_reference(lab.solution_path, lab.graded_functions)


@functools.cache
def _load_reference(path: Path, graded_functions: tuple[str, ...]) -> Reference:
    nb = nbformat.read(path, as_version=4)
    source = code_of(nb)
    functions = top_level_functions(source)
    missing = [n for n in graded_functions if n not in functions]
    if missing:
        raise RuntimeError(f"the solution notebook lacks {', '.join(missing)}")
    graded = {n: functions[n] for n in graded_functions}
    return Reference(imports_used_by(source, list(graded.values())), graded)
