"""Reading a submission: anything that is not a runnable notebook becomes `InvalidNotebook`."""

from __future__ import annotations

import json
from pathlib import Path

import nbformat


class InvalidNotebook(ValueError):
    """The file is not a notebook the grader can run; the message says why, in one line."""


def read_submission(path: Path) -> nbformat.NotebookNode:
    if path.suffix != ".ipynb":
        raise InvalidNotebook(f"{path.name} is not a notebook (.ipynb): submit the notebook itself")
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as error:
        raise InvalidNotebook(f"cannot read {path.name}: {error}") from None
    if not text.strip():
        raise InvalidNotebook(f"{path.name} is empty")
    try:
        raw = json.loads(text)
    except json.JSONDecodeError as error:
        raise InvalidNotebook(f"{path.name} is not valid notebook JSON ({error})") from None
    if not isinstance(raw, dict) or "cells" not in raw:
        raise InvalidNotebook(f"{path.name} is JSON but not a notebook (no cells)")
    if raw.get("nbformat") != 4:
        raise InvalidNotebook(
            f"{path.name} is nbformat {raw.get('nbformat')}: save it with Jupyter 4 or later"
        )
    try:  # (what nbformat.reads does, from the JSON read above, validated once)
        nb = nbformat.versions[4].to_notebook_json(raw, minor=raw.get("nbformat_minor") or 0)
        nb = nbformat.convert(nb, 4)
        nbformat.validate(nb)
    except Exception as error:  # nbformat raises several kinds; all mean the same to a student
        message = str(error).splitlines()[0][:200]
        raise InvalidNotebook(f"{path.name} is not a valid notebook: {message}") from None
    if not any(cell.cell_type == "code" and cell.source.strip() for cell in nb.cells):
        raise InvalidNotebook(f"{path.name} has no code cells")
    return nb
