"""The TA's reading pages for written answers: `answers/index.html` and one page per question.

Pure: graded submissions (their relative path and report) and the solution's declarations in,
HTML strings out; `grader.batch` writes them. Each question's page shows the model answer and the
marking notes, then every submission's answer, in an order shuffled per question (the same for
the same class, whatever order the reports come in) so that no student is always read first or
tired-last. Each answer carries its submission's key: six characters from a hash of the
submission's relative path, stable across re-grades, and the same key `manual-scores.csv` shows
on that submission's row. With `anonymous` the pages never name a file. Every student text goes
through `markdown_as_safe_html`: HTML escaped, unsafe links dropped, math as typed. An answer
whose text is also the submission's answer to other questions (one cell under a question cell
that asks them together) says so; one whose hand score is stale (the text changed since it was
scored, `manual.refreshed`) is marked.
"""

from __future__ import annotations

import hashlib
import re
from collections.abc import Collection, Iterable, Mapping, Sequence
from dataclasses import dataclass
from html import escape

from grader.answers.declared import AnswerSpec
from grader.model.lab import Lab
from grader.model.results import AnswerStatus, GradingResults, WrittenAnswer
from grader.reports.safe_markdown import markdown_as_safe_html

KEY_LENGTH = 6
# No 0/o, 1/l/i: a key a TA copies by hand onto paper or into a spreadsheet.
KEY_ALPHABET = "23456789abcdefghjkmnpqrstuvwxyz"
STATUS_LABEL: dict[str, str] = {
    "answered": "answered",
    "unanswered": "unanswered",
    "not_found": "not found",
}

STYLE = """
body { font-family: system-ui, sans-serif; max-width: 52rem; margin: 2rem auto; padding: 0 1rem;
       color: #1b1b1b; line-height: 1.45; }
table { border-collapse: collapse; margin: 1rem 0; }
th, td { border: 1px solid #ccc; padding: .3rem .7rem; text-align: left; }
.reference { background: #eef4fb; border: 1px solid #b9cfe8; padding: .2rem 1rem .6rem; }
article { border-top: 2px solid #ccc; padding: .4rem 0 .8rem; }
.head { display: flex; gap: 1rem; align-items: baseline; flex-wrap: wrap; }
.key { font-family: ui-monospace, monospace; font-size: 1.2rem; font-weight: bold;
       background: #fff3c4; padding: 0 .4rem; }
.file { color: #555; font-family: ui-monospace, monospace; }
.unanswered, .not_found { color: #a1260d; font-weight: bold; }
.stale { color: #a1260d; font-weight: bold; }
.shared { background: #f3eefb; border-left: 3px solid #9b7fd1; padding: .1rem .6rem; }
.math { font-family: ui-monospace, monospace; background: #f5f5f5; }
pre { white-space: pre-wrap; background: #f5f5f5; padding: .5rem .7rem; }
nav { margin: 1rem 0; }
"""


@dataclass(frozen=True)
class Graded:
    """One graded submission: its path relative to the batch's input folder, and its report."""

    relative: str
    results: GradingResults


def _digest(text: str) -> int:
    return int.from_bytes(hashlib.sha256(text.encode("utf-8")).digest(), "big")


def _encode(number: int, length: int) -> str:
    chars = []
    for _ in range(length):
        number, digit = divmod(number, len(KEY_ALPHABET))
        chars.append(KEY_ALPHABET[digit])
    return "".join(chars)


def answer_key(relative: str, lab: Lab, length: int = KEY_LENGTH) -> str:
    """A submission's key: the same for the same relative path, whatever else is in the class."""
    return _encode(_digest(f"{lab.name}-answers\0{relative}"), length)


def keys_for(relatives: Iterable[str], lab: Lab) -> dict[str, str]:
    """Every submission's key; the rare two that collide get longer keys (8, then 10, ...)."""
    keys: dict[str, str] = {}
    pending, length = sorted(set(relatives)), KEY_LENGTH
    while pending:
        by_key: dict[str, list[str]] = {}
        for relative in pending:
            by_key.setdefault(answer_key(relative, lab, length), []).append(relative)
        pending = []
        for key, owners in by_key.items():
            if len(owners) == 1:
                keys[owners[0]] = key
            else:
                pending += owners
        length += 2
    return keys


