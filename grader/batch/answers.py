"""The written answers' outputs of a batch: their reading pages (`answers/`, an index and one page
per question) and `manual-scores.csv`, the sheet a TA fills in with their scores."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import replace
from pathlib import Path

from grader.answers import manual, pages
from grader.answers.declared import AnswerSpec, solution_answers
from grader.atomic import write_atomically
from grader.batch.gradebook import saved_scores
from grader.model.lab import Lab
from grader.model.results import GradingResults


def graded_answers(pairs: Iterable[tuple[str, GradingResults]], lab: Lab) -> list[pages.Graded]:
    """The reports (read back: `load_report`) as the answer pages take them, of `lab`."""
    return [
        pages.Graded(relative, replace(report, lab=lab.name, lab_title=lab.title))
        for relative, report in pairs
    ]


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
    current = {g.relative: manual.report_digests(g.results, lab) for g in graded}
    stale = _updated_manual_scores(graded, current, out, lab, notes)
    folder = out / "answers"
    folder.mkdir(exist_ok=True)
    site = pages.answer_pages(solution_specs(lab), graded, anonymous, lab, stale)
    for name, html in site.items():
        write_atomically(folder / name, html)


def _updated_manual_scores(
    graded: list[pages.Graded],
    current: dict[str, dict[str, str]],
    out: Path,
    lab: Lab,
    notes: list[str] | None,
) -> dict[str, tuple[str, ...]]:
    """Write or update manual-scores.csv; returns each file's stale written scores."""
    keys = pages.keys_for((g.relative for g in graded), lab)
    path = out / manual.MANUAL
    if not path.exists():
        write_atomically(path, manual.template(keys, lab, current))
        return {}
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as error:
        if notes is not None:
            notes.append(f"{path}: left as it is, cannot be read: {error}")
        return {}
    grown = manual.with_new_rows(text, keys, current) or text
    merged = saved_scores(out, list(current), lab)
    fresh, stale = manual.refreshed(grown, current, merged, lab)
    if fresh is not None or grown != text:
        write_atomically(path, fresh if fresh is not None else grown)
    if notes is not None:
        notes += [
            f"written score stale (answer changed since scored): {file} {', '.join(ids)}"
            for file, ids in sorted(stale.items())
        ]
    return stale
