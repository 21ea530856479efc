"""The similarity check's page, `similarity.html`: the flagged pairs ranked, each with the two
functions side by side and their shared parts marked, and a link to each submission's feedback
page. One self-contained page with no script: everything from a submission is escaped."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from html import escape
from urllib.parse import quote

STYLE = """
body { font-family: system-ui, sans-serif; max-width: 80rem; margin: 2rem auto; padding: 0 1rem;
       color: #1b1b1b; line-height: 1.45; }
table { border-collapse: collapse; margin: 1rem 0; }
th, td { border: 1px solid #ccc; padding: .3rem .7rem; text-align: left; vertical-align: top; }
.notice { border: 2px solid #1f77b4; padding: .5rem .8rem; background: #f3f8fc; }
.pair { margin: 2rem 0; border-top: 1px solid #bbb; }
.sides { display: grid; grid-template-columns: 1fr 1fr; gap: 1rem; }
pre { white-space: pre-wrap; background: #f5f5f5; padding: .5rem .7rem; margin: .3rem 0;
      font-size: .85rem; overflow-wrap: anywhere; }
mark { background: #ffe08a; }
.note { color: #555; font-size: .9rem; }
"""


@dataclass(frozen=True)
class SimilarPair:
    """Two submissions whose code of one graded function is flagged as alike."""

    function: str
    a: str  # the submissions' files (as the gradebook names them)
    b: str
    a_stem: str  # their outputs' stem: `<stem>.html` is the feedback page
    b_stem: str
    similarity: float  # the share of the smaller side's fingerprints found in the other
    a_share: float  # of a's fingerprints, the share b has too
    b_share: float
    shared: int  # the fingerprints both have
    weighted_shared: float  # the shared fingerprints, each weighted by its rarity in the class
    a_code: str
    b_code: str
    shared_chars: int | None = None  # normalised code in the shared parts (when compared)
    a_marks: tuple[tuple[int, int], ...] = ()  # the shared parts of a_code: (start, end)
    b_marks: tuple[tuple[int, int], ...] = ()


def _text(value: object) -> str:
    return escape(str(value), quote=True)


def marked(code: str, marks: Sequence[tuple[int, int]]) -> str:
    """The code, escaped, its shared parts in <mark>."""
    parts, at = [], 0
    for start, end in sorted(marks):
        start, end = max(start, at), min(end, len(code))
        if start >= end:
            continue
        parts.append(_text(code[at:start]))
        parts.append(f"<mark>{_text(code[start:end])}</mark>")
        at = end
    parts.append(_text(code[at:]))
    return "".join(parts)


def _link(stem: str, label: str) -> str:
    return f'<a href="{_text(quote(stem + ".html"))}">{_text(label)}</a>'


def _pair(rank: int, p: SimilarPair) -> str:
    return (
        f'<section class="pair" id="pair-{rank}"><h3>{rank}. <code>{_text(p.function)}</code>: '
        f"{_link(p.a_stem, p.a)} and {_link(p.b_stem, p.b)}</h3>"
        f"<p>{p.similarity:.0%} of the smaller function found in the other "
        f"({p.a_share:.0%} of the first's, {p.b_share:.0%} of the second's); rare shared code "
        f"{p.weighted_shared:.0f} ({p.shared} fingerprints shared, weighted by rarity)"
        + (f", {p.shared_chars} characters of normalised code" if p.shared_chars else "")
        + ".</p>"
        '<div class="sides">'
        f"<div><strong>{_text(p.a)}</strong><pre>{marked(p.a_code, p.a_marks)}</pre></div>"
        f"<div><strong>{_text(p.b)}</strong><pre>{marked(p.b_code, p.b_marks)}</pre></div>"
        "</div></section>"
    )


def similarity_html(
    pairs: Sequence[SimilarPair],
    functions: Sequence[str],
    compared: int,
    threshold: float,
    min_shared: float,
    without_code: Sequence[str] = (),
    shown: int | None = None,
) -> str:
    """The whole page: the first `shown` pairs (all without it) side by side."""
    listed = list(pairs if shown is None else pairs[:shown])
    counts = dict.fromkeys(functions, 0)
    for p in pairs:
        counts[p.function] = counts.get(p.function, 0) + 1
    rows = "".join(
        f"<tr><td><code>{_text(f)}</code></td><td>{n}</td></tr>" for f, n in counts.items()
    )
    table = (
        "<table><tr><th>rank</th><th>function</th><th>submissions</th><th>similarity</th>"
        "<th>rare shared code</th></tr>"
        + "".join(
            f'<tr><td><a href="#pair-{i}">{i}</a></td><td><code>{_text(p.function)}</code></td>'
            f"<td>{_link(p.a_stem, p.a)}<br>{_link(p.b_stem, p.b)}</td>"
            f"<td>{p.similarity:.0%}</td><td>{p.weighted_shared:.0f}</td></tr>"
            for i, p in enumerate(listed, start=1)
        )
        + "</table>"
    )
    more = (
        f'<p class="note">{len(pairs) - len(listed)} more flagged pairs, with less shared code, '
        "are listed in similarity.csv only.</p>"
        if len(pairs) > len(listed)
        else ""
    )
    missing = (
        f'<p class="note">Not compared: {len(without_code)} submissions graded before their code '
        f"was recorded ({_text(', '.join(without_code[:20]))}"
        f"{', ...' if len(without_code) > 20 else ''}).</p>"
        if without_code
        else ""
    )
    body = (
        "<h1>Similarity of the graded functions</h1>"
        '<p class="notice"><strong>Similarity is a reason to look, not a verdict.</strong> '
        "Two submissions listed here share more of a function's code than independent work "
        "usually does. Short functions, common idioms, code from the lecture or a shared "
        "source explain many pairs: read both sides, and ask before concluding anything.</p>"
        f"<p>{compared} submissions compared, function by function, on their code with the "
        "starter code (the student notebook's stubs and provided cells) left out, names, "
        "comments and blank lines ignored. A pair is listed when at least "
        f"{threshold:.0%} of the smaller function is found in the other and their rare shared "
        f"code reaches {min_shared:g} (each shared fingerprint weighted down by how many in the "
        "class have it).</p>"
        f"{missing}<h2>Pairs by function</h2><table><tr><th>function</th><th>pairs listed</th></tr>"
        f"{rows}</table>"
        + (
            f"<h2>Pairs, most rare shared code first</h2>{table}{more}"
            + "".join(_pair(i, p) for i, p in enumerate(listed, start=1))
            if pairs
            else "<p>No pair of submissions reaches the threshold.</p>"
        )
    )
    return (
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
        '<meta http-equiv="Content-Security-Policy" content="default-src \'none\'; '
        "style-src 'unsafe-inline'\">"
        f"<title>Similarity</title><style>{STYLE}</style></head><body>{body}</body></html>\n"
    )
