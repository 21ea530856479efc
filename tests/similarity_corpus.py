"""The similarity check's corpus (tests/fixtures/similarity/<function>/<student>.py): independently
written correct implementations of each of Lab 3's graded functions by twelve students, the
copies a student who copies makes of one of them (every local name renamed, comments and blank
lines added, the cells in another order, reformatted, padded with statements that do nothing),
and a class made of them: the twelve students' notebooks and disguised copies of some of them,
two functions transplanted into another's notebook among them (`disguised_class`). Used by
tests/test_similarity.py and benchmarks/similarity.py."""

from __future__ import annotations

import ast
import builtins
import random
import subprocess
import sys
from dataclasses import dataclass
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


_REFORMATTED: dict[str, str] = {}


def reformat_all(codes) -> None:
    """Reformat every code in one run of the formatter (what `reformatted` returns after)."""
    import tempfile

    todo = list(dict.fromkeys(c for c in codes if c not in _REFORMATTED))
    if not todo:
        return
    with tempfile.TemporaryDirectory() as folder:
        paths = [Path(folder) / f"c{n}.py" for n in range(len(todo))]
        for path, code in zip(paths, todo, strict=True):
            path.write_text(ast.unparse(ast.parse(code)), encoding="utf-8")
        subprocess.run(
            [sys.executable, "-m", "ruff", "format", "--line-length", "36", "--no-cache"]
            + ["--config", "format.quote-style='single'", "--quiet", folder],
            check=True,
        )
        for path, code in zip(paths, todo, strict=True):
            _REFORMATTED[code] = path.read_text(encoding="utf-8")


def reformatted(code: str) -> str:
    """The code through a formatter with other settings (ruff: short lines, single quotes): a
    copier who let their editor reformat it."""
    reformat_all([code])
    return _REFORMATTED[code]


def _dead_statement(rng) -> str:
    """A statement that does nothing, each different."""
    name = f"{rng.choice(['tmp', 'unused', 'debug', 'x'])}_{rng.randrange(10**6)}"
    return rng.choice(
        [
            f"{name} = {rng.choice(['len', 'abs', 'id', 'hash'])}({rng.randrange(1000)}) * "
            f"{rng.random():.3f}",
            f"{name} = {rng.randrange(1000)}",
            f"{name} = [{rng.randrange(10)}, {rng.randrange(10)}]",
            "pass",
        ]
    )


def _live_statement(rng) -> str:
    """A statement of the student's own that does something (it shows, or checks)."""
    return rng.choice(
        [
            f'print("step", {rng.randrange(10**6)})',
            f"assert {rng.randrange(10**6)} >= 0",
            f'print("note {rng.randrange(10**6)}", {rng.random():.3f})',
        ]
    )


class _Padder(ast.NodeTransformer):
    """Statements put between a function's statements: `make(rng)` each, with probability
    `rate` after each statement."""

    def __init__(self, rng, make=None, rate: float = 0.5) -> None:
        self.rng, self.make, self.rate = rng, make or _live_statement, rate

    def _pad(self, body: list[ast.stmt]) -> list[ast.stmt]:
        padded = []
        for statement in body:
            padded.append(statement)
            if self.rng.random() < self.rate and not isinstance(statement, ast.Return):
                padded.append(ast.parse(self.make(self.rng)).body[0])
        return padded

    def generic_visit(self, node: ast.AST) -> ast.AST:
        super().generic_visit(node)
        if isinstance(node, ast.FunctionDef | ast.For | ast.While | ast.If | ast.With):
            node.body = self._pad(node.body)
        return node


def variant(code: str, rng) -> str:
    """Not a copy: the same approach with statements of the student's own in between, that do
    something (what students who worked from the same idea but wrote their own code look like,
    at scale)."""
    tree = _Padder(rng).visit(ast.parse(code))
    return ast.unparse(ast.fix_missing_locations(tree))


def padded(code: str, seed: int = 0) -> str:
    """A disguised copy: a statement that does nothing after every statement."""
    tree = _Padder(random.Random(seed), _dead_statement, rate=1.0).visit(ast.parse(code))
    return ast.unparse(ast.fix_missing_locations(tree))


# ---- a class of twelve, with disguised copies -------------------------------------------------

STUDENTS = ("alice", "bilal", "chen", "dana", "emeka", "farah")
STUDENTS += ("goran", "hana", "ivan", "jun", "kofi", "lena")
TRANSPLANTED = ("collect_data", "train_model")  # the two functions a transplant copies


