"""The similarity check's page, `similarity.html`: one row a pair of students, ranked by the
evidence summed over the functions they share, then each pair's functions side by side as the
students wrote them (comments and layout kept), the shared parts marked; the pairs whose common
code is the solution's are listed apart. One self-contained page with no script: everything from
a submission is escaped. With `anonymous` it names no student and no file, only keys."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from html import escape
from typing import Literal
from urllib.parse import quote

STYLE = """
body { font-family: system-ui, sans-serif; max-width: 90rem; margin: 2rem auto; padding: 0 1rem;
       color: #1b1b1b; line-height: 1.45; }
table { border-collapse: collapse; margin: 1rem 0; }
th, td { border: 1px solid #ccc; padding: .3rem .7rem; text-align: left; vertical-align: top; }
.notice { border: 2px solid #1f77b4; padding: .5rem .8rem; background: #f3f8fc; }
.pair { margin: 2rem 0; border-top: 2px solid #bbb; }
.function { margin: 1rem 0 1.5rem; }
.sides { display: grid; grid-template-columns: 1fr 1fr; gap: 1rem; }
pre { white-space: pre-wrap; background: #f5f5f5; padding: .5rem .7rem; margin: .3rem 0;
      font-size: .85rem; overflow-wrap: anywhere; tab-size: 4; }
mark { background: #ffe08a; }
mark.solution { background: #d9e7f5; }
.key { font-family: ui-monospace, monospace; background: #fff3c4; padding: 0 .3rem; }
.file { color: #555; font-family: ui-monospace, monospace; font-size: .85rem; }
.note { color: #555; font-size: .9rem; }
"""

Kind = Literal["shared code", "matches the solution"]


@dataclass(frozen=True)
class Side:
    """One submission of a pair, as the page and the CSV name it."""

    relative: str  # its file (as the gradebook names it)
    stem: str  # its outputs' stem: `<stem>.html` is the feedback page
    key: str  # its key (as the answer pages and manual-scores.csv show it)
    name: str = ""  # its students' names, from the report, when the batch knew them

    def label(self, anonymous: bool) -> str:
        return self.key if anonymous else self.name or self.relative


@dataclass(frozen=True)
class SharedFunction:
    """One function a pair has alike: what counts as evidence, and both sides' own code."""

    function: str
    similarity: float  # the share of the smaller side's counted code found in the other
    evidence: float  # the shared fingerprints, each weighted by how rare it is in the class
    shared: int  # the fingerprints both have (of those that count)
    a_code: str  # what each student wrote (the function and the helpers it uses)
    b_code: str
    a_marks: tuple[tuple[int, int], ...] = ()  # the shared parts of a_code: (start, end)
    b_marks: tuple[tuple[int, int], ...] = ()
    both_match_solution: bool = False  # each side's code of it is mostly the solution's


@dataclass(frozen=True)
class SimilarPair:
    """Two submissions and the functions they share, `evidence` summed over them."""

    a: Side
    b: Side
    kind: Kind
    evidence: float
    functions: tuple[SharedFunction, ...]
    also_solution: tuple[str, ...] = ()  # (shared code) functions both take from the solution
    compared: bool = False  # the shared parts were marked (the pairs the page shows)

    @property
    def similarity(self) -> float:
        return max((f.similarity for f in self.functions), default=0.0)

    @property
    def function_names(self) -> tuple[str, ...]:
        return tuple(f.function for f in self.functions)


@dataclass(frozen=True)
class PageSettings:
    """What the page says about how the pairs were chosen."""

    threshold: float
    min_shared: float
    common_share: float
    anonymous: bool = False
    shown: int | None = None
    functions: Sequence[str] = ()
    matching_solution: dict[str, int] = field(default_factory=dict)  # function -> submissions


def _text(value: object) -> str:
    return escape(str(value), quote=True)


def marked(code: str, marks: Sequence[tuple[int, int]], css: str = "") -> str:
    """The code, escaped, its shared parts in <mark>."""
    parts, at = [], 0
    opening = f'<mark class="{css}">' if css else "<mark>"
    for start, end in sorted(marks):
        start, end = max(start, at), min(end, len(code))
        if start >= end:
            continue
        parts.append(_text(code[at:start]))
        parts.append(f"{opening}{_text(code[start:end])}</mark>")
        at = end
    parts.append(_text(code[at:]))
    return "".join(parts)


def _who(side: Side, anonymous: bool, link: bool = True) -> str:
    """A side's name (a link to its feedback page) and file; its key alone when anonymous."""
    if anonymous:
        return f'<span class="key">{_text(side.key)}</span>'
    label = _text(side.label(False))
    if link:
        label = f'<a href="{_text(quote(side.stem + ".html"))}">{label}</a>'
    if side.name:
        label += f' <span class="file">{_text(side.relative)}</span>'
    return label


def _function(p: SimilarPair, f: SharedFunction, anonymous: bool) -> str:
    solution = p.kind == "matches the solution"
    what = "of the solution's code" if solution else "counted code"
    css = "solution" if solution else ""
    return (
        f'<div class="function"><h4><code>{_text(f.function)}</code></h4>'
        f'<p class="note">{f.similarity:.0%} of the smaller side\'s {what} found in the other; '
        f"evidence {f.evidence:.0f} ({f.shared} fingerprints shared, weighted by rarity)"
        + (". Both sides' code of it is mostly the solution's." if f.both_match_solution else ".")
        + "</p>"
        '<div class="sides">'
        f"<div><strong>{_who(p.a, anonymous, False)}</strong>"
        f"<pre>{marked(f.a_code, f.a_marks, css)}</pre></div>"
        f"<div><strong>{_who(p.b, anonymous, False)}</strong>"
        f"<pre>{marked(f.b_code, f.b_marks, css)}</pre></div>"
        "</div></div>"
    )


def _pair(rank: int, p: SimilarPair, anonymous: bool) -> str:
    also = (
        f'<p class="note">Both also take {", ".join(_text(n) for n in p.also_solution)} from '
        "the solution (not counted).</p>"
        if p.also_solution
        else ""
    )
    return (
        f'<section class="pair" id="pair-{rank}"><h3>{rank}. {_who(p.a, anonymous)} and '
        f"{_who(p.b, anonymous)}</h3>"
        f"<p>{len(p.functions)} function{'s' if len(p.functions) != 1 else ''} alike: "
        + ", ".join(f"<code>{_text(n)}</code>" for n in p.function_names)
        + f"; evidence {p.evidence:.0f} in all.</p>{also}"
        + "".join(_function(p, f, anonymous) for f in p.functions)
        + "</section>"
    )


def _table(pairs: Sequence[tuple[int, SimilarPair]], anonymous: bool) -> str:
    rows = "".join(
        f'<tr><td><a href="#pair-{rank}">{rank}</a></td><td>{_who(p.a, anonymous)}</td>'
        f"<td>{_who(p.b, anonymous)}</td><td>{len(p.functions)}: "
        + ", ".join(f"<code>{_text(n)}</code>" for n in p.function_names)
        + f"</td><td>{p.evidence:.0f}</td><td>{p.similarity:.0%}</td></tr>"
        for rank, p in pairs
    )
    return (
        "<table><tr><th>rank</th><th>student</th><th>student</th><th>functions alike</th>"
        f"<th>evidence</th><th>most alike</th></tr>{rows}</table>"
    )


def _section(
    title: str, intro: str, ranked: Sequence[tuple[int, SimilarPair]], anonymous: bool, none: str
) -> str:
    if not ranked:
        return f"<h2>{title}</h2><p>{none}</p>"
    shown = [(rank, p) for rank, p in ranked if p.compared]
    more = len(ranked) - len(shown)
    note = (
        f'<p class="note">{more} more pairs, with less evidence, are in the table and '
        "similarity.csv only.</p>"
        if more
        else ""
    )
    return f"<h2>{title}</h2><p>{intro}</p>{_table(ranked, anonymous)}{note}" + "".join(
        _pair(rank, p, anonymous) for rank, p in shown
    )


def similarity_html(
    pairs: Sequence[SimilarPair],
    compared: int,
    settings: PageSettings,
    without_code: Sequence[str] = (),
) -> str:
    """The whole page: the pairs that share code of their own, then those whose common code is
    the solution's; `pairs` ranked as the CSV lists them."""
    anonymous = settings.anonymous
    ranked = list(enumerate(pairs, start=1))
    own = [(r, p) for r, p in ranked if p.kind == "shared code"]
    solution = [(r, p) for r, p in ranked if p.kind == "matches the solution"]
    counts = {f: 0 for f in settings.functions}
    for _, p in own:
        for name in p.function_names:
            counts[name] = counts.get(name, 0) + 1
    rows = "".join(
        f"<tr><td><code>{_text(f)}</code></td><td>{n}</td>"
        f"<td>{settings.matching_solution.get(f, 0)}</td></tr>"
        for f, n in counts.items()
    )
    missing = (
        f'<p class="note">Not compared: {len(without_code)} submissions graded before their code '
        "was recorded"
        + (
            ""
            if anonymous
            else f" ({_text(', '.join(without_code[:20]))}{', ...' if len(without_code) > 20 else ''})"
        )
        + ".</p>"
        if without_code
        else ""
    )
    names = "keys only (--anonymous)" if anonymous else "students' names where the batch knew them"
    body = (
        "<h1>Similarity of the graded functions, by pair of students</h1>"
        '<p class="notice"><strong>Similarity is a reason to look, not a verdict.</strong> '
        "A pair listed here shares more code of its own than independent work usually does. "
        "Read both sides, and ask before concluding anything.</p>"
        f"<p>{compared} submissions compared, function by function, on the code each student "
        "wrote (names, comments and layout ignored; statements that do nothing left out). Not "
        "counted as evidence between two students: the starter code (the student notebook), "
        "the solution notebook's code, and code that more than "
        f"{settings.common_share:.0%} of the class wrote. A function counts for a pair when at "
        f"least {settings.threshold:.0%} of the smaller side's counted code is found in the "
        "other; its evidence is the code they share, each fingerprint weighted down by how "
        "many in the class have it, and a pair is listed when its evidence summed over its "
        f"functions reaches {settings.min_shared:g}. Pairs are named by {names}.</p>"
        f"{missing}<table><tr><th>function</th><th>pairs sharing code of their own</th>"
        f"<th>submissions whose code is mostly the solution's</th></tr>{rows}</table>"
        + _section(
            "Pairs sharing code of their own, most evidence first",
            "One row a pair: the functions they have alike and the evidence summed over them.",
            own,
            anonymous,
            "No pair of submissions shares enough code of its own.",
        )
        + _section(
            "Pairs that both match the solution",
            "Their common code is the solution notebook's, in several functions: not a copy "
            "between them, but a solution that may have been passed round.",
            solution,
            anonymous,
            "No pair has the solution's code in common.",
        )
    )
    return (
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
        '<meta http-equiv="Content-Security-Policy" content="default-src \'none\'; '
        "style-src 'unsafe-inline'\">"
        f"<title>Similarity</title><style>{STYLE}</style></head><body>{body}</body></html>\n"
    )
