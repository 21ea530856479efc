"""The class overview, `OUT/index.html`: what a lecturer reads before the next lecture.

Pure: the graded submissions (their file, the name of their feedback page, their report read
back, their final score where a course file gives one) in, one self-contained HTML page out; the batch
and the merge write it. The page shows the score distribution (an SVG histogram: no script, no
server; it opens from the folder) of the final score where there is one, else of the automatic
score, and says which; each question's and each test's pass rate; the submissions that were not
attempted (every graded function still the starter's stub, or missing, and no written answer) or
could not be graded (not a notebook, the grader's own failure), in a short list of their own; the
mistakes the checks named in the others, one row per mistake ranked by how many submissions made
it, each with links to those submissions' feedback pages; what went wrong in running the
notebooks that ran (timeouts, crashes, skipped cells, a weaker sandbox) and the slowest and
heaviest submissions.

A mistake is a test's feedback with its particulars taken out: standalone numbers, lists of them
and quoted values become `…`, so "in 503 of 4000 calls" and "in 17 of 4000 calls" count as one;
names keep their digits ("lab3.ipynb", "Q2", "float32"). A mistake that fails several tests of a
submission counts that submission once. Hidden tests' feedback is already the kind of failure only
(checks/common.py). Everything that comes from a submission is escaped.
"""

from __future__ import annotations

import re
from collections import Counter, defaultdict
from collections.abc import Sequence
from dataclasses import dataclass
from html import escape
from pathlib import PurePosixPath

from grader.model.lab import Lab
from grader.model.results import GradingResults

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
    report: GradingResults  # its report, read back
    final: float | None = None  # its `final` in gradebook.csv; None: it has none (yet)
    unscored: int = 0  # its written answers that the TA has not scored yet


# A number standing alone: not a part of a name (lab3, Q2, float32, x_1) or of a file's name.
_NUMBER = re.compile(r"(?<![\w.])[-+]?\d+(?:\.\d+)?(?:e[+-]?\d+)?(?!\.?\w)", re.IGNORECASE)
# A quoted value (not an apostrophe: "the model's"), unless what it quotes is a name.
_QUOTED = re.compile(r"""(?<!\w)('[^'\n]*'|"[^"\n]*")(?!\w)""")
_NAME = re.compile(r"[A-Za-z_][\w.\-]*")
# A list or array of values once its numbers are out: […, …, …], [[…], […]], (…, …).
_VALUES = re.compile(r"(?<!\w)(?:\[[…\s,.]*\]|\([…\s,.]*,[…\s,.]*\))")


def _unquoted(match: re.Match[str]) -> str:
    return match.group(0) if _NAME.fullmatch(match.group(0)[1:-1]) else "…"


def mistake_of(feedback: str) -> str:
    """A test's feedback with its particulars replaced by `…`: one label for one mistake."""
    text = feedback.strip().splitlines()[0] if feedback.strip() else ""
    text = _NUMBER.sub("…", _QUOTED.sub(_unquoted, text))
    while (shorter := _VALUES.sub("…", text)) != text:
        text = shorter
    text = re.sub(r"…(?:[\s,]*…)+", "…", text)
    return text if len(text) <= MISTAKE_LENGTH else text[: MISTAKE_LENGTH - 1] + "…"


# What a test that could not judge an unwritten function says (checks/common.py, failed_call).
_UNWRITTEN = re.compile(
    r"^\w+ is not (?:implemented yet \(it raises NotImplementedError\)|defined: keep the)"
)
NOT_GRADED = {  # execution statuses of a submission the grader could not grade
    "invalid_notebook": "not a notebook the grader can read",
    "grader_error": "the grader failed on it",
}


def not_graded(report: GradingResults) -> bool:
    """True for a submission the grader could not grade: it never ran (not a notebook), or the
    grader failed on it."""
    return report.execution.status in NOT_GRADED


# What the cells of a blank notebook raise: its stubs, and the names they never defined.
_BLANK_ERRORS = frozenset({"NotImplementedError", "NameError"})


def not_attempted(report: GradingResults) -> bool:
    """True for a blank submission: no test passed, every test failed only because its function
    is still the starter's stub (or not defined), its cells raised nothing but what stubs cause
    (a SyntaxError is code written), and no written answer is written."""
    if (
        not_graded(report)
        or any(e.kind not in _BLANK_ERRORS for e in report.execution.errors)
        or any(a.status == "answered" for a in report.answers)
    ):
        return False
    tests = [t for q in report.questions for t in q.tests]
    return bool(tests) and all(t.status != "passed" and _UNWRITTEN.match(t.feedback) for t in tests)


