"""`manual-scores.csv`: the TA's scores of the written answers, typed by hand, and how they are read.

One row per submission, sorted by key (the key the answer pages show beside each answer, so a TA
finds the row by it), one column per scored written question (the lab's `written` with points above
0), and a comment:

    key,file,Q5.believable,Q5.p_random,Q5.uses,Q6.best_loss,comment,answer_digests,stale
    3kq8zv,alice/lab3.ipynb,1,0.5,,,the plots contradict Q5.p_random,Q5.believable:1f0c...,

A score is a number from 0 to the question's points; empty means not scored yet. Rows are matched
to reports by `file`; a `key` given must be that file's key. `answer_digests` records a short
digest of each scored answer's text as the TA read it; when a resubmission changes a scored
answer, its score is stale (`stale` names the questions) until the TA writes `confirm` in `stale`
and merges again. Only `file` and the scored questions' columns are required. Reading never
raises on a TA's mistake: it returns every problem as a one-line message naming the CSV line and
the file.
"""

from __future__ import annotations

import csv
import hashlib
import io
import math
import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

from grader.model.lab import Lab
from grader.model.results import GradingResults

MANUAL = "manual-scores.csv"
MERGED = "manual-scores.merged.csv"  # the last merged scores, kept in the graded folder
FILE, KEY, COMMENT = "file", "key", "comment"
DIGESTS, STALE = "answer_digests", "stale"  # written by the batch; the TA writes CONFIRM in STALE
CONFIRM = "confirm"
_DECIMAL_COMMA = re.compile(r"^\s*[+-]?\d+,\d+\s*$")


def scored_ids(lab: Lab) -> tuple[str, ...]:
    """The written questions a TA scores (the rest are read and commented, not scored)."""
    return tuple(w.id for w in lab.written if w.points > 0)


def points_of(lab: Lab) -> dict[str, float]:
    return {w.id: w.points for w in lab.written if w.points > 0}


def columns(lab: Lab) -> tuple[str, ...]:
    return (KEY, FILE, *scored_ids(lab), COMMENT, DIGESTS, STALE)


def text_digest(text: str) -> str:
    """A short digest of an answer's text (what a score was given for)."""
    return hashlib.sha256(text.strip().encode("utf-8")).hexdigest()[:10]


def digests_of(answers: Iterable[tuple[str, str]], lab: Lab) -> dict[str, str]:
    """Each scored question's digest, from (answer id, text) pairs; a missing answer counts as
    empty text."""
    texts = dict(answers)
    return {qid: text_digest(texts.get(qid, "")) for qid in scored_ids(lab)}


def report_digests(report: GradingResults, lab: Lab) -> dict[str, str]:
    """`digests_of` a report's written answers."""
    return digests_of(((a.id, a.text) for a in report.answers), lab)


def format_digests(digests: Mapping[str, str]) -> str:
    return " ".join(f"{qid}:{value}" for qid, value in digests.items())


def parse_digests(cell: str) -> dict[str, str]:
    """The `answer_digests` cell read back; what does not look like `id:digest` is ignored."""
    pairs = (part.rpartition(":") for part in cell.split())
    return {qid: value for qid, _, value in pairs if qid and value}


def stale_text(stale: Iterable[str]) -> str:
    """What the `stale` cell says of scores given to an answer that has changed since."""
    names = ", ".join(stale)
    return (
        f"answer changed since scored: {names}; re-read, then write {CONFIRM} here" if names else ""
    )


@dataclass(frozen=True)
class ManualRow:
    file: str
    key: str
    scores: dict[str, float | None]  # None: not scored yet
    comment: str = ""
    line: int = 0
    seen: dict[str, str] = field(default_factory=dict)  # question -> digest of the text scored
    confirmed: bool = False  # `confirm` in its stale cell: the TA stands by the scores as they are


def stale_of(row: ManualRow | None, current: Mapping[str, str]) -> tuple[str, ...]:
    """The questions whose score in `row` was given to a text other than the current one
    (`current`: `digests_of` the submission now). No digest recorded: nothing to compare."""
    if row is None or row.confirmed:
        return ()
    return tuple(
        qid
        for qid, value in row.scores.items()
        if value is not None and row.seen.get(qid, current.get(qid)) != current.get(qid)
    )


