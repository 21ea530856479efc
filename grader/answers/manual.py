"""`manual-scores.csv`: the TA's scores of the written answers, typed by hand, and how they are read.

One row per submission, sorted by key (the key the answer pages show beside each answer, so a TA
finds the row by it), one column per scored written question (the lab's `written` with points above
0), and a comment:

    key,file,Q5.believable,Q5.p_random,Q5.uses,Q6.best_loss,comment
    3kq8zv,alice/lab3.ipynb,1,0.5,,,the plots contradict Q5.p_random

A score is a number from 0 to the question's points; empty means not scored yet. Rows are matched
to reports by `file`; `key` is there for the TA's eyes. Reading never raises on a TA's mistake: it
returns every problem as a one-line message naming the CSV line and the file.
"""

from __future__ import annotations

import csv
import io
import math
import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

from grader.model.lab import Lab

MANUAL = "manual-scores.csv"
MERGED = "manual-scores.merged.csv"  # the last merged scores, kept in the graded folder
FILE, KEY, COMMENT = "file", "key", "comment"
_DECIMAL_COMMA = re.compile(r"^\s*[+-]?\d+,\d+\s*$")


def scored_ids(lab: Lab) -> tuple[str, ...]:
    """The written questions a TA scores (the rest are read and commented, not scored)."""
    return tuple(w.id for w in lab.written if w.points > 0)


def points_of(lab: Lab) -> dict[str, float]:
    return {w.id: w.points for w in lab.written if w.points > 0}


def columns(lab: Lab) -> tuple[str, ...]:
    return (KEY, FILE, *scored_ids(lab), COMMENT)


@dataclass(frozen=True)
class ManualRow:
    file: str
    key: str
    scores: dict[str, float | None]  # None: not scored yet
    comment: str = ""
    line: int = 0


@dataclass
class ManualScores:
    rows: dict[str, ManualRow] = field(default_factory=dict)  # file -> row
    problems: list[str] = field(default_factory=list)  # one line each; empty when all fit


def _csv_text(rows: Iterable[dict[str, str]], header: Iterable[str]) -> str:
    sink = io.StringIO()
    writer = csv.DictWriter(sink, fieldnames=list(header), lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    return sink.getvalue()


def template(keys: Mapping[str, str], lab: Lab) -> str:
    """A fresh manual-scores.csv: a row per submission (file -> key), sorted by key, no scores."""
    rows = [{KEY: key, FILE: file} for file, key in sorted(keys.items(), key=lambda kv: kv[1])]
    return _csv_text(rows, columns(lab))


def with_new_rows(text: str, keys: Mapping[str, str]) -> str | None:
    """`text` (a TA's manual-scores.csv, kept byte for byte) with a row appended for each
    submission it lacks; None when it lacks none or cannot be read (then it is left alone)."""
    try:
        reader = csv.DictReader(io.StringIO(text.lstrip("\ufeff")), delimiter=_delimiter(text))
        header = list(reader.fieldnames or [])
        present = {(row.get(FILE) or "").strip() for row in reader}
    except csv.Error:
        return None
    if FILE not in header:
        return None
    new = [{KEY: key, FILE: file} for file, key in sorted(keys.items(), key=lambda kv: kv[1])]
    new = [row for row in new if row[FILE] not in present]
    if not new:
        return None
    end = "\r\n" if "\r\n" in text else "\n"  # a spreadsheet's line ends stay its own
    sink = io.StringIO()
    writer = csv.DictWriter(
        sink, fieldnames=header, delimiter=_delimiter(text), lineterminator=end, restval=""
    )
    writer.writerows({k: v for k, v in row.items() if k in header} for row in new)
    return text + ("" if text.endswith("\n") else end) + sink.getvalue()


def _delimiter(text: str) -> str:
    """`,` unless the header is clearly `;`- or tab-separated (a spreadsheet's local CSV)."""
    header = text.lstrip("\ufeff").split("\n", 1)[0]
    return max([",", ";", "\t"], key=header.count) if header.count(",") == 0 else ","


def _score(cell: str, points: float) -> tuple[float | None, str | None]:
    """The score in a cell, or why it does not fit."""
    text = cell.strip()
    if not text:
        return None, None
    if _DECIMAL_COMMA.match(text):
        text = text.replace(",", ".")
    try:
        value = float(text)
    except ValueError:
        return None, f"{text!r} is not a number"
    if not math.isfinite(value):
        return None, f"{text!r} is not a number"
    if value < 0:
        return None, f"{text} is negative"
    if value > points + 1e-9:
        return None, f"{text} is above its {points:g} point{'s' if points != 1 else ''}"
    return value, None


def read(text: str, known: Iterable[str], lab: Lab, name: str = MANUAL) -> ManualScores:
    """The scores in `text` of `lab`'s written questions for the submissions `known` (relative
    paths). What does not fit goes to `problems`, one line each naming `name`, the line and the
    file, and is left out."""
    out = ManualScores()
    known = set(known)
    points = points_of(lab)
    delimiter = _delimiter(text)
    try:
        reader = csv.reader(io.StringIO(text.lstrip("\ufeff"), newline=""), delimiter=delimiter)
        header = [h.strip() for h in next(reader, [])]
        missing = [c for c in (FILE, *points) if c not in header]
        if missing:
            out.problems.append(
                f"{name} line 1: missing column{'s' if len(missing) > 1 else ''} "
                f"{', '.join(missing)} (the header must name {', '.join(columns(lab))})"
            )
            return out
        first_line: dict[str, int] = {}
        end = reader.line_num
        for cells in reader:
            line, end = end + 1, reader.line_num  # where the row starts (a cell may span lines)
            if not any(c.strip() for c in cells):
                continue  # a blank line a spreadsheet left
            row = dict(zip(header, cells, strict=False))
            file = (row.get(FILE) or "").strip()
            where = f"{name} line {line} ({file or 'no file'})"
            if len(cells) > len(header):
                out.problems.append(f"{where}: {len(cells)} cells, the header has {len(header)}")
                continue
            if not file:
                out.problems.append(f"{where}: the file column is empty")
                continue
            if file not in known:
                out.problems.append(f"{where}: no report for this file in the graded folder")
                continue
            if file in first_line:
                out.problems.append(
                    f"{where}: a second row for this file (the first is line {first_line[file]})"
                )
                continue
            first_line[file] = line
            scores: dict[str, float | None] = {}
            for qid, most in points.items():
                value, why = _score(row.get(qid) or "", most)
                if why:
                    out.problems.append(f"{where}: {qid}: {why}")
                scores[qid] = value
            out.rows[file] = ManualRow(
                file, (row.get(KEY) or "").strip(), scores, (row.get(COMMENT) or "").strip(), line
            )
    except csv.Error as error:
        out.problems.append(f"{name} line {reader.line_num}: not readable as CSV: {error}")
    return out


def merged_text(scores: ManualScores, lab: Lab) -> str:
    """The copy of merged scores kept in the graded folder (manual-scores.merged.csv)."""
    rows = []
    for row in sorted(scores.rows.values(), key=lambda r: (r.key, r.file)):
        cells = {KEY: row.key, FILE: row.file, COMMENT: row.comment}
        for qid in scored_ids(lab):
            value = row.scores.get(qid)
            cells[qid] = "" if value is None else f"{value:g}"
        rows.append(cells)
    return _csv_text(rows, columns(lab))
