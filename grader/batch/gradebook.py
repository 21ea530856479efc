"""The gradebook: `gradebook.csv`, one row per submission with a current report (the automatic
scores, then the TA's scores of the written answers re-applied from `manual-scores.merged.csv`);
and a batch's output folder read back, as the `gradebook` verb reads it: each report as the
typed results it was written from (`load_report`), never as a dict."""

from __future__ import annotations

import csv
import json
from collections.abc import Iterable
from pathlib import Path

from grader.answers import manual
from grader.atomic import replacing, write_atomically
from grader.batch.discovery import Submission
from grader.batch.resume import META, current_meta, read_json
from grader.course.columns import (
    NOT_SCORED,
    course_cells,
    course_header,
    gradebook_columns,
)
from grader.model.lab import Lab
from grader.model.results import GradingResults, load_report

GRADEBOOK = "gradebook.csv"


def _resources(report: GradingResults) -> dict[str, str]:
    used = report.execution.resources
    memory, processes, cpu = (
        (used.peak_memory, used.peak_processes, used.cpu_seconds) if used else (None, None, None)
    )
    return {
        "peak_memory_mib": "" if memory is None else f"{memory / 2**20:.0f}",
        "peak_processes": "" if processes is None else str(processes),
        "cpu_seconds": "" if cpu is None else f"{cpu:.1f}",
    }


def gradebook_row(
    relative: str, report: GradingResults, lab: Lab, scores: manual.ManualRow | None = None
) -> dict[str, str]:
    by_id = {q.id: f"{q.score:g}" for q in report.questions}
    row = {"file": relative, **{q: by_id.get(q, "") for q in lab.question_ids}}
    row["total"] = f"{report.score:g}"
    row["max"] = f"{report.max_score:g}"
    given = {} if scores is None else {q: v for q, v in scores.scores.items() if v is not None}
    for qid in manual.scored_ids(lab):
        row[qid] = f"{given[qid]:g}" if qid in given else ""
    row["written"] = f"{round(sum(given.values()), 6):g}" if given else ""
    row["written_max"] = f"{sum(manual.points_of(lab).values()):g}"
    row["status"] = report.execution.status
    row.update(_resources(report))
    marks = []
    if stale := manual.stale_of(scores, manual.report_digests(report, lab)):
        marks.append(f"STALE written score {', '.join(stale)}: answer changed since scored")
    if unscored := [qid for qid in manual.scored_ids(lab) if qid not in given]:
        some = len(unscored) < len(manual.scored_ids(lab))
        marks.append(NOT_SCORED + (f": {', '.join(unscored)}" if some else ""))
    if scores is not None and scores.comment:
        marks.append(scores.comment)
    row["comment"] = "; ".join(marks)
    row.update(course_cells(report, round(sum(given.values()), 6) if given else None))
    return row


def _write_csv(path: Path, rows: Iterable[dict[str, str]], header: Iterable[str]) -> None:
    with replacing(path) as tmp, tmp.open("w", newline="", encoding="utf-8") as sink:
        writer = csv.DictWriter(sink, fieldnames=list(header))
        writer.writeheader()
        writer.writerows(rows)


def saved_scores(out: Path, known: Iterable[str], lab: Lab) -> manual.ManualScores:
    """The TA's last merged scores (manual-scores.merged.csv), for the submissions `known`; what no
    longer fits (a submission gone, a rubric changed) is left out and said in `problems`."""
    path = out / manual.MERGED
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        return manual.ManualScores()
    except (OSError, UnicodeDecodeError) as error:
        return manual.ManualScores(problems=[f"{path}: cannot be read: {error}"])
    return manual.read(text, known, lab, str(path), departed=left_the_class(out))


def write_gradebook_rows(
    out: Path, graded: list[tuple[str, GradingResults]], scores: manual.ManualScores, lab: Lab
) -> None:
    """gradebook.csv for (relative path, report) pairs, with the TA's scores merged in."""
    rows = [
        gradebook_row(relative, report, lab, scores.rows.get(relative))
        for relative, report in sorted(graded, key=lambda pair: pair[0])
    ]
    header = course_header(gradebook_columns(lab), (report for _, report in graded))
    _write_csv(out / GRADEBOOK, rows, header)


def current_reports(
    submissions: Iterable[Submission], out: Path, full: bool
) -> tuple[list[tuple[Submission, GradingResults]], list[str]]:
    """The submissions with a current report in `out` (and those reports), and the others'
    paths (a report that cannot be read back is none)."""
    graded, missing = [], []
    for sub in sorted(submissions, key=lambda s: s.relative):
        report = load_report(sub.output(out, ".json"))
        if report is not None and current_meta(sub, out, full):
            graded.append((sub, report))
        else:
            missing.append(sub.relative)
    return graded, missing


def write_gradebook(
    out: Path,
    graded: list[tuple[str, GradingResults]],
    lab: Lab,
    notes: list[str] | None = None,
) -> None:
    """gradebook.csv for (relative path, report) pairs with the TA's merged scores re-applied
    (a batch's current reports, a merge's); what of those scores no longer fits goes to
    `notes`."""
    scores = saved_scores(out, [relative for relative, _ in graded], lab)
    if notes is not None:
        notes += [f"left out of the gradebook: {p}" for p in scores.problems]
    write_gradebook_rows(out, graded, scores, lab)


def graded_folder(out: Path) -> list[tuple[str, GradingResults]]:
    """(relative path, report) for every report in a batch's output folder that has its meta
    and can be read back, of the submissions in the class as the last batch found it
    (`class_of`)."""
    pairs = []
    for source, stem in class_outputs(out):
        report = load_report(out / f"{stem}.json")
        if report is not None:
            pairs.append((source, report))
    return pairs


def class_outputs(out: Path) -> list[tuple[str, str]]:
    """(relative path, output stem) of each submission graded in `out` (it has its meta) and in
    the class as the last batch found it, by path."""
    members = class_of(out)
    return [(s, stem) for s, stem in _sources(out) if members is None or s in members]


def left_the_class(out: Path) -> list[str]:
    """The submissions that have a report in `out` but were not in the input folder when the
    last batch ran: they stay in `out`, out of the gradebook and the pages."""
    members = class_of(out)
    if members is None:
        return []
    return [s for s, stem in _sources(out) if s not in members and (out / f"{stem}.json").is_file()]


CLASS = "class.json"  # the submissions the last batch found in its input folder


def write_class(out: Path, relatives: Iterable[str]) -> None:
    """Record the class: one rule for `batch`, `gradebook` and `merge` alike."""
    write_atomically(out / CLASS, json.dumps({"submissions": sorted(relatives)}, indent=1) + "\n")


def class_of(out: Path) -> set[str] | None:
    """The class the last batch recorded in `out`; None for a folder graded before the record."""
    record = read_json(out / CLASS)
    if not isinstance(record, dict) or not isinstance(record.get("submissions"), list):
        return None
    return {s for s in record["submissions"] if isinstance(s, str)}


def _sources(out: Path) -> list[tuple[str, str]]:
    """(relative path, output stem) of every submission whose meta `out` holds, by path."""
    found = []
    for meta_path in out.glob(f"*{META}"):
        meta = read_json(meta_path)
        if isinstance(meta, dict) and isinstance(meta.get("source"), str):
            found.append((meta["source"], meta_path.name[: -len(META)]))
    return sorted(found)
