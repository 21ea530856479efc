"""A hang costs one deadline: which graded function a cell that ran over its time hung in, and which
later cells call it (directly, or through a function of the notebook that calls it), so that the
grading waits on it no more.

The function is read from the interrupted cell's traceback (its innermost frame of a graded
function, as the kernel tells it); when the kernel never answered the interrupt, there is none, and the cell's source
tells: the graded function it calls, the innermost of them where it calls several (a function
the others call).
"""

from __future__ import annotations

import ast
import re
from collections.abc import Sequence
from dataclasses import dataclass

NAME = re.compile(r"[A-Za-z_]\w*")
DEF = re.compile(r"^def\s+([A-Za-z_]\w*)", re.MULTILINE)


@dataclass(frozen=True)
class CellNames:
    """What one code cell defines at its top level, the names each such function refers to, and
    the names the cell's own statements refer to (outside its functions)."""

    defines: dict[str, frozenset[str]]
    refers: frozenset[str]


def _names(node: ast.AST) -> frozenset[str]:
    return frozenset(n.id for n in ast.walk(node) if isinstance(n, ast.Name))


def cell_names(source: str) -> CellNames:
    """The names of a cell (a cell Python cannot parse, with magics say, by its words: a function
    it defines then refers to everything the cell does)."""
    try:
        tree = ast.parse(source)
    except (SyntaxError, ValueError):
        words = frozenset(NAME.findall(source))
        return CellNames({name: words for name in DEF.findall(source)}, words)
    defines: dict[str, frozenset[str]] = {}
    refers: set[str] = set()
    for statement in tree.body:
        if isinstance(statement, ast.FunctionDef | ast.AsyncFunctionDef):
            defines[statement.name] = _names(statement)
            refers |= {n for d in statement.decorator_list for n in _names(d)}
        else:
            refers |= _names(statement)
    return CellNames(defines, frozenset(refers))


PASSED_OVER = "calls {function}, which hung in cell {cell}"


def passed_over(why: str) -> bool:
    """Whether a skipped cell's `why` is a hang's: its definitions still ran."""
    return why.startswith("calls ") and ", which hung in cell " in why


def definitions(source: str) -> str | None:
    """The cell's top-level imports, functions and classes alone (None when it has none, or Python
    cannot parse it): what a cell passed over after a hang still defines."""
    try:
        tree = ast.parse(source)
    except (SyntaxError, ValueError):
        return None
    kept = (ast.Import, ast.ImportFrom, ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)
    parts = [
        ast.get_source_segment(source, s, padded=True) for s in tree.body if isinstance(s, kept)
    ]
    if not any(isinstance(s, kept[2:]) for s in tree.body):
        return None
    return "\n\n".join(p for p in parts if p)


def callers(function: str, cells: Sequence[CellNames]) -> frozenset[str]:
    """`function` and every function of the notebook that calls it, however indirectly."""
    calling = {function}
    while True:
        more = {
            name
            for cell in cells
            for name, refers in cell.defines.items()
            if name not in calling and refers & calling
        }
        if not more:
            return frozenset(calling)
        calling |= more


def calls(cell: CellNames, function: str, cells: Sequence[CellNames]) -> bool:
    """Whether the cell's own statements call `function` (or a function that calls it)."""
    return bool(cell.refers & callers(function, cells))


def innermost(frames: Sequence[str], graded: Sequence[str]) -> str | None:
    """The innermost graded function of an interrupted call's frames, outermost first (None:
    none of them: a loop of the cell's own)."""
    inside = [name for name in frames if name in graded]
    return inside[-1] if inside else None


def hung_in_source(
    cell: CellNames, cells: Sequence[CellNames], graded: Sequence[str]
) -> str | None:
    """The graded function a cell that never answered its interrupt most likely hung in: of the
    graded functions it calls, one that none of the others leads to is called by them."""
    called = [g for g in graded if calls(cell, g, cells)]
    # the innermost: it calls none of the others (they lead to it)
    leaves = [g for g in called if all(g not in callers(h, cells) for h in called if h != g)]
    chosen = leaves or called
    return chosen[0] if chosen else None


@dataclass(frozen=True)
class Hang:
    """A graded function that hung: in a cell of the notebook (its number), or in the probe of a
    question (`cell` None), past `timeout` seconds."""

    function: str
    cell: int | None
    timeout: float
    question: str = ""

    def why(self) -> str:
        if self.cell is not None:
            return f"it hung in cell {self.cell} (it ran past the cell's {self.timeout:g} s)"
        return (
            f"it hung while {self.question} was checked (it ran past its {self.timeout:g} s "
            "and could not be interrupted)"
        )

    def error(self) -> dict[str, str]:
        """What the probe would have said of a call of it that ran over: a timeout."""
        return {
            "kind": "timeout",
            "message": f"{self.function} was not called: {self.why()}, and the grader does "
            "not wait on a function that hung again",
        }
