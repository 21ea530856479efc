"""The lists of a lab's questions that its docs show, generated from the lab: never kept by hand.

Two places carry them:

- the docs of a lab's repository (`Lab.docs`), in regions between `<!-- lab:NAME -->` and
  `<!-- /lab:NAME -->`: `python -m grader build` rewrites each region's text from the lab, and
  `build --check` fails while one is stale;
- the student kit's README (`Lab.kit_readme`), a template whose `{{lab:NAME}}` marks the kit
  builder fills in.

NAME is one of `GENERATORS`: the questions the self-check cells check, the rubric's points, the
gradebook's columns (with two example rows, as `batch` and the merge of scores write them).
"""

from __future__ import annotations

import csv
import io
import re
from collections.abc import Callable
from pathlib import Path

from grader.answers import manual
from grader.course.columns import NOT_SCORED, gradebook_columns
from grader.model.lab import Lab

REGION = re.compile(r"(<!-- lab:(?P<name>[\w-]+) -->)(?P<body>.*?)(<!-- /lab:(?P=name) -->)", re.S)
MARK = re.compile(r"\{\{lab:(?P<name>[\w-]+)\}\}")


def _and(items: list[str]) -> str:
    return items[0] if len(items) == 1 else ", ".join(items[:-1]) + f" and {items[-1]}"


def checks(lab: Lab) -> str:
    """`check("Q2")` (and Q4, Q5, Q6)"""
    first, *rest = lab.question_ids
    return f'`check("{first}")`' + (f" (and {', '.join(rest)})" if rest else "")


def questions(lab: Lab) -> str:
    """Q2, Q4, Q5 and Q6"""
    return _and(list(lab.question_ids))


def rubric(lab: Lab) -> str:
    """10 in all: Q2 2, Q4 2, Q5 4, Q6 2"""
    points = ", ".join(f"{q.id} {q.max_score:g}" for q in lab.questions)
    return f"{lab.max_score:g} in all: {points}"


def _example(lab: Lab, rows: list[dict[str, str]], indent: str = "") -> str:
    columns = gradebook_columns(lab)
    sink = io.StringIO()  # quoted as the real file is (a comment may hold commas)
    csv.writer(sink, lineterminator="\n").writerows(
        [columns, *([row.get(c, "") for c in columns] for row in rows)]
    )
    lines = sink.getvalue().splitlines()
    body = "\n".join(indent + line for line in lines)
    return f"\n{indent}```\n{body}\n{indent}```\n{indent}"


def _row(
    lab: Lab, name: str, scores: dict[str, float], written: dict[str, float], **rest: str
) -> dict[str, str]:
    row = {"file": name, **{q: f"{v:g}" for q, v in scores.items()}, **rest}
    row["total"], row["max"] = f"{sum(scores.values()):g}", f"{lab.max_score:g}"
    row |= {q: f"{v:g}" for q, v in written.items()}
    row["written"] = f"{sum(written.values()):g}" if written else ""
    row["written_max"] = f"{sum(manual.points_of(lab).values()):g}"
    return row


def gradebook(lab: Lab) -> str:
    """gradebook.csv as a batch writes it: a header and two rows, no written score yet."""
    full = {q.id: q.max_score for q in lab.questions}
    partial = {q.id: (q.max_score / 2 if i == 0 else 0.0) for i, q in enumerate(lab.questions)}
    usage = {"peak_memory_mib": "72", "peak_processes": "15", "cpu_seconds": "1.4"}
    rows = [
        _row(lab, f"alice/{lab.notebook_name}", full, {}, status="ok", **usage),
        _row(lab, f"bob/{lab.notebook_name}", partial, {}, status="cell_errors", **usage),
    ]
    for row in rows if manual.scored_ids(lab) else ():
        row["comment"] = NOT_SCORED
    return _example(lab, rows)


def merged_gradebook(lab: Lab) -> str:
    """gradebook.csv after the TA's written scores were merged in (indented in a list item)."""
    full = {q.id: q.max_score for q in lab.questions}
    scored = manual.scored_ids(lab)
    usage = {"peak_memory_mib": "72", "peak_processes": "15", "cpu_seconds": "1.4"}
    first = {scored[0]: manual.points_of(lab)[scored[0]]} if scored else {}
    rows = [
        _row(
            lab,
            f"alice/{lab.notebook_name}",
            full,
            first,
            status="ok",
            comment=f"{NOT_SCORED}: {', '.join(scored[1:])}" if len(scored) > 1 else "",
            **usage,
        ),
        _row(
            lab,
            f"bob/{lab.notebook_name}",
            full,
            {},
            status="ok",
            comment=NOT_SCORED if scored else "",
            **usage,
        ),
    ]
    return _example(lab, rows, indent="   ")


GENERATORS: dict[str, Callable[[Lab], str]] = {
    "checks": checks,
    "questions": questions,
    "rubric": rubric,
    "gradebook": gradebook,
    "merged-gradebook": merged_gradebook,
}


def refreshed(text: str, lab: Lab) -> str:
    """`text` with every region's body generated afresh from `lab`."""

    def body(match: re.Match[str]) -> str:
        generate = GENERATORS.get(match["name"])
        if generate is None:
            raise ValueError(f"no list named {match['name']!r} (one of {', '.join(GENERATORS)})")
        return f"{match[1]}{generate(lab)}{match[4]}"

    return REGION.sub(body, text)


def filled(template: str, lab: Lab) -> str:
    """A template (the kit's README) with its `{{lab:NAME}}` marks filled in from `lab`."""
    return MARK.sub(lambda m: GENERATORS[m["name"]](lab), template)


def stale_docs(lab: Lab) -> list[Path]:
    """The lab's docs whose generated regions are not what the lab gives now."""
    docs = [lab.path(doc) for doc in lab.docs if lab.path(doc).is_file()]  # (a kit has none)
    return [
        d for d in docs if d.read_text(encoding="utf-8") != refreshed(d.read_text("utf-8"), lab)
    ]


def refresh_docs(lab: Lab) -> list[Path]:
    """Rewrite the lab's stale docs; those written."""
    written = []
    for doc in stale_docs(lab):
        doc.write_text(refreshed(doc.read_text(encoding="utf-8"), lab), encoding="utf-8")
        written.append(doc)
    return written
