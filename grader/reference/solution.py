"""Extract the graded functions and the imports they need from the solution notebook."""

from __future__ import annotations

import ast
import functools
import io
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


def segments(source: str, nodes: list[ast.stmt]) -> list[str]:
    """`ast.get_source_segment(source, node)` of each node, the source split into lines once: the
    standard one splits the whole source again for each node, character by character (a
    solution notebook's 40 functions and imports took 0.15 s of every grading and batch)."""
    lines = io.StringIO(source, newline="").readlines()  # (split as ast splits: \r\n, \r, \n)
    found = []
    for node in nodes:
        if node.end_lineno is None or node.end_col_offset is None:
            found.append("")  # (what the standard one's None was read as)
            continue
        first, last = node.lineno - 1, node.end_lineno - 1
        if first == last:
            found.append(lines[first].encode()[node.col_offset : node.end_col_offset].decode())
        else:
            head = lines[first].encode()[node.col_offset :].decode()
            tail = lines[last].encode()[: node.end_col_offset].decode()
            found.append("".join([head, *lines[first + 1 : last], tail]))
    return found


def top_level_functions(source: str) -> dict[str, str]:
    """Source of each top-level `def` of a module (the last definition wins, as in a notebook)."""
    defs = [node for node in ast.parse(source).body if isinstance(node, ast.FunctionDef)]
    return {node.name: text for node, text in zip(defs, segments(source, defs), strict=True)}


def imports_used_by(source: str, functions: list[str]) -> str:
    """The module's top-level imports that bind a name the given function sources use."""
    used = {n.id for f in functions for n in ast.walk(ast.parse(f)) if isinstance(n, ast.Name)}
    kept = [
        node
        for node in ast.parse(source).body
        if isinstance(node, ast.Import | ast.ImportFrom)
        and {(a.asname or a.name).split(".")[0] for a in node.names} & used
    ]
    return "\n".join(segments(source, kept))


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