def notebook_of(student: str) -> dict[str, str]:
    """A student's own code of every graded function (as the cells they wrote)."""
    return {f: independent(f)[student] for f in FUNCTIONS}


@dataclass(frozen=True)
class Copy:
    """A planted pair: `copier` took `original`'s code of `functions`, disguised by `how`."""

    original: str
    copier: str
    how: str
    functions: tuple[str, ...] = FUNCTIONS


def disguised(how: str, code: str, n: int) -> str:
    """`code` disguised `how` (one of DISGUISES); `n` makes each copy's names its own."""
    ways = {
        "renamed and commented": lambda c: copy_of(c, f"c{n}"),
        "renamed, cells reversed": lambda c: "\n\n".join(split_cells(renamed(c, f"r{n}"))),
        "reformatted": reformatted,
        "reformatted and renamed": lambda c: reformatted(renamed(c, f"f{n}")),
        "padded with dead statements": lambda c: padded(c, n),
        "padded, renamed and commented": lambda c: commented(padded(renamed(c, f"p{n}"), n)),
        "two functions transplanted": lambda c: renamed(c, f"t{n}"),
    }
    return ways[how](code)


DISGUISES = (
    "renamed and commented",
    "renamed, cells reversed",
    "reformatted",
    "reformatted and renamed",
    "padded with dead statements",
    "padded, renamed and commented",
    "two functions transplanted",
)
COPIES = (
    Copy("alice", "copier-1", "renamed and commented"),
    Copy("bilal", "copier-2", "renamed, cells reversed"),
    Copy("chen", "copier-3", "reformatted"),
    Copy("dana", "copier-4", "reformatted and renamed"),
    Copy("emeka", "copier-5", "padded with dead statements"),
    Copy("farah", "copier-6", "padded, renamed and commented"),
    Copy("ivan", "hana", "two functions transplanted", TRANSPLANTED),
    Copy("kofi", "jun", "two functions transplanted", TRANSPLANTED),
)


def disguised_class() -> tuple[dict[str, dict[str, str]], tuple[Copy, ...]]:
    """(student -> {function: code}, the planted copies): the twelve students' own notebooks,
    six disguised copies of whole notebooks by six more, and two of the twelve (hana, jun) who
    took two functions of another's (renamed) into their own notebook."""
    students = {s: notebook_of(s) for s in STUDENTS}
    reformat_all(  # (one run of the formatter for all)
        (renamed(code, f"f{n}") if "renamed" in copy.how else code)
        for n, copy in enumerate(COPIES, start=1)
        if copy.how.startswith("reformatted")
        for code in (students[copy.original][f] for f in copy.functions)
    )
    for n, copy in enumerate(COPIES, start=1):
        mine = students.setdefault(copy.copier, {})
        for f in copy.functions:
            mine[f] = disguised(copy.how, students[copy.original][f], n)
    return students, COPIES


def textbook(kind: str) -> dict[str, str]:
    """The lecture's code of a short function (`kind`: step, policy, mse), as students write it:
    the solution's lines with other names, comments and layout (`*_a`, `*_b`); for train_step
    also in another order (`step_c`) and with the loss inline (`step_d`)."""
    folder = CORPUS / "textbook"
    return {p.stem: p.read_text(encoding="utf-8") for p in sorted(folder.glob(f"{kind}_*.py"))}


# Who writes the textbook in `textbook_class`: (student, student, {function: their two files}).
TEXTBOOK_PAIRS = (
    (
        "alice",
        "bilal",
        {
            "train_step": ("step_a", "step_b"),
            "simple_policy": ("policy_a", "policy_b"),
            "mse_loss": ("mse_a", "mse_b"),
        },
    ),
    ("chen", "dana", {"train_step": ("step_c", "step_c")}),
    ("emeka", "farah", {"train_step": ("step_d", "step_d")}),
)


def textbook_class() -> dict[str, dict[str, str]]:
    """The twelve students' own notebooks, but three pairs write the textbook: alice and bilal
    its train_step, simple_policy and mse_loss (the solution's lines, named and laid out each in
    their own way), chen and dana its train_step in another order, emeka and farah with the loss
    inline. Independent pairs whose shared code is the textbook's."""
    files = {**textbook("step"), **textbook("policy"), **textbook("mse")}
    students = {s: notebook_of(s) for s in STUDENTS}
    for a, b, functions in TEXTBOOK_PAIRS:
        for function, (for_a, for_b) in functions.items():
            students[a][function], students[b][function] = files[for_a], files[for_b]
    return students
