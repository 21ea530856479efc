"""How a notebook's own cells are recognised in a submission (`own_marks`, `is_own`): by their ids,
and the text of its own markdown cells for a submission saved without ids, normalised as
`normal` does (the question label, emphasis and layout left out, lower case). The solution's
marks are read with its declarations (`declared.solution_answers`) and used to find each answer
(`extract`)."""

from __future__ import annotations

import re

import nbformat

QUESTION_LABEL = re.compile(r"^\s*\*\*Questions?\.\*\*\s*")


def normal(text: str) -> str:
    """`text` as it is compared: without its question label, emphasis or layout, lower case."""
    return " ".join(re.sub(r"[*_`#>]", " ", QUESTION_LABEL.sub("", text)).split()).lower()


def own_marks(nb: nbformat.NotebookNode) -> frozenset[str]:
    """How the notebook's own cells are recognised in a submission: their ids, and the text of its
    own markdown cells (for a submission saved without cell ids). Answer cells are not included."""
    marks = set()
    for cell in nb.cells:
        if cell.get("metadata", {}).get("lab", {}).get("answer"):
            continue
        marks.add(str(cell.get("id", "")))
        if cell.cell_type == "markdown" and cell.source.strip():
            marks.add("text:" + normal(cell.source))
    return frozenset(marks - {""})


def is_own(cell: nbformat.NotebookNode, own: frozenset[str]) -> bool:
    """Whether `cell` is one of the notebook's own (its marks `own`), not the student's."""
    return str(cell.get("id", "")) in own or (
        cell.cell_type == "markdown" and "text:" + normal(cell.source) in own
    )