@dataclass
class ManualScores:
    rows: dict[str, ManualRow] = field(default_factory=dict)  # file -> row
    problems: list[str] = field(default_factory=list)  # one line each; empty when all fit
    notes: list[str] = field(default_factory=list)  # rows left out that stop nothing (departed)


def _csv_text(rows: Iterable[dict[str, str]], header: Iterable[str]) -> str:
    sink = io.StringIO()
    writer = csv.DictWriter(sink, fieldnames=list(header), lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    return sink.getvalue()


def _new_rows(
    keys: Mapping[str, str], digests: Mapping[str, Mapping[str, str]] | None
) -> list[dict[str, str]]:
    return [
        {KEY: key, FILE: file, DIGESTS: format_digests((digests or {}).get(file, {}))}
        for file, key in sorted(keys.items(), key=lambda kv: kv[1])
    ]


def template(
    keys: Mapping[str, str], lab: Lab, digests: Mapping[str, Mapping[str, str]] | None = None
) -> str:
    """A fresh manual-scores.csv: a row per submission (file -> key), sorted by key, no scores,
    each with the digests of its answers as the pages show them (file -> `digests_of`)."""
    return _csv_text(_new_rows(keys, digests), columns(lab))


def with_new_rows(
    text: str, keys: Mapping[str, str], digests: Mapping[str, Mapping[str, str]] | None = None
) -> str | None:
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
    new = [row for row in _new_rows(keys, digests) if row[FILE] not in present]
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


def read(
    text: str,
    known: Iterable[str],
    lab: Lab,
    name: str = MANUAL,
    keys: Mapping[str, str] | None = None,
    departed: Iterable[str] = (),
) -> ManualScores:
    """The scores in `text` of `lab`'s written questions for the submissions `known` (relative
    paths). With `keys` (file -> key), a row's key, when given, must be its file's. A row for a
    submission that left the class (`departed`: its report is kept, out of the gradebook) is
    said to be so. What does not fit goes to `problems`, one line each naming `name`, the line and
    the file, and is left out."""
    departed = set(departed)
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
                f"{', '.join(missing)} (the header must name {', '.join((FILE, *points))}; "
                f"{', '.join(c for c in columns(lab) if c not in (FILE, *points))} may be left out)"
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
            if file in departed:
                out.notes.append(f"{where}: left out, this file left the class at the last batch")
                continue
            if file not in known:
                out.problems.append(f"{where}: no report for this file in the graded folder")
                continue
            if file in first_line:
                out.problems.append(
                    f"{where}: a second row for this file (the first is line {first_line[file]})"
                )
                continue
            key = (row.get(KEY) or "").strip()
            if keys is not None and key and key.lower() != keys.get(file, "").lower():
                owner = next((f for f, k in keys.items() if k.lower() == key.lower()), None)
                out.problems.append(
                    f"{where}: key {key} is not this file's (its key is {keys.get(file, '?')}"
                    + (f"; {key} is {owner}'s)" if owner else "; no submission has that key)")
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
                file,
                key,
                scores,
                (row.get(COMMENT) or "").strip(),
                line,
                parse_digests(row.get(DIGESTS) or ""),
                (row.get(STALE) or "").strip().lower() == CONFIRM,
            )
    except csv.Error as error:
        out.problems.append(f"{name} line {reader.line_num}: not readable as CSV: {error}")
    return out


def settled(
    scores: ManualScores, current: Mapping[str, Mapping[str, str]]
) -> tuple[ManualScores, dict[str, tuple[str, ...]]]:
    """The scores as a merge keeps them, and each file's stale questions. `current`: file ->
    `digests_of` its answers now. A row confirmed, or without a digest for a question, or with no
    score for it, is taken to be for the current text; the others keep the digest they had."""
    rows, stale = {}, {}
    for file, row in scores.rows.items():
        now = dict(current.get(file, {}))
        seen = {
            qid: now[qid]
            if row.confirmed or qid not in row.seen or row.scores.get(qid) is None
            else row.seen[qid]
            for qid in now
        }
        rows[file] = ManualRow(file, row.key, row.scores, row.comment, row.line, seen)
        if found := stale_of(rows[file], now):
            stale[file] = found
    return ManualScores(rows, list(scores.problems)), stale


def refreshed(
    text: str,
    current: Mapping[str, Mapping[str, str]],
    merged: ManualScores,
    lab: Lab,
) -> tuple[str | None, dict[str, tuple[str, ...]]]:
    """A batch's update of the TA's manual-scores.csv (`text`): each row's `answer_digests` and
    `stale` cells brought up to date with the answers now (`current`: file -> `digests_of`) and
    the last merge (`merged`); every other cell as typed. Returns the new text (None when nothing
    changes or it cannot be read) and each file's stale questions.

    A scored question keeps the digest it was scored for (the merge's, once merged); an unscored
    one follows the answer. A `confirm` not merged yet is left for the merge."""
    delimiter = _delimiter(text)
    try:
        reader = csv.DictReader(io.StringIO(text.lstrip("\ufeff"), newline=""), delimiter=delimiter)
        header = [h.strip() for h in reader.fieldnames or []]
        reader.fieldnames = header
        rows = list(reader)
    except csv.Error:
        return None, {}
    if FILE not in header:
        return None, {}
    if any(None in row for row in rows):
        return None, {}  # a row with more cells than the header: left as typed
    points = points_of(lab)
    stale: dict[str, tuple[str, ...]] = {}
    changed = False
    for row in rows:
        file = (row.get(FILE) or "").strip()
        if file not in current:
            continue
        now, old = current[file], parse_digests(row.get(DIGESTS) or "")
        done = merged.rows.get(file)
        scored = {q for q in points if (row.get(q) or "").strip()} | {
            q for q, v in (done.scores.items() if done else ()) if v is not None
        }
        recorded = {**old, **(done.seen if done else {})}
        digests = {q: recorded.get(q, now[q]) if q in scored else now[q] for q in now}
        found = tuple(q for q in now if digests[q] != now[q])
        confirm = (row.get(STALE) or "").strip().lower() == CONFIRM
        if found and confirm and recorded == old:  # confirmed, not merged yet: for the merge
            cells = {DIGESTS: format_digests(old), STALE: row.get(STALE) or ""}
        else:
            cells = {DIGESTS: format_digests(digests), STALE: stale_text(found)}
        if found:
            stale[file] = found
        if DIGESTS not in header and not found:
            continue  # a sheet without the columns gains them only to say something is stale
        if any((row.get(k) or "") != v for k, v in cells.items()):
            row.update(cells)
            changed = True
    if not changed:
        return None, stale
    out = [*header, *(c for c in (DIGESTS, STALE) if c not in header)]
    sink = io.StringIO()
    end = "\r\n" if "\r\n" in text else "\n"
    writer = csv.DictWriter(
        sink, fieldnames=out, delimiter=delimiter, lineterminator=end, restval=""
    )
    writer.writeheader()
    writer.writerows({k: v or "" for k, v in row.items() if k in out} for row in rows)
    bom = "\ufeff" if text.startswith("\ufeff") else ""
    return bom + sink.getvalue(), stale


def merged_text(
    scores: ManualScores, lab: Lab, stale: Mapping[str, Iterable[str]] | None = None
) -> str:
    """The copy of merged scores kept in the graded folder (manual-scores.merged.csv), with the
    digests of the texts the scores are for and what is stale."""
    rows = []
    for row in sorted(scores.rows.values(), key=lambda r: (r.key, r.file)):
        cells = {
            KEY: row.key,
            FILE: row.file,
            COMMENT: row.comment,
            DIGESTS: format_digests(row.seen),
            STALE: stale_text((stale or {}).get(row.file, ())),
        }
        for qid in scored_ids(lab):
            value = row.scores.get(qid)
            cells[qid] = "" if value is None else f"{value:g}"
        rows.append(cells)
    return _csv_text(rows, columns(lab))
