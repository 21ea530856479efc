"""The class overview, `OUT/index.html`: what a lecturer reads before the next lecture.

Pure: the graded submissions (their file, the name of their feedback page, their report as JSON)
in, one self-contained HTML page out; the batch and the merge write it. The page shows the score
distribution (an SVG histogram: no script, no server; it opens from the folder), each question's
and each test's pass rate, the mistakes the checks named, ranked by how many submissions made
them, each with links to those submissions' feedback pages, what went wrong in running them
(timeouts, crashes, skipped cells, a weaker sandbox) and the slowest and heaviest submissions.

A mistake is a test's feedback with its particulars taken out: numbers, arrays and quoted values
become `…`, so "in 503 of 4000 calls" and "in 17 of 4000 calls" count as one. Hidden tests'
feedback is already the kind of failure only (checks/common.py). Everything that comes from a
submission is escaped.
"""

from __future__ import annotations

import re
from collections import Counter, defaultdict
from collections.abc import Sequence
from dataclasses import dataclass
from html import escape
from typing import Any

from grader.model.lab import Lab

BINS = 10  # the histogram's bars, over 0 .. the maximum score
TOP = 10  # the slowest and heaviest submissions shown
MISTAKE_LENGTH = 400  # a mistake's label is cut after this many characters (its fix comes last)
SHOWN_LINKS = 30  # links per mistake or status before "and N more"
GOOD_ISOLATION = "bwrap"

STYLE = """
body { font-family: system-ui, sans-serif; max-width: 60rem; margin: 2rem auto; padding: 0 1rem;
       color: #1b1b1b; line-height: 1.45; }
table { border-collapse: collapse; margin: 1rem 0; }
th, td { border: 1px solid #ccc; padding: .3rem .7rem; text-align: left; vertical-align: top; }
td.number { text-align: right; font-variant-numeric: tabular-nums; white-space: nowrap; }
td.rate { white-space: nowrap; }
.bar { display: inline-block; height: .8rem; background: #1f77b4; }
.links a { margin-right: .6rem; font-family: ui-monospace, monospace; font-size: .85rem; }
.mistake { font-family: ui-monospace, monospace; font-size: .9rem; }
figure svg { max-width: 100%; height: auto; }
.note { color: #555; }
"""


@dataclass(frozen=True)
class ClassEntry:
    """One graded submission as the overview sees it."""

    file: str  # its path relative to the class folder
    page: str  # its feedback page, relative to the overview (`<stem>.html`)
    report: dict[str, Any]  # its JSON report


_PARTICULARS = re.compile(
    r"\[[^\[\]]*\]"  # an array or list shown: [0.26, -1.19, ...]
    r"|'[^']*'|\"[^\"]*\""  # a quoted value
    r"|-?\d+(?:\.\d+)?(?:e[+-]?\d+)?",  # a number
    re.IGNORECASE,
)


def mistake_of(feedback: str) -> str:
    """A test's feedback with its particulars replaced by `…`: one label for one mistake."""
    text = _PARTICULARS.sub("…", feedback.strip().splitlines()[0] if feedback.strip() else "")
    text = re.sub(r"(…[\s,]*)+…", "…", text)
    return text if len(text) <= MISTAKE_LENGTH else text[: MISTAKE_LENGTH - 1] + "…"


def _text(value: object) -> str:
    return escape(str(value), quote=True)


def _link(entry: ClassEntry) -> str:
    return f'<a href="{_text(entry.page)}">{_text(entry.file)}</a>'


def _links(entries: Sequence[ClassEntry]) -> str:
    shown = " ".join(_link(e) for e in entries[:SHOWN_LINKS])
    more = len(entries) - SHOWN_LINKS
    return f'<span class="links">{shown}{f" and {more} more" if more > 0 else ""}</span>'


def _number(value: Any, default: float = 0.0) -> float:
    return float(value) if isinstance(value, (int, float)) else default


