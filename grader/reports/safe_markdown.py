"""A student's Markdown as inert HTML: for the TA's reading pages and the student's feedback page.

CommonMark through markdown-it-py with raw HTML off, so `<script>` or `<img onerror=...>` in an
answer is shown as text; markdown-it's own link check drops `javascript:`, `vbscript:` and `data:`
links (but images). GitHub-style tables (markdown-it's own `table` rule) are rendered as
tables, their cells escaped like any text. Math is shown as typed: `$...$` and `$$...$$` spans
are kept verbatim (escaped), never read as emphasis.
"""

from __future__ import annotations

import functools
import re
from html import escape

from markdown_it import MarkdownIt

_MD = MarkdownIt("commonmark", {"html": False, "linkify": False, "typographer": False}).enable(
    "table"
)
_MATH = re.compile(r"\$\$.+?\$\$|\$[^$\n]+?\$", re.S)
_TOKEN = "\x00math{}\x00"


@functools.lru_cache(maxsize=64)
def markdown_as_safe_html(text: str) -> str:
    """Safe HTML for `text` (a student's Markdown). Kept for the texts met again (each written
    question's prompt, on every feedback page: a batch's forkserver renders them once, `warm`)."""
    spans: list[str] = []

    def hold(match: re.Match[str]) -> str:
        spans.append(match.group(0))
        return _TOKEN.format(len(spans) - 1)

    html = _MD.render(_MATH.sub(hold, text.replace("\x00", "")))
    for index, span in enumerate(spans):
        html = html.replace(
            escape(_TOKEN.format(index), quote=False).replace("\x00", "\ufffd"),
            f'<span class="math">{escape(span)}</span>',
        )
        html = html.replace(_TOKEN.format(index), f'<span class="math">{escape(span)}</span>')
    return html
