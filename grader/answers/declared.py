"""The written questions a notebook declares: each answer cell's id, its question, and (in the
solution notebook only) its model answer and marking notes."""

from __future__ import annotations

import functools
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import nbformat

from grader.answers.marks import own_marks

# The solution notebook's answers sit between nbgrader's markers (authoring/build.py takes them
# out of the student notebook): whole lines in code cells, HTML comments in markdown cells.
MARKERS = {
    "code": ("### BEGIN SOLUTION", "### END SOLUTION"),
    "markdown": ("<!-- BEGIN SOLUTION -->", "<!-- END SOLUTION -->"),
}
BEGIN, END = MARKERS["markdown"]
INDEX_KEY = "answers"  # notebook metadata lab.answers: the declarations, for the self-check


@dataclass(frozen=True)
class AnswerSpec:
    id: str  # e.g. "Q5.believable"
    question: str  # Markdown, as the student sees it
    cell_id: str  # the answer cell's id (kept by build)
    model_answer: str = ""  # solution only
    notes: str = ""  # marking notes, solution only
    after_code: bool = False  # a code cell stands between the question and the answer cell
    optional: bool = False  # in an optional part of the lab (metadata lab.optional)
    # Fewer words than this is unlikely to earn the question's marks (metadata lab.min_words):
    # check("answers") says so, without counting the answer as missing. 0: no such length.
    min_words: int = 0

    def public(self) -> dict[str, Any]:
        """What the student notebook may carry of it (no model answer, no notes)."""
        return {
            "id": self.id,
            "question": self.question,
            "cell_id": self.cell_id,
            "after_code": self.after_code,
            "optional": self.optional,
            "min_words": self.min_words,
        }


def _count(value: object) -> int:
    """A declared length as a count: a whole number of at least 0, else 0 (no length)."""
    return value if isinstance(value, int) and not isinstance(value, bool) and value > 0 else 0


def word_count(text: str) -> int:
    """The words of an answer as a reader counts them: runs of letters or digits."""
    return len(re.findall(r"[^\W_]+(?:['’-][^\W_]+)*", text))


def _meta(cell: nbformat.NotebookNode) -> dict[str, Any]:
    lab = cell.get("metadata", {}).get("lab", {})
    return lab if isinstance(lab, dict) else {}


def model_answer_of(source: str) -> str:
    """The text between the solution markers of an answer cell ("" when there is none)."""
    match = re.search(re.escape(BEGIN) + r"\n?(.*?)\n?" + re.escape(END), source, re.S)
    return match.group(1).strip() if match else ""


def declared_answers(nb: nbformat.NotebookNode) -> tuple[AnswerSpec, ...]:
    """Every answer cell of `nb` (a solution or student notebook), in notebook order."""
    specs = []
    for index, cell in enumerate(nb.cells):
        meta = _meta(cell)
        if not isinstance(meta.get("answer"), str):
            continue
        before = nb.cells[index - 1] if index else None
        question = meta.get("prompt") or (
            before.source.strip() if before is not None and before.cell_type == "markdown" else ""
        )
        specs.append(
            AnswerSpec(
                id=meta["answer"],
                question=str(question),
                cell_id=str(cell.get("id", "")),
                model_answer=model_answer_of(cell.source),
                notes=str(meta.get("notes", "")),
                after_code=before is not None and before.cell_type == "code",
                optional=bool(meta.get("optional", False)),
                min_words=_count(meta.get("min_words")),
            )
        )
    return tuple(specs)


def index_of(nb: nbformat.NotebookNode) -> dict[str, Any]:
    """The notebook metadata `build` writes into the student notebook: the public declarations and
    the ids of the notebook's own cells, so the self-check can find answers without the solution."""
    return {
        INDEX_KEY: [spec.public() for spec in declared_answers(nb)],
        "cell_ids": [
            str(cell.get("id", ""))
            for cell in nb.cells
            if not (
                isinstance(cell.get("metadata", {}).get("lab"), dict)
                and "answer" in cell.metadata["lab"]
            )
        ],
    }


def specs_from_index(metadata: dict[str, Any]) -> tuple[tuple[AnswerSpec, ...], frozenset[str]]:
    """The declarations and original cell ids that `index_of` wrote (empty when absent)."""
    lab = metadata.get("lab", {}) if isinstance(metadata, dict) else {}
    entries = lab.get(INDEX_KEY, []) if isinstance(lab, dict) else []
    specs = tuple(
        AnswerSpec(
            str(e["id"]),
            str(e["question"]),
            str(e["cell_id"]),
            after_code=bool(e.get("after_code")),
            optional=bool(e.get("optional")),
            min_words=_count(e.get("min_words")),
        )
        for e in entries
        if isinstance(e, dict) and {"id", "question", "cell_id"} <= e.keys()
    )
    return specs, frozenset(str(i) for i in lab.get("cell_ids", []) if isinstance(lab, dict))


@functools.cache
def _solution_answers(path: str, mtime: float) -> tuple[tuple[AnswerSpec, ...], frozenset[str]]:
    nb = nbformat.read(path, as_version=4)
    return declared_answers(nb), own_marks(nb)


def solution_answers(path: Path) -> tuple[tuple[AnswerSpec, ...], frozenset[str]]:
    """The solution notebook's declarations and the marks of its own cells (`marks.own_marks`:
    ids and texts), read once per version of the file."""
    return _solution_answers(str(path), path.stat().st_mtime)