def histogram_svg(scores: Sequence[float], max_score: float, bins: int = BINS) -> str:
    """The score distribution as bars over 0 .. max_score, the count above each bar."""
    width, height, pad, bottom = 560, 220, 30, 40
    counts = [0] * bins
    for score in scores:
        where = int(bins * score / max_score) if max_score > 0 else 0
        counts[min(max(where, 0), bins - 1)] += 1
    tallest = max(counts) or 1
    step = (width - 2 * pad) / bins
    bars = []
    for i, count in enumerate(counts):
        h = (height - pad - bottom) * count / tallest
        x, y = pad + i * step, height - bottom - h
        low, high = max_score * i / bins, max_score * (i + 1) / bins
        bars.append(
            f'<rect x="{x + 2:.1f}" y="{y:.1f}" width="{step - 4:.1f}" height="{h:.1f}" '
            f'fill="#1f77b4"><title>{low:g}–{high:g}: {count}</title></rect>'
            f'<text x="{x + step / 2:.1f}" y="{y - 4:.1f}" text-anchor="middle" '
            f'font-size="12">{count}</text>'
            f'<text x="{x + step / 2:.1f}" y="{height - bottom + 16:.1f}" text-anchor="middle" '
            f'font-size="11">{low:g}</text>'
        )
    axis = (
        f'<line x1="{pad}" y1="{height - bottom}" x2="{width - pad}" y2="{height - bottom}" '
        'stroke="#333"/>'
        f'<text x="{width - pad}" y="{height - bottom + 16}" text-anchor="middle" '
        f'font-size="11">{max_score:g}</text>'
        f'<text x="{width / 2}" y="{height - 6}" text-anchor="middle" font-size="12">score</text>'
    )
    return (
        f'<svg xmlns="http://www.w3.org/2000/svg" viewBox="0 0 {width} {height}" '
        f'width="{width}" height="{height}" role="img" aria-label="score distribution">'
        f"{''.join(bars)}{axis}</svg>"
    )


def _rate_cell(part: int, whole: int) -> str:
    share = part / whole if whole else 0.0
    return (
        f'<td class="number">{part} / {whole}</td>'
        f'<td class="rate"><span class="bar" style="width:{8 * share:.2f}rem"></span> {100 * share:.0f}%</td>'
    )


def _questions_table(entries: Sequence[ClassEntry], lab: Lab) -> str:
    full: Counter[str] = Counter()
    points: defaultdict[str, float] = defaultdict(float)
    passed: Counter[tuple[str, str]] = Counter()
    for entry in entries:
        for question in entry.report.get("questions", []):
            qid = question.get("id", "")
            points[qid] += _number(question.get("score"))
            if _number(question.get("score")) >= _number(question.get("max_score"), 1.0):
                full[qid] += 1
            for test in question.get("tests", []):
                if test.get("status") == "passed":
                    passed[(qid, test.get("name", ""))] += 1
    n = len(entries)
    rows = []
    for question in lab.questions:
        mean = points[question.id] / n if n else 0.0
        rows.append(
            f"<tr><th>{_text(question.id)}</th><td>all tests</td>"
            f"{_rate_cell(full[question.id], n)}"
            f'<td class="number">{mean:.2f} / {question.max_score:g}</td></tr>'
        )
        for test in question.tests:
            hidden = " (hidden)" if test.hidden else ""
            rows.append(
                f"<tr><td></td><td>{_text(test.name)}{hidden}</td>"
                f"{_rate_cell(passed[(question.id, test.name)], n)}<td></td></tr>"
            )
    head = "<tr><th>question</th><th>test</th><th>passed</th><th></th><th>mean score</th></tr>"
    return f"<table>{head}{''.join(rows)}</table>"


def _mistakes(entries: Sequence[ClassEntry]) -> str:
    made: defaultdict[tuple[str, str, str], list[ClassEntry]] = defaultdict(list)
    for entry in entries:
        seen = set()
        for question in entry.report.get("questions", []):
            for test in question.get("tests", []):
                if test.get("status") == "passed":
                    continue
                label = mistake_of(str(test.get("feedback") or test.get("status", "")))
                key = (str(question.get("id", "")), str(test.get("name", "")), label)
                if key not in seen:
                    seen.add(key)
                    made[key].append(entry)
    if not made:
        return "<p>No test failed.</p>"
    ranked = sorted(made.items(), key=lambda item: (-len(item[1]), item[0]))
    rows = "".join(
        f'<tr><td class="number">{len(subs)}</td><td>{_text(qid)}</td><td>{_text(test)}</td>'
        f'<td class="mistake">{_text(label)}</td><td>{_links(subs)}</td></tr>'
        for (qid, test, label), subs in ranked
    )
    head = "<tr><th>submissions</th><th>question</th><th>test</th><th>mistake</th><th></th></tr>"
    return f"<table>{head}{rows}</table>"