def _text(value: object) -> str:
    return escape(str(value), quote=True)


def _link(entry: ClassEntry) -> str:
    return f'<a href="{_text(entry.page)}">{_text(entry.file)}</a>'


def _links(entries: Sequence[ClassEntry]) -> str:
    shown = " ".join(_link(e) for e in entries[:SHOWN_LINKS])
    more = len(entries) - SHOWN_LINKS
    return f'<span class="links">{shown}{f" and {more} more" if more > 0 else ""}</span>'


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


def _rates_note(counted: int, set_aside: int) -> str:
    """What the pass rates count: the submissions attempted and graded, not those set aside."""
    apart = (
        f" (the {set_aside} not attempted or not graded, below, are left out)" if set_aside else ""
    )
    return f'<p class="note">Of the {counted} submissions attempted and graded{apart}.</p>'


def _questions_table(entries: Sequence[ClassEntry], lab: Lab) -> str:
    full: Counter[str] = Counter()
    points: defaultdict[str, float] = defaultdict(float)
    passed: Counter[tuple[str, str]] = Counter()
    for entry in entries:
        for question in entry.report.questions:
            qid = question.id
            points[qid] += question.score
            if question.score >= question.max_score:
                full[qid] += 1
            for test in question.tests:
                if test.status == "passed":
                    passed[(qid, test.name)] += 1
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
    made: defaultdict[str, list[ClassEntry]] = defaultdict(list)
    where: defaultdict[str, set[tuple[str, str]]] = defaultdict(set)
    for entry in entries:
        for question in entry.report.questions:
            qid = question.id
            for test in question.tests:
                if test.status == "passed":
                    continue
                name, feedback = test.name, test.feedback
                label = mistake_of(feedback) if feedback.strip() else f"{name}: {test.status}"
                where[label].add((qid, name))
                if not made[label] or made[label][-1] is not entry:  # a submission counts once
                    made[label].append(entry)
    if not made:
        return "<p>No test failed.</p>"
    ranked = sorted(made.items(), key=lambda item: (-len(item[1]), item[0]))
    rows = "".join(
        f'<tr><td class="number">{len(subs)}</td><td class="mistake">{_text(label)}</td>'
        f"<td>{_tests(where[label])}</td><td>{_links(subs)}</td></tr>"
        for label, subs in ranked
    )
    head = "<tr><th>submissions</th><th>mistake</th><th>tests it failed</th><th></th></tr>"
    return f"<table>{head}{rows}</table>"


def _tests(where: set[tuple[str, str]]) -> str:
    by_question: defaultdict[str, list[str]] = defaultdict(list)
    for qid, name in sorted(where):
        by_question[qid].append(name)
    return "<br>".join(
        f"{_text(qid)}: {'; '.join(_text(n) for n in names)}" for qid, names in by_question.items()
    )


def _reason(entry: ClassEntry) -> str:
    """Why a submission could not be graded, its own file's name taken out (so that one reason
    is one row)."""
    execution = entry.report.execution
    status = execution.status
    message = execution.message.replace(PurePosixPath(entry.file).name, "the file")
    return f"not graded, {NOT_GRADED.get(status, status)} (status: {status}): {mistake_of(message)}"


NOT_ATTEMPTED = (
    "not attempted: every graded function is still the starter's stub (or not defined) and no "
    "written answer is written"
)


def _set_aside(entries: Sequence[ClassEntry]) -> str:
    groups: defaultdict[str, list[ClassEntry]] = defaultdict(list)
    for entry in entries:
        groups[_reason(entry) if not_graded(entry.report) else NOT_ATTEMPTED].append(entry)
    if not groups:
        return "<p>Every submission was attempted and graded.</p>"
    rows = "".join(
        f'<tr><td>{_text(what)}</td><td class="number">{len(subs)}</td><td>{_links(subs)}</td></tr>'
        for what, subs in sorted(groups.items(), key=lambda item: (-len(item[1]), item[0]))
    )
    return f"<table><tr><th>what</th><th>submissions</th><th></th></tr>{rows}</table>"


