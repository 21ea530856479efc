"""The class overview, `OUT/index.html` (grader/reports/overview.py), for a batch's or a merge's
graded submissions: each entry links to the feedback page beside its report."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import Any

from grader.atomic import write_atomically
from grader.batch.discovery import output_stem
from grader.model.lab import Lab
from grader.reports.overview import ClassEntry, overview_html

OVERVIEW = "index.html"


def write_overview(out: Path, graded: Iterable[tuple[str, dict[str, Any]]], lab: Lab) -> Path:
    """`OUT/index.html` for (relative path, report) pairs; returns its path."""
    entries = [
        ClassEntry(relative, f"{output_stem(relative)}.html", report) for relative, report in graded
    ]
    path = out / OVERVIEW
    write_atomically(path, overview_html(entries, lab))
    return path
