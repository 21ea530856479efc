"""Every name the student notebook's hints and provided cells use is there for the student: a
hint's formula, typed into the notebook as written, runs in the namespace its import cells make
(a student who wrote the stable log-cosh of Question 6's hint got `NameError: name 'math' is not
defined`)."""

from __future__ import annotations

import ast
import builtins
import re
import subprocess
import sys

import nbformat
import pytest
import torch
from lab3 import DEFAULT_STUDENT

# The first code cells: the setup (the Colab install) and the imports, with the notebook's helpers.
IMPORT_CELLS = ("5b769de0", "052a8aac")
# The student's own variables a hint may name (in the function the student writes): with a value
# where a formula can be computed from it.
ERROR = torch.tensor([-300.0, -3.0, -1e-3, 0.0, 0.5, 2.0, 100.0])  # float32, as the models
SAMPLES = {
    "e": ERROR,
    "pred": torch.zeros(3, 4),
    "target": torch.ones(3, 4),
}
STUDENT_VARIABLES = {
    *SAMPLES,
    "state",
    "action",
    "p_random",
    "env",
    "loss",
    "optimiser",
    "model",
    "inputs",
    "targets",
    "predictions",
    "x",
    "n_in",
    "n_out",
    "theta",
    "reset",  # env's methods, named bare: `reset(seed=None)`, `step(action)`
    "step",
    "num_episodes",  # a signature: `collect_data(env, num_episodes, p_random)`
    "concat",  # notation, not code: the model's input is `concat(state, action)`
}
SPAN = re.compile(r"(?<!`)`([^`]+)`(?!`)")  # a span may run over a line break


def student_notebook() -> nbformat.NotebookNode:
    return nbformat.read(DEFAULT_STUDENT, as_version=4)


def hint_expressions(nb: nbformat.NotebookNode) -> list[tuple[str, ast.Expression]]:
    """The inline code of the notebook's Markdown that is a Python expression using a name of
    the notebook's (a call or an attribute: `torch.randperm`, `F.l1_loss(pred, target)`)."""
    found = []
    for cell in nb.cells:
        if cell.cell_type != "markdown":
            continue
        for span in SPAN.findall(cell.source):
            text = " ".join(span.split())
            try:
                tree = ast.parse(text, mode="eval")
            except SyntaxError:
                continue
            if any(isinstance(node, (ast.Call, ast.Attribute)) for node in ast.walk(tree)):
                found.append((text, tree))
    return found


def top_level_names(nb: nbformat.NotebookNode) -> set[str]:
    """What the notebook's code cells bind at their top level (imports, defs, assignments)."""
    names: set[str] = set()
    for cell in nb.cells:
        if cell.cell_type != "code":
            continue
        for node in ast.parse(cell.source).body:
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                names |= {(a.asname or a.name).split(".")[0] for a in node.names}
            elif isinstance(node, (ast.FunctionDef, ast.ClassDef)):
                names.add(node.name)
            else:
                for sub in ast.walk(node):
                    if isinstance(sub, ast.Name) and isinstance(sub.ctx, ast.Store):
                        names.add(sub.id)
    return names


def names_in(tree: ast.AST) -> set[str]:
    return {n.id for n in ast.walk(tree) if isinstance(n, ast.Name) and isinstance(n.ctx, ast.Load)}


@pytest.fixture(scope="module")
def imported() -> dict:
    """The namespace the notebook's setup and import cells make, as a student's kernel has it."""
    nb = student_notebook()
    namespace: dict = {"__name__": "__main__"}
    cells = {c.get("id"): c for c in nb.cells}
    for cell_id in IMPORT_CELLS:
        exec(compile(cells[cell_id].source, f"cell {cell_id}", "exec"), namespace)
    torch.set_num_threads(torch.get_num_threads())  # (the cell sets 1 thread; harmless here)
    return namespace


def test_the_hints_are_found():
    spans = [text for text, _ in hint_expressions(student_notebook())]
    assert "torch.log(torch.cosh(e))" in spans
    assert any("math.log(2)" in text for text in spans), spans


def test_every_name_a_hint_uses_is_the_notebooks_or_the_students(imported):
    nb = student_notebook()
    known = top_level_names(nb) | set(dir(builtins)) | STUDENT_VARIABLES
    unknown = {
        text: sorted(names_in(tree) - known)
        for text, tree in hint_expressions(nb)
        if names_in(tree) - known
    }
    assert not unknown, f"hints use names the notebook never defines: {unknown}"
    # ... and the modules among them are imported by the import cells, before any code of yours
    modules = {
        base.value.id
        for _, tree in hint_expressions(nb)
        for base in ast.walk(tree)
        if isinstance(base, ast.Attribute) and isinstance(base.value, ast.Name)
    } - STUDENT_VARIABLES
    assert modules and all(m in imported for m in modules), modules - imported.keys()


def test_each_hint_formula_runs_in_the_notebooks_namespace(imported):
    ran = []
    for text, tree in hint_expressions(student_notebook()):
        if names_in(tree) <= set(imported) | set(SAMPLES) | set(dir(builtins)):
            value = eval(compile(tree, text, "eval"), {**imported, **SAMPLES})
            ran.append((text, value))
    texts = [text for text, _ in ran]
    assert "torch.log(torch.cosh(e))" in texts and "F.l1_loss(pred, target)" in texts, texts


def test_the_stable_log_cosh_is_what_the_hint_says(imported):
    # Question 6's hint: in float32 log(cosh(e)) overflows beyond about 89; its rewriting does not.
    (stable,) = [tree for text, tree in hint_expressions(student_notebook()) if "log1p" in text]
    value = eval(compile(stable, "hint", "eval"), {**imported, "e": ERROR})
    naive = torch.log(torch.cosh(ERROR))
    assert torch.isfinite(value).all()
    assert not torch.isfinite(naive[ERROR.abs() > 89]).any()
    small = ERROR.abs() < 89
    assert torch.allclose(value[small], naive[small], atol=1e-5)
    assert value[ERROR == 0].item() == 0.0


def test_no_code_cell_of_the_student_notebook_uses_an_undefined_name():
    # The provided cells as the student gets them (stubs in place of the solutions): pyflakes'
    # undefined-name checks, over the notebook as one module, as Jupyter runs it top to bottom.
    done = subprocess.run(
        [sys.executable, "-m", "ruff", "check", "--isolated", "--no-cache"]
        + ["--select", "F821,F822,F823", str(DEFAULT_STUDENT)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 0, done.stdout + done.stderr