def _execution(entries: Sequence[ClassEntry]) -> str:
    """What went wrong in running the notebooks that ran (not those the grader could not grade:
    they never ran, or their run is not known, and the list above has them)."""
    groups: defaultdict[str, list[ClassEntry]] = defaultdict(list)
    for entry in entries:
        execution = entry.report.execution
        status = execution.status
        if status != "ok":
            groups[f"status: {status}"].append(entry)
        if execution.skipped_cells:
            groups["cells skipped (they crashed or hung the kernel)"].append(entry)
        isolation = execution.isolation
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
        return entry.report.execution.seconds

    def memory(entry: ClassEntry) -> float:
        used = entry.report.execution.resources
        return float(used.peak_memory or 0) if used is not None else 0.0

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


def _mean_median(scores: Sequence[float]) -> tuple[float, float]:
    n, ordered = len(scores), sorted(scores)
    if not n:
        return 0.0, 0.0
    return sum(ordered) / n, (ordered[(n - 1) // 2] + ordered[n // 2]) / 2


def _scores(
    entries: Sequence[ClassEntry], lab: Lab, final_max: float | None, set_aside: int
) -> list[str]:
    """The summary and the histogram: of the final score where the course gives one
    (`final_max`, its maximum), else of the automatic score; each says which it shows."""
    automatic = [e.report.score for e in entries]
    mean, median = _mean_median(automatic)
    summary = f"<p>{len(entries)} submissions graded"
    if set_aside:
        summary += f" ({set_aside} of them not attempted or not gradable: they score 0)"
    pages = (
        'written answers are scored by hand, in <a href="answers/index.html">the answers\' '
        'pages</a>, and totalled in <a href="gradebook.csv">gradebook.csv</a>'
    )
    notes = []
    if final_max is None:
        scores, top, shown = automatic, lab.max_score, "the automatic score"
        summary += f". The automatic score: mean {mean:.2f}, median {median:g} of {top:g}"
    else:
        scores, top, shown = (
            [e.final for e in entries if e.final is not None],
            final_max,
            "the final score",
        )
        final_mean, final_median = _mean_median(scores)
        summary += (
            ". The final score, as gradebook.csv had it when this page was written (the "
            "automatic score plus the TA's scores of the written answers merged so far, less the "
            f"late penalty): mean {final_mean:.2f}, "
            f"median {final_median:g} of {top:g}. The automatic score alone: mean {mean:.2f}, "
            f"median {median:g} of {lab.max_score:g}"
        )
        if missing := len(entries) - len(scores):
            notes.append(
                f"{missing} have no final in gradebook.csv (no submission time known: the TA "
                "decides) and are not in the histogram"
            )
        if unscored := sum(1 for e in entries if e.final is not None and e.unscored):
            notes.append(
                f"{unscored} have written answers not scored yet, counted as 0 in their final "
                "until they are"
            )
    summary += f" ({pages}).</p>"
    if notes:
        summary += f'<p class="note">{"; ".join(notes)}.</p>'
    caption = f"How many submissions scored in each band of {shown} (of {top:g})."
    return [
        summary,
        f"<figure>{histogram_svg(scores, top)}<figcaption>{caption}</figcaption></figure>",
    ]


def overview_html(entries: Sequence[ClassEntry], lab: Lab, final_max: float | None = None) -> str:
    """The class overview page for the graded submissions `entries`; `final_max`, the maximum of
    the final score, when a course file gives each its final (`ClassEntry.final`)."""
    entries = sorted(entries, key=lambda e: e.file)
    aside = [not_graded(e.report) or not_attempted(e.report) for e in entries]
    set_aside = [e for e, out in zip(entries, aside, strict=True) if out]
    others = [e for e, out in zip(entries, aside, strict=True) if not out]
    ran = [e for e in entries if not not_graded(e.report)]
    title = f"{lab.title}: class overview"
    body = [
        f"<h1>{_text(title)}</h1>",
        "<h2>Scores</h2>",
        *_scores(entries, lab, final_max, len(set_aside)),
        "<h2>Questions and tests</h2>",
        _rates_note(len(others), len(set_aside)),
        _questions_table(others, lab),
        "<h2>Not attempted or not graded</h2>",
        '<p class="note">These score 0 and are left out of the mistakes below.</p>',
        _set_aside(set_aside),
        "<h2>Mistakes, most common first</h2>",
        '<p class="note">Each failed test\'s feedback, its numbers and values left out, one row '
        "per mistake however many tests it failed, counted in submissions; the links open those "
        "submissions' feedback pages.</p>",
        _mistakes(others),
        "<h2>Running the notebooks</h2>",
        _execution(ran),
        _heaviest(ran),
    ]
    return (
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
        f"<title>{_text(title)}</title><style>{STYLE}</style></head>"
        f"<body>{''.join(body)}</body></html>\n"
    )