def reading_order(answer_id: str, relatives: Iterable[str]) -> list[str]:
    """The submissions in the order one question's page shows them: shuffled, differently for each
    question, and the same for the same class (a hash of the question and the path, not a seed
    that depends on who else submitted, so a late submission does not reshuffle the others)."""
    return sorted(relatives, key=lambda r: (_digest(f"order\0{answer_id}\0{r}"), r))


def page_name(answer_id: str) -> str:
    """The file name of a question's page inside `answers/`."""
    return re.sub(r"[^\w.-]+", "_", answer_id).strip(".") + ".html"


def questions_of(specs: Sequence[AnswerSpec], graded: Sequence[Graded]) -> list[AnswerSpec]:
    """The declared questions, then any answer id the reports hold that the solution lacks."""
    known = {s.id for s in specs}
    out = list(specs)
    for g in graded:
        for a in g.results.answers:
            if a.id not in known:
                known.add(a.id)
                out.append(AnswerSpec(a.id, a.question, ""))
    return out


def answer_of(results: GradingResults, answer_id: str) -> WrittenAnswer:
    """The submission's answer to one question; a report without it counts as "not found"."""
    for a in results.answers:
        if a.id == answer_id:
            return a
    return WrittenAnswer(answer_id, "", "", "not_found")


def shared_with(results: GradingResults, answer_id: str) -> tuple[str, ...]:
    """The questions this submission answers with the very same text as `answer_id`, itself
    included, in notebook order (one answer cell found under a question cell that asks several,
    or the same words pasted under each); empty when no other question shares it."""
    mine = answer_of(results, answer_id)
    if mine.status != "answered":
        return ()
    same = tuple(
        a.id
        for a in results.answers
        if a.status == "answered" and a.text.strip() == mine.text.strip()
    )
    return same if len(same) > 1 else ()


def _shared_note(every: Sequence[str]) -> str:
    names = ", ".join(every[:-1]) + " and " + every[-1]
    return (
        '<p class="shared">Shared text: the same text is this submission\'s answer to '
        f"{escape(names)}: one answer written under a question cell that asks them together (or "
        "the same words under each). Score each question on the part that answers it.</p>"
    )


def _page(title: str, body: str) -> str:
    return (
        '<!DOCTYPE html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n'
        '<meta name="referrer" content="no-referrer">\n'
        f"<title>{escape(title)}</title>\n<style>{STYLE}</style>\n</head>\n<body>\n"
        f"{body}\n</body>\n</html>\n"
    )


def _points(spec: AnswerSpec, lab: Lab) -> str:
    points = lab.written_points(spec.id)
    worth = f"worth {points:g} point{'s' if points != 1 else ''}" if points else "not scored"
    return f"optional, {worth}" if spec.optional else worth


def counts(graded: Sequence[Graded], answer_id: str) -> dict[AnswerStatus, int]:
    out: dict[AnswerStatus, int] = {"answered": 0, "unanswered": 0, "not_found": 0}
    for g in graded:
        out[answer_of(g.results, answer_id).status] += 1
    return out


def index_page(
    specs: Sequence[AnswerSpec], graded: Sequence[Graded], anonymous: bool, lab: Lab
) -> str:
    rows = []
    for spec in questions_of(specs, graded):
        c = counts(graded, spec.id)
        rows.append(
            f'<tr><td><a href="{escape(page_name(spec.id))}">{escape(spec.id)}</a></td>'
            f"<td>{escape(_points(spec, lab))}</td><td>{c['answered']}</td>"
            f"<td>{c['unanswered']}</td><td>{c['not_found']}</td></tr>"
        )
    names = "names hidden (--anonymous)" if anonymous else "file names shown"
    body = (
        "<h1>Written answers</h1>\n"
        f"<p>{len(graded)} submissions, {names}. Each answer carries its submission's key: "
        "score it in <code>manual-scores.csv</code> on the row with that key.</p>\n"
        "<table><thead><tr><th>question</th><th>points</th><th>answered</th>"
        "<th>unanswered</th><th>not found</th></tr></thead>\n<tbody>\n"
        + "\n".join(rows)
        + "\n</tbody></table>"
    )
    return _page("Written answers", body)


