"""The similarity check's corpus (tests/fixtures/similarity/<function>/<student>.py): independently
written correct implementations of each of Lab 3's graded functions, and the copies a student who
copies makes of one of them: every local name renamed, comments and blank lines added, the cells
in another order. Used by tests/test_similarity.py and benchmarks/similarity.py."""

from __future__ import annotations

import ast
import builtins
from pathlib import Path

CORPUS = Path(__file__).resolve().parent / "fixtures" / "similarity"
FUNCTIONS = (
    "simple_policy",
    "collect_data",
    "train_step",
    "train_model",
    "mse_loss",
    "custom_loss",
)
KEEP = set(dir(builtins)) | {"np", "torch", "F", "nn", "random", "math", "itertools", "statistics"}


def independent(function: str) -> dict[str, str]:
    """student -> the cell they wrote for `function`."""
    folder = CORPUS / function
    return {p.stem: p.read_text(encoding="utf-8") for p in sorted(folder.glob("*.py"))}


class _Renamer(ast.NodeTransformer):
    """Every name the code binds (locals, parameters, helpers) gets another spelling; the graded
    functions' own names, modules and builtins stay."""

    def __init__(self, keep: set[str], suffix: str) -> None:
        self.keep, self.suffix = keep, suffix

    def _new(self, name: str) -> str:
        return name if name in self.keep else f"my_{name}_{self.suffix}"

    def visit_Name(self, node: ast.Name) -> ast.Name:
        node.id = self._new(node.id)
        return node

    def visit_arg(self, node: ast.arg) -> ast.arg:
        node.arg = self._new(node.arg)
        return node

    def visit_FunctionDef(self, node: ast.FunctionDef) -> ast.FunctionDef:
        node.name = self._new(node.name)
        self.generic_visit(node)
        return node


def renamed(code: str, suffix: str = "x") -> str:
    """The code with every name it binds spelled otherwise (what a copier's search-and-replace
    does), the graded functions' names kept."""
    tree = ast.parse(code)
    return ast.unparse(_Renamer(KEEP | set(FUNCTIONS), suffix).visit(tree))


def commented(code: str) -> str:
    """Comments and blank lines added: one after every line that opens a block, two blank lines
    between top-level statements, a comment on top."""
    lines = ["# my own solution, written from scratch", ""]
    for line in code.splitlines():
        lines.append(line)
        if line.rstrip().endswith(":") and not line.lstrip().startswith("#"):
            indent = len(line) - len(line.lstrip()) + 4
            lines.append(" " * indent + "# here we handle this part")
            lines.append("")
    return "\n".join(lines) + "\n"


def copy_of(code: str, suffix: str = "x") -> str:
    """A disguised copy: renamed, then commented."""
    return commented(renamed(code, suffix))


def split_cells(code: str) -> list[str]:
    """The code's top-level statements as cells, in reverse order (a copier who moves the helper
    below the function)."""
    return [ast.unparse(s) for s in reversed(ast.parse(code).body)]


class _Padder(ast.NodeTransformer):
    """Statements of the student's own put between a function's statements, each different."""

    def __init__(self, rng) -> None:
        self.rng = rng

    def _pad(self, body: list[ast.stmt]) -> list[ast.stmt]:
        padded = []
        for statement in body:
            padded.append(statement)
            if self.rng.random() < 0.5 and not isinstance(statement, ast.Return):
                name = f"note_{self.rng.randrange(10**6)}"
                value = self.rng.choice(["len", "abs", "id", "hash"])
                extra = f"{name} = {value}({self.rng.randrange(1000)}) * {self.rng.random():.3f}"
                padded.append(ast.parse(extra).body[0])
        return padded

    def generic_visit(self, node: ast.AST) -> ast.AST:
        super().generic_visit(node)
        if isinstance(node, ast.FunctionDef | ast.For | ast.While | ast.If | ast.With):
            node.body = self._pad(node.body)
        return node


def variant(code: str, rng) -> str:
    """Not a copy: the same approach with statements of the student's own in between (what
    students who worked from the same idea but wrote their own code look like, at scale)."""
    tree = _Padder(rng).visit(ast.parse(code))
    return ast.unparse(ast.fix_missing_locations(tree))
