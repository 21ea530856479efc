"""A graded function's source, read from the submission's cells in the grader's own process.

What the kernel says about the student's code (its `inspect.getsource`, a count of calls it made)
is the student's code's to steer; the cells the grader ran are not. `function_source` finds the
notebook's last top-level definition of a function and the top-level statements that bind the
global names it uses, transitively, in any cell: an alias bound in another cell (`_mse =
F.mse_loss`), a helper defined elsewhere, an import. A judge reads that text for what the function
uses however it is spelled there.

The submission's cells reach a question's judges under the inputs' key `submitted` (`SUBMITTED`),
which never goes to the kernel.
"""

from __future__ import annotations

import ast
import unicodedata
from collections.abc import Sequence

SUBMITTED = "submitted"  # the inputs' key of the submission's code cells, for the judges only


def _parse(cell: str) -> tuple[str, list[ast.stmt]]:
    """(the text parsed, its top-level statements) of a cell: IPython's magics and shell escapes
    made Python first."""
    try:
        return cell, ast.parse(cell).body
    except SyntaxError:
        pass
    try:
        from IPython.core.inputtransformer2 import TransformerManager

        text = TransformerManager().transform_cell(cell)
        return text, ast.parse(text).body
    except Exception:  # noqa: BLE001 - a cell that is not Python even so binds nothing
        return cell, []


def _bound_by(statement: ast.stmt) -> set[str]:
    """The global names a top-level statement binds."""
    if isinstance(statement, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
        return {statement.name}
    if isinstance(statement, ast.Import | ast.ImportFrom):
        return {(a.asname or a.name).split(".")[0] for a in statement.names}
    names = set()
    for node in ast.walk(statement):
        if isinstance(node, ast.Name) and isinstance(node.ctx, ast.Store):
            names.add(node.id)
    return names


def _uses(statement: ast.stmt) -> set[str]:
    """The names a statement reads; for a definition, those it reads and does not bind itself
    (its globals, as Python decides: a name assigned anywhere in a function is local to it)."""
    read, local = set(), set()
    for node in ast.walk(statement):
        if isinstance(node, ast.Name):
            (read if isinstance(node.ctx, ast.Load) else local).add(node.id)
        elif isinstance(node, ast.arg):
            local.add(node.arg)
    if isinstance(statement, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
        return read - local
    return read


def function_source(cells: Sequence[str], name: str) -> str:
    """The source of the last top-level `def name` in `cells`, followed by every top-level
    statement that binds a global name it reads, and theirs in turn ("" when there is none)."""
    return "\n\n".join(ast.unparse(s) for _, s in function_statements(cells, name))


class ParsedCells:
    """A submission's code cells, each parsed when first asked for. A top-level statement binds a
    name only where the name is written, so a cell whose text lacks it is never parsed for it
    (the text compared as Python reads identifiers: NFKC-normalised). Parsing every cell was most
    of what reading one function's source cost: a notebook's 30-odd cells, 10 ms."""

    def __init__(self, cells: Sequence[str]) -> None:
        self.cells = list(cells)
        self._folded = [unicodedata.normalize("NFKC", cell) for cell in self.cells]
        self._statements: dict[int, list[tuple[str, ast.stmt]]] = {}

    def naming(self, name: str) -> list[int]:
        """The indices of the cells whose text holds `name`, in order."""
        return [i for i, text in enumerate(self._folded) if name in text]

    def statements(self, index: int) -> list[tuple[str, ast.stmt]]:
        """Cell `index`'s top-level statements, each with the text it was parsed from (the cell,
        or the cell made Python); parsed once."""
        if index not in self._statements:
            text, body = _parse(self.cells[index])
            self._statements[index] = [(text, s) for s in body]
        return self._statements[index]


def function_statements(
    cells: Sequence[str], name: str, parsed: ParsedCells | None = None
) -> list[tuple[str, ast.stmt]]:
    """The statements `function_source` joins, each with the text it was parsed from (its cell,
    or the cell made Python): `ast.get_source_segment(text, statement)` is what the student
    wrote, comments and layout kept. `parsed`: the cells as `ParsedCells`, when the caller asks
    for several functions of the same cells (each cell is then parsed once at most)."""
    parsed = ParsedCells(cells) if parsed is None else parsed
    target = None
    for index in reversed(parsed.naming(name)):  # the last definition: the one that counts
        defined = [
            (text, s)
            for text, s in parsed.statements(index)
            if isinstance(s, ast.FunctionDef | ast.AsyncFunctionDef) and s.name == name
        ]
        if defined:
            target = defined[-1]
            break
    if target is None:
        return []
    chosen: list[tuple[str, ast.stmt]] = [target]
    wanted, seen = list(_uses(target[1])), {name}
    while wanted:
        global_name = wanted.pop()
        if global_name in seen:
            continue
        seen.add(global_name)
        for index in parsed.naming(global_name):
            for text, statement in parsed.statements(index):
                if (text, statement) not in chosen and global_name in _bound_by(statement):
                    chosen.append((text, statement))
                    wanted.extend(_uses(statement))
    return chosen