def _execution(entries: Sequence[ClassEntry]) -> str:
    groups: defaultdict[str, list[ClassEntry]] = defaultdict(list)
    for entry in entries:
        execution = entry.report.get("execution", {})
        status = str(execution.get("status", "unknown"))
        if status != "ok":
            groups[f"status: {status}"].append(entry)
        if execution.get("skipped_cells"):
            groups["cells skipped (they crashed or hung the kernel)"].append(entry)
        isolation = str(execution.get("isolation", ""))
        if isolation != GOOD_ISOLATION:
            groups[f"isolation: {isolation or 'unknown'} (not bubblewrap)"].append(entry)
    if not groups:
        return "<p>Every notebook ran without errors, under bubblewrap.</p>"
    rows = "".join(
        f'<tr><td>{_text(what)}</td><td class="number">{len(subs)}</td><td>{_links(subs)}</td></tr>'
        for what, subs in sorted(groups.items(), key=lambda item: (-len(item[1]), item[0]))
    )
    return f"<table><tr><th>what happened</th><th>submissions</th><th></th></tr>{rows}</table>"


def _heaviest(entries: Sequence[ClassEntry]) -> str:
    def seconds(entry: ClassEntry) -> float:
        return _number(entry.report.get("execution", {}).get("seconds"))

    def memory(entry: ClassEntry) -> float:
        used = entry.report.get("execution", {}).get("resources") or {}
        return _number(used.get("peak_memory"))

    slowest = sorted(entries, key=seconds, reverse=True)[:TOP]
    rows = "".join(
        f'<tr><td>{_link(e)}</td><td class="number">{seconds(e):.1f} s</td></tr>' for e in slowest
    )
    parts = [f"<h3>Slowest</h3><table><tr><th>submission</th><th>time</th></tr>{rows}</table>"]
    measured = [e for e in entries if memory(e) > 0]
    if measured:
        heavy = sorted(measured, key=memory, reverse=True)[:TOP]
        rows = "".join(
            f'<tr><td>{_link(e)}</td><td class="number">{memory(e) / 2**20:.0f} MiB</td></tr>'
            for e in heavy
        )
        parts.append(
            "<h3>Heaviest</h3><table><tr><th>submission</th><th>peak memory</th></tr>"
            f"{rows}</table>"
        )
    else:
        parts.append('<p class="note">No memory was measured (no cgroups on this machine).</p>')
    return "".join(parts)


def overview_html(entries: Sequence[ClassEntry], lab: Lab) -> str:
    """The class overview page for the graded submissions `entries`."""
    entries = sorted(entries, key=lambda e: e.file)
    scores = [_number(e.report.get("score")) for e in entries]
    n = len(entries)
    mean = sum(scores) / n if n else 0.0
    ordered = sorted(scores)
    median = (ordered[(n - 1) // 2] + ordered[n // 2]) / 2 if n else 0.0
    title = f"{lab.title}: class overview"
    summary = (
        f"<p>{n} submissions graded; mean {mean:.2f}, median {median:g} of {lab.max_score:g} "
        "(the automatic score; written answers are scored by hand, in "
        '<a href="answers/index.html">the answers\' pages</a>, and totalled in '
        '<a href="gradebook.csv">gradebook.csv</a>).</p>'
    )
    body = [
        f"<h1>{_text(title)}</h1>",
        summary,
        "<h2>Scores</h2>",
        f"<figure>{histogram_svg(scores, lab.max_score)}"
        f"<figcaption>How many submissions scored in each band of the automatic score."
        "</figcaption></figure>",
        "<h2>Questions and tests</h2>",
        _questions_table(entries, lab),
        "<h2>Mistakes, most common first</h2>",
        '<p class="note">Each failed test\'s feedback, its numbers and values left out; the '
        "links open those submissions' feedback pages.</p>",
        _mistakes(entries),
        "<h2>Running the notebooks</h2>",
        _execution(entries),
        _heaviest(entries),
    ]
    return (
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
        f"<title>{_text(title)}</title><style>{STYLE}</style></head>"
        f"<body>{''.join(body)}</body></html>\n"
    )