def question_page(
    spec: AnswerSpec,
    graded: Sequence[Graded],
    keys: dict[str, str],
    anonymous: bool,
    lab: Lab,
    neighbours: tuple[str | None, str | None] = (None, None),
    stale: Mapping[str, Collection[str]] | None = None,
) -> str:
    by_relative = {g.relative: g for g in graded}
    links = ['<a href="index.html">all questions</a>']
    for label, other in zip(("previous", "next"), neighbours, strict=True):
        if other is not None:
            links.append(f'<a href="{escape(page_name(other))}">{label}: {escape(other)}</a>')
    nav = f"<nav>{' · '.join(links)}</nav>"
    question = spec.question or next(
        (a.question for g in graded for a in g.results.answers if a.id == spec.id and a.question),
        "",
    )
    parts = [
        nav,
        f"<h1>{escape(spec.id)} <small>({escape(_points(spec, lab))})</small></h1>",
        markdown_as_safe_html(question),
        '<section class="reference">',
        "<h2>Model answer</h2>",
        markdown_as_safe_html(spec.model_answer)
        if spec.model_answer
        else "<p><em>none given</em></p>",
        "<h2>Marking notes</h2>",
        markdown_as_safe_html(spec.notes) if spec.notes else "<p><em>none given</em></p>",
        "</section>",
        f"<h2>Answers ({len(graded)})</h2>",
    ]
    for n, relative in enumerate(reading_order(spec.id, by_relative), start=1):
        answer = answer_of(by_relative[relative].results, spec.id)
        key = keys[relative]
        head = [f"<span>#{n}</span>", f'<span class="key">{escape(key)}</span>']
        if not anonymous:
            head.append(f'<span class="file">{escape(relative)}</span>')
        if answer.status != "answered":
            head.append(f'<span class="{answer.status}">{STATUS_LABEL[answer.status]}</span>')
        if spec.id in (stale or {}).get(relative, ()):
            head.append(
                '<span class="stale">score stale: this answer changed since it was scored '
                "(re-read it, then write confirm in the stale column of manual-scores.csv)</span>"
            )
        if answer.status == "answered":
            text = markdown_as_safe_html(answer.text)
            if shared := shared_with(by_relative[relative].results, spec.id):
                text = _shared_note(shared) + "\n" + text
        elif answer.status == "unanswered":
            text = "<p><em>Left empty, or only the placeholder.</em></p>"
        else:
            text = "<p><em>No answer cell was found in this notebook.</em></p>"
        parts.append(
            f'<article id="{escape(key)}"><div class="head">{"".join(head)}</div>\n{text}</article>'
        )
    parts.append(nav)
    return _page(f"{spec.id}: written answers", "\n".join(parts))


def answer_pages(
    specs: Sequence[AnswerSpec],
    graded: Sequence[Graded],
    anonymous: bool,
    lab: Lab,
    stale: Mapping[str, Collection[str]] | None = None,
) -> dict[str, str]:
    """Every page, by its file name inside `answers/`: `index.html` and one per question.
    `stale`: relative path -> the questions whose hand score is stale, marked on their pages."""
    keys = keys_for((g.relative for g in graded), lab)
    questions = questions_of(specs, graded)
    ids = [s.id for s in questions]
    pages = {"index.html": index_page(questions, graded, anonymous, lab)}
    for i, spec in enumerate(questions):
        neighbours = (ids[i - 1] if i else None, ids[i + 1] if i + 1 < len(ids) else None)
        pages[page_name(spec.id)] = question_page(
            spec, graded, keys, anonymous, lab, neighbours, stale
        )
    return pages
