"""The written answers' outputs of a batch: their reading pages (`answers/`, an index and one page
per question) and `manual-scores.csv`, the sheet a TA fills in with their scores."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import Any

from grader.answers import manual, pages
from grader.answers.declared import AnswerSpec, solution_answers
from grader.atomic import write_atomically
from grader.model.lab import Lab
from grader.model.results import GradingResults


def graded_answers(pairs: Iterable[tuple[str, dict[str, Any]]], lab: Lab) -> list[pages.Graded]:
    """Reports read back for the answer pages; one that cannot be is left out, not fatal."""
    out = []
    for relative, report in pairs:
        try:
            results = GradingResults.from_dict(report, lab.name, lab.title)
            out.append(pages.Graded(relative, results))
        except (KeyError, TypeError, ValueError):
            continue
    return out


def solution_specs(lab: Lab) -> tuple[AnswerSpec, ...]:
    """The solution's declared questions (model answers, notes); none when it cannot be read."""
    try:
        return solution_answers(lab.solution_path)[0]
    except Exception:  # noqa: BLE001 - no solution here: pages from the reports alone
        return ()


def write_answer_outputs(
    graded: list[pages.Graded],
    out: Path,
    anonymous: bool,
    lab: Lab,
    notes: list[str] | None = None,
) -> None:
    """`answers/` (index and one page per question) and `manual-scores.csv`: written when missing;
    an existing one (the TA's, maybe half filled) only gains rows for new submissions."""
    folder = out / "answers"
    folder.mkdir(exist_ok=True)
    for name, html in pages.answer_pages(solution_specs(lab), graded, anonymous, lab).items():
        write_atomically(folder / name, html)
    keys = pages.keys_for((g.relative for g in graded), lab)
    path = out / manual.MANUAL
    if not path.exists():
        write_atomically(path, manual.template(keys, lab))
        return
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as error:
        if notes is not None:
            notes.append(f"{path}: left as it is, cannot be read: {error}")
        return
    grown = manual.with_new_rows(text, keys)
    if grown is not None:
        write_atomically(path, grown)
