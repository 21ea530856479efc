"""Find each written answer in a submission, robustly, and say how it stands.

An answer is looked for, in order: by its cell id (kept by Jupyter and Colab), by the cell's
`lab.answer` metadata, then by position after its question (found by its text, even edited). The
answer is that cell and the student's own cells right after it (an answer split over two cells, or
typed into a code cell as comments), up to the next cell of the notebook's own. A cell found with
only the placeholder, or nothing, is "unanswered"; no cell at all is "not_found", never a silent
blank.
"""

from __future__ import annotations

import difflib
import re

import nbformat

from grader.answers.declared import AnswerSpec
from grader.answers.marks import is_own, normal
from grader.model.results import WrittenAnswer

PLACEHOLDER = re.compile(
    r"\**\s*\[Action required\]\s*\**\s*\**\s*Write your answer here\.?\s*\**", re.IGNORECASE
)
MATCH_RATIO = 0.75  # how alike an edited question cell must still be to its question


def _comment_text(source: str) -> str | None:
    """A code cell's comments as text, when it holds nothing else (None otherwise)."""
    lines = [line.strip() for line in source.splitlines() if line.strip()]
    if not lines or not all(line.startswith("#") for line in lines):
        return None
    return "\n".join(line.lstrip("#").strip() for line in lines)


def _text_of(cell: nbformat.NotebookNode) -> str | None:
    """What a cell says as an answer; None for a cell that cannot hold one (code)."""
    if cell.cell_type in ("markdown", "raw"):
        return cell.source
    if cell.cell_type == "code":
        return _comment_text(cell.source)
    return None


def _is_question_of(cell: nbformat.NotebookNode, spec: AnswerSpec) -> bool:
    if cell.cell_type != "markdown" or not spec.question.strip():
        return False
    asked, text = normal(spec.question), normal(cell.source)
    if asked and asked in text:
        return True
    head = text[: len(asked)]
    return difflib.SequenceMatcher(None, asked, head).ratio() >= MATCH_RATIO


def _answer_after(
    cells: list[nbformat.NotebookNode],
    start: int,
    own: frozenset[str],
    specs: tuple[AnswerSpec, ...],
) -> list[nbformat.NotebookNode]:
    """The cell at `start` and the student's own cells after it that can hold text."""
    found = [cells[start]]
    for cell in cells[start + 1 :]:
        if is_own(cell, own) or cell.get("metadata", {}).get("lab", {}).get("answer"):
            break
        if _text_of(cell) is None or any(_is_question_of(cell, spec) for spec in specs):
            break
        found.append(cell)
    return found


def _asks(paragraph: str, spec: AnswerSpec) -> bool:
    asked, text = normal(spec.question), normal(paragraph)
    if not asked:
        return False
    return asked in text or difflib.SequenceMatcher(None, asked, text).ratio() >= MATCH_RATIO


def _beyond_question(source: str, spec: AnswerSpec, specs: tuple[AnswerSpec, ...] = ()) -> str:
    """What a question cell says after its question: an answer typed into it. In a cell that
    asks several questions together (`specs`), that is what follows the last of them."""
    paragraphs = re.split(r"\n\s*\n", source.strip())
    if not any(_asks(paragraph, spec) for paragraph in paragraphs):
        return ""
    asking = (spec, *specs)
    last = max(i for i, p in enumerate(paragraphs) if any(_asks(p, s) for s in asking))
    return "\n\n".join(paragraphs[last + 1 :]).strip()


def _locate(
    cells: list[nbformat.NotebookNode],
    spec: AnswerSpec,
    own: frozenset[str],
    specs: tuple[AnswerSpec, ...],
) -> tuple[list[nbformat.NotebookNode], str] | None:
    """The answer's cells and any text of the question cell beyond the question; None if absent."""
    for index, cell in enumerate(cells):  # 1. by cell id
        if spec.cell_id and str(cell.get("id", "")) == spec.cell_id:
            return _answer_after(cells, index, own, specs), ""
    for index, cell in enumerate(cells):  # 2. by its metadata
        if cell.get("metadata", {}).get("lab", {}).get("answer") == spec.id:
            return _answer_after(cells, index, own, specs), ""
    for index, cell in enumerate(cells):  # 3. after its question
        if not _is_question_of(cell, spec):
            continue
        extra = _beyond_question(cell.source, spec, specs)
        nxt = index + 1
        while spec.after_code and nxt < len(cells) and cells[nxt].cell_type == "code":
            if _comment_text(cells[nxt].source) is not None:
                break
            nxt += 1  # the notebook's own code between the question and its answer
        if nxt < len(cells) and not is_own(cells[nxt], own) and _text_of(cells[nxt]) is not None:
            if not any(_is_question_of(cells[nxt], other) for other in specs):
                return _answer_after(cells, nxt, own, specs), extra
        return ([], extra) if extra else None
    return None


SOLUTION_MARKER = re.compile(r"<!--\s*(BEGIN|END) SOLUTION\s*-->")


def _clean(text: str) -> str:
    return SOLUTION_MARKER.sub("", PLACEHOLDER.sub("", text)).strip()


def extract_answers(
    nb: nbformat.NotebookNode, specs: tuple[AnswerSpec, ...], own_cells: frozenset[str]
) -> tuple[WrittenAnswer, ...]:
    """Every declared answer as the submission has it. `own_cells` (`own_marks` of the solution,
    or the ids the student notebook lists) recognise the notebook's own cells, which end an answer
    that runs on over the student's cells."""
    cells = list(nb.cells)
    answers = []
    for spec in specs:
        located = _locate(cells, spec, own_cells, specs)
        if located is None:
            answers.append(WrittenAnswer(spec.id, spec.question, "", "not_found"))
            continue
        found, extra = located
        parts = [extra] + [_text_of(cell) or "" for cell in found]
        text = "\n\n".join(p for p in (_clean(part) for part in parts) if p)
        status = "answered" if text else "unanswered"
        answers.append(WrittenAnswer(spec.id, spec.question, text, status))
    return tuple(answers)
