"""Execute a notebook headlessly in a folder of the test's own, and read values back as JSON."""

from __future__ import annotations

import json
import os
from pathlib import Path

import nbformat
from nbclient import NotebookClient


def execute(
    notebook: Path,
    folder: Path,
    grading: bool,
    expression: str | None = None,
    *,
    cell_ids: list[str] | None = None,
) -> tuple[nbformat.NotebookNode, object]:
    """Run every cell of `notebook` (copied into `folder`), or only those of `cell_ids` in the
    notebook's order; raise on the first error.

    With `expression`, evaluate it in the kernel afterwards and return its value (JSON-decoded).
    """
    nb = nbformat.read(notebook, as_version=4)
    if cell_ids is not None:
        nb.cells = [cell for cell in nb.cells if cell.get("id") in cell_ids]
    env = dict(os.environ, SDL_VIDEODRIVER="dummy")
    env.pop("LAB_GRADING", None)
    if grading:
        env["LAB_GRADING"] = "1"
    client = NotebookClient(
        nb, timeout=300, kernel_name="python3", resources={"metadata": {"path": str(folder)}}
    )
    value = None
    with client.setup_kernel(env=env):
        for index, cell in enumerate(nb.cells):
            client.execute_cell(cell, index)
        if expression is not None:
            probe = nbformat.v4.new_code_cell(f"import json; print(json.dumps({expression}))")
            nb.cells.append(probe)  # nbclient writes each executed cell back into the notebook
            client.execute_cell(probe, len(nb.cells) - 1)
            value = json.loads(probe.outputs[0]["text"])
    return nb, value


def errors_of(nb: nbformat.NotebookNode) -> list[str]:
    return [
        f"cell {i}: {o['ename']}: {o['evalue']}"
        for i, cell in enumerate(nb.cells)
        for o in cell.get("outputs", [])
        if o.get("output_type") == "error"
    ]


def stderr_of(nb: nbformat.NotebookNode) -> str:
    return "".join(
        o.get("text", "")
        for cell in nb.cells
        for o in cell.get("outputs", [])
        if o.get("output_type") == "stream" and o.get("name") == "stderr"
    )
