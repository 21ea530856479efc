"""The import graph of `grader/` shows its layers: the model at the bottom imports nothing else of
the grader, the kernel side imports nothing of it at all, the engine never imports a lab, and
nothing below the command line imports it. Read from the source (every import, also those inside
functions), not from what happens to be loaded."""

from __future__ import annotations

import ast
import re
from pathlib import Path

GRADER = Path(__file__).resolve().parents[1] / "grader"


def module_name(path: Path, root: Path) -> str:
    parts = path.relative_to(root.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imports_of(path: Path, root: Path) -> set[str]:
    """The grader modules `path` imports (absolute names; relative imports resolved)."""
    name = module_name(path, root)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                found.add(".".join([*base, node.module] if node.module else base))
            elif node.module:
                found.add(node.module)
    return {n for n in found if n == "grader" or n.startswith("grader.")}


def layer(name: str) -> str:
    if name.startswith("grader.model"):
        return "model"
    if name.startswith("grader.kernel_side"):
        return "kernel_side"
    if name.startswith("grader.labs"):
        return "lab"
    if name.startswith("grader.cli") or name == "grader.__main__":
        return "cli"
    return "engine"


# What each layer may import of the grader (besides itself).
ALLOWED = {
    "model": set(),
    "kernel_side": set(),
    "engine": {"model", "kernel_side"},
    "lab": {"model", "kernel_side", "engine"},
    "cli": {"model", "kernel_side", "engine"},
}


def violations(root: Path) -> list[str]:
    """Every import in the package at `root` that its layer may not make."""
    found = []
    for path in sorted(root.rglob("*.py")):
        module = module_name(path, root)
        own = layer(module)
        for name in sorted(imports_of(path, root)):
            if name != "grader" and layer(name) != own and layer(name) not in ALLOWED[own]:
                found.append(f"{module} ({own}) imports {name} ({layer(name)})")
    return found


def test_no_import_runs_back_up_a_layer():
    assert violations(GRADER) == []


def test_every_layer_has_its_folder():
    layers = {layer(module_name(p, GRADER)) for p in GRADER.rglob("*.py")}
    assert layers == set(ALLOWED)


def test_an_import_that_runs_back_up_is_caught(tmp_path):
    root = tmp_path / "grader"
    (root / "model").mkdir(parents=True)
    (root / "kernel_side").mkdir()
    (root / "model" / "results.py").write_text("from grader.pipeline import grade_notebook\n")
    (root / "pipeline.py").write_text("import grader.labs.lab3\nfrom grader.cli import grade\n")
    (root / "kernel_side" / "calls.py").write_text("from ..model import results\n")
    assert violations(root) == [
        "grader.kernel_side.calls (kernel_side) imports grader.model (model)",
        "grader.model.results (model) imports grader.pipeline (engine)",
        "grader.pipeline (engine) imports grader.cli (cli)",
        "grader.pipeline (engine) imports grader.labs.lab3 (lab)",
    ]


# What only a lab may name: its libraries and its environment. The engine reaches them through the
# lab it is given (Lab.preload, Lab.packages, the lab's probes and checks).
LAB_WORDS = re.compile(r"\b(torch|gymnasium|gym|cartpole|pygame|moviepy)\b", re.IGNORECASE)


def _docstrings(tree: ast.Module) -> set[int]:
    """The ids of the docstring nodes: what a module, class or function says of itself."""
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            body = node.body
            if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
                found.add(id(body[0].value))
    return found


def lab_names(root: Path) -> list[str]:
    """Every place outside the labs where the code (not a comment or a docstring) names a lab's
    library or environment: an import, a name, an attribute, a string."""
    found = []
    for path in sorted(root.rglob("*.py")):
        module = module_name(path, root)
        if layer(module) == "lab":
            continue
        tree = ast.parse(path.read_text(encoding="utf-8"))
        docstrings = _docstrings(tree)
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                words = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom):
                words = [node.module or ""]
            elif isinstance(node, ast.Name):
                words = [node.id]
            elif isinstance(node, ast.Attribute):
                words = [node.attr]
            elif isinstance(node, ast.Constant) and isinstance(node.value, str):
                words = [] if id(node) in docstrings else [node.value]
            else:
                continue
            for word in words:
                if match := LAB_WORDS.search(word.replace("_", " ").replace(".", " ")):
                    found.append(f"{module}:{node.lineno} names {match[0]}")
    return found


def test_no_engine_module_names_a_labs_library_or_environment():
    assert lab_names(GRADER) == []


def test_a_lab_named_in_the_engine_is_caught(tmp_path):
    root = tmp_path / "grader"
    (root / "reports").mkdir(parents=True)
    (root / "labs").mkdir()
    (root / "reports" / "html.py").write_text(
        '"""Draws CartPole\'s state."""\nimport torch\nNAMES = ("pole angle", "CartPole-v1")\n'
        "# torch, in a comment\n"
    )
    (root / "labs" / "q.py").write_text("import gymnasium\n")
    assert lab_names(root) == [
        "grader.reports.html:2 names torch",
        "grader.reports.html:3 names CartPole",
    ]
