"""The import graph of `grader/` shows its layers: the model at the bottom imports nothing else of
the grader, the kernel side imports nothing of it at all, the engine never imports a lab, and
nothing below the command line imports it. Inside the engine, each package has its level
(`ENGINE_LEVELS`, the data's one way: notebook -> execution -> artefacts -> checks -> report, then
what uses a whole grading) and imports only those below it; and no two modules import each other,
directly or round a longer circle. Read from the source (every import, also those inside
functions and under `if TYPE_CHECKING:`), not from what happens to be loaded."""

from __future__ import annotations

import ast
import re
from pathlib import Path

GRADER = Path(__file__).resolve().parents[1] / "grader"


def module_name(path: Path, root: Path) -> str:
    parts = path.relative_to(root.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imported(path: Path, root: Path) -> list[tuple[str, tuple[str, ...]]]:
    """Each import of `path` as (the module it names, the names it takes from it: none for
    `import x`), relative imports resolved to absolute names."""
    name = module_name(path, root)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            found += [(alias.name, ()) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                origin = ".".join([*base, node.module] if node.module else base)
            else:
                origin = node.module or ""
            found.append((origin, tuple(alias.name for alias in node.names)))
    return found


def imports_of(path: Path, root: Path) -> set[str]:
    """The grader modules `path` imports (absolute names; relative imports resolved)."""
    found = {origin for origin, _ in imported(path, root)}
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


# The engine's packages, bottom first: each imports only the model, the kernel side, its own
# package and the levels below it (two packages of one level import neither the other).
ENGINE_LEVELS: tuple[frozenset[str], ...] = (
    frozenset({"grader", "grader.atomic"}),  # the version; writing a file in one step
    frozenset({"grader.execution", "grader.reference", "grader.reports"}),
    frozenset({"grader.answers", "grader.checks"}),
    frozenset({"grader.course", "grader.selfcheck"}),
    frozenset({"grader.authoring"}),  # the student notebook (the pipeline reads its stubs)
    frozenset({"grader.pipeline"}),  # one grading
    frozenset({"grader.batch", "grader.gradescope", "grader.mutants"}),  # many gradings
)


def engine_package(name: str) -> str:
    """The engine package a module belongs to: `grader.batch.run` -> `grader.batch`."""
    return ".".join(name.split(".")[:2])


def level(name: str) -> int | None:
    package = engine_package(name)
    return next((i for i, names in enumerate(ENGINE_LEVELS) if package in names), None)


def modules_of(root: Path) -> dict[str, Path]:
    return {module_name(path, root): path for path in sorted(root.rglob("*.py"))}


def import_graph(root: Path) -> dict[str, set[str]]:
    """Module -> the grader modules it imports, every import read (inside functions and
    `if TYPE_CHECKING:` too): `from grader.x import y` is module `grader.x.y` where there is one,
    else `grader.x`."""
    modules = modules_of(root)
    graph: dict[str, set[str]] = {}
    for name, path in modules.items():
        found: set[str] = set()
        for origin, names in imported(path, root):
            subs = {f"{origin}.{n}" for n in names}
            found |= subs & modules.keys()
            if not subs or not subs <= modules.keys():  # `import x`, or a name defined in x
                found.add(origin)
        resolved = set()
        for other in found:
            while other not in modules and "." in other:
                other = other.rpartition(".")[0]  # `import grader.x.y` of a name in grader.x
            if other in modules and other != name:
                resolved.add(other)
        graph[name] = resolved
    return graph


def circles(root: Path) -> list[list[str]]:
    """Every set of grader modules that import each other round a circle (Tarjan's strongly
    connected components of more than one module), each sorted."""
    graph = import_graph(root)
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    found = []

    def visit(module: str) -> None:
        index[module] = low[module] = len(index)
        stack.append(module)
        for other in sorted(graph[module]):
            if other not in index:
                visit(other)
                low[module] = min(low[module], low[other])
            elif other in stack:
                low[module] = min(low[module], index[other])
        if low[module] == index[module]:
            component = []
            while True:
                other = stack.pop()
                component.append(other)
                if other == module:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for module in sorted(graph):
        if module not in index:
            visit(module)
    return sorted(found)


def upward(root: Path) -> list[str]:
    """Every import between engine packages that does not go down `ENGINE_LEVELS`."""
    found = []
    for module, imported in sorted(import_graph(root).items()):
        mine = level(module)
        if layer(module) != "engine" or mine is None:
            continue
        for other in sorted(imported):
            theirs = level(other)
            if layer(other) != "engine" or engine_package(other) == engine_package(module):
                continue
            if theirs is None or theirs >= mine:
                found.append(f"{module} (level {mine}) imports {other} (level {theirs})")
    return found


# Circles left to break, each named here until it is gone (the test fails on any other, and on one
# of these once it is gone, so that the list stays true).
KNOWN_CIRCLES: list[list[str]] = []


def test_no_two_grader_modules_import_each_other():
    assert circles(GRADER) == KNOWN_CIRCLES


def test_no_engine_import_runs_up_its_levels():
    assert upward(GRADER) == []


def test_every_engine_package_has_its_level():
    engine = {engine_package(m) for m in modules_of(GRADER) if layer(m) == "engine"}
    assert {p for p in engine if level(p) is None} == set()


def test_a_circle_is_caught_however_it_is_hidden(tmp_path):
    root = tmp_path / "grader"
    (root / "answers").mkdir(parents=True)
    (root / "__init__.py").write_text("")
    (root / "answers" / "__init__.py").write_text("")
    (root / "answers" / "declared.py").write_text(
        "def solution():\n    from grader.answers.extract import own_marks\n"
    )
    (root / "answers" / "extract.py").write_text("from .declared import solution\n")
    (root / "run.py").write_text(
        "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from grader import workers\n"
    )
    (root / "workers.py").write_text("import grader.run\n")
    (root / "alone.py").write_text("from grader.answers import extract\n")
    assert circles(root) == [
        ["grader.answers.declared", "grader.answers.extract"],
        ["grader.run", "grader.workers"],
    ]


def test_an_import_up_the_levels_is_caught(tmp_path):
    root = tmp_path / "grader"
    for package in ("authoring", "batch", "execution", "reports"):
        (root / package).mkdir(parents=True)
        (root / package / "__init__.py").write_text("")
    (root / "authoring" / "lists.py").write_text("from grader.batch.gradebook import columns\n")
    (root / "batch" / "gradebook.py").write_text("from grader.execution import limits\n")
    (root / "execution" / "limits.py").write_text(
        "def default():\n    from grader.reports import render\n"
    )
    (root / "reports" / "render.py").write_text("")
    assert upward(root) == [
        "grader.authoring.lists (level 4) imports grader.batch.gradebook (level 6)",
        "grader.execution.limits (level 1) imports grader.reports.render (level 1)",
    ]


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
