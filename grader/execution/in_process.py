"""A notebook's graded functions defined and probed in the grader's own process, without a kernel:
for the lab's own trusted code (its solution and the solution's mutants, `python -m grader
mutants`) and the tests' corpus notebooks (tests/in_process.py), never for a student's notebook.

- `define` binds what the graded functions need as the notebook does: the top-level statements
  that bind the names they use (imports, definitions, assignments such as `ENV_ID = ...` or
  `env = make_env()`), and those statements' own needs, in the notebook's order, each compiled
  with its cell's line numbers and its cell's source in `linecache` (as IPython keeps a cell), so
  that tracebacks' excerpts and `inspect.getsource` read as in a kernel;
- `settings` are the notebook's calls that set up a library it imports, in the cells of those
  imports (Lab 3's `torch.set_num_threads(1)`): what the kernel would have run, for a process that
  then probes;
- `redefine` defines one function again from a changed cell, as running that cell would;
- `probe` runs a question's probe with `kernel_side.run` through the artefact files, as the
  kernel does.

What the kernel decides (cells that fail, crash or hang, the sandbox, the probe's time) has no
answer here: a notebook whose functions need anything a kernel would have decided (a cell that
does not parse, a name bound only in a loop, a definition that raises) raises `NeedsKernel`.
"""

from __future__ import annotations

import ast
import builtins
import contextlib
import linecache
import os
import symtable
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import nbformat

from grader import kernel_side
from grader.kernel_side import artefact_io
from grader.model.runs import ProbeRun

GRADING_VARIABLE = "LAB_GRADING"  # set in the kernel by the grader: the notebook's grading mode


class NeedsKernel(Exception):
    """The notebook's functions cannot be defined here as a kernel would define them."""


@dataclass(frozen=True)
class Statement:
    cell: int  # the cell's number, counted from 1 as in the reports
    node: ast.stmt
    filename: str


def cell_source(source: str) -> str:
    """A code cell's Python: as grader.reference.solution.code_of, IPython magics and shell lines
    are dropped (blank lines kept, so that line numbers stay the cell's)."""
    return "\n".join(
        "" if line.lstrip().startswith(("%", "!")) else line for line in source.splitlines()
    )


def _cache(filename: str, source: str) -> None:
    lines = (source + "\n").splitlines(keepends=True)
    linecache.cache[filename] = (sum(map(len, lines)), None, lines, filename)


def cell_statements(source: str, cell: int, filename: str) -> list[Statement]:
    """One cell's top-level statements, its source kept in `linecache` under `filename`."""
    source = cell_source(source)
    try:
        tree = ast.parse(source)
    except SyntaxError as error:
        raise NeedsKernel(f"cell {cell} does not parse: {error}") from None
    _cache(filename, source)
    return [Statement(cell, node, filename) for node in tree.body]


def statements(nb: nbformat.NotebookNode, tag: str) -> list[Statement]:
    out = []
    for index, cell in enumerate(nb.cells):
        if cell.cell_type == "code":
            out.extend(cell_statements(cell.source, index + 1, f"<{tag} cell {index + 1}>"))
    return out


def _table(node: ast.stmt) -> symtable.SymbolTable:
    return symtable.symtable(ast.unparse(node), "<statement>", "exec")


def _bound(node: ast.stmt) -> set[str]:
    """The module-level names a statement binds (assigned, imported or defined)."""
    return {
        s.get_name()
        for s in _table(node).get_symbols()
        if s.is_assigned() or s.is_imported() or s.is_namespace()
    }


def _globals_used(table: symtable.SymbolTable) -> set[str]:
    top = table.get_type() == "module"
    names = {
        s.get_name() for s in table.get_symbols() if s.is_referenced() and (top or s.is_global())
    }
    for child in table.get_children():
        names |= _globals_used(child)
    return names


def _used(node: ast.stmt) -> set[str]:
    """The module-level names a statement reads, also from inside its functions and classes."""
    return _globals_used(_table(node))


SIMPLE = (
    ast.Import,
    ast.ImportFrom,
    ast.FunctionDef,
    ast.AsyncFunctionDef,
    ast.ClassDef,
    ast.Assign,
    ast.AnnAssign,
    ast.AugAssign,
)


def needed(found: list[Statement], roots: tuple[str, ...]) -> list[Statement]:
    """The statements that bind `roots` and whatever those statements use, in notebook order. A
    name bound by a compound statement (a loop, an `if`, a `try`) is the kernel's business, unless
    a plain statement binds it again later: the functions, called after the whole notebook, see
    that one."""
    bound = [_bound(statement.node) for statement in found]
    wanted, chosen, frontier = set(roots), set(), list(roots)
    while frontier:
        name = frontier.pop()
        for i, statement in enumerate(found):
            if i in chosen or name not in bound[i]:
                continue
            if not isinstance(statement.node, SIMPLE):
                if any(
                    name in bound[j] and isinstance(found[j].node, SIMPLE)
                    for j in range(i + 1, len(found))
                ):
                    continue  # bound again later, plainly (`try: import torch` ... `import torch`)
                kind = type(statement.node).__name__
                raise NeedsKernel(f"{name} is bound by a {kind} statement in cell {statement.cell}")
            chosen.add(i)
            new = _used(statement.node) - wanted - set(dir(builtins))
            wanted |= new
            frontier.extend(new)
    return [found[i] for i in sorted(chosen)]


@contextlib.contextmanager
def grading_mode() -> Iterator[None]:
    """LAB_GRADING=1 while the block runs, as the grader sets it in the kernel."""
    before = os.environ.get(GRADING_VARIABLE)
    os.environ[GRADING_VARIABLE] = "1"
    try:
        yield
    finally:
        if before is None:
            os.environ.pop(GRADING_VARIABLE, None)
        else:
            os.environ[GRADING_VARIABLE] = before


def _run(statement: Statement, namespace: dict[str, Any]) -> None:
    module = ast.Module(body=[statement.node], type_ignores=[])
    try:
        exec(compile(module, statement.filename, "exec"), namespace)
    except Exception as error:
        raise NeedsKernel(f"cell {statement.cell} raised {type(error).__name__}: {error}") from None


def define(
    nb: nbformat.NotebookNode, roots: tuple[str, ...], tag: str = "notebook"
) -> dict[str, Any]:
    """A fresh namespace holding what the functions `roots` need of the notebook (run it in
    `grading_mode`, as the kernel would)."""
    namespace: dict[str, Any] = {"__name__": "__main__", "__builtins__": builtins}
    for statement in needed(statements(nb, tag), roots):
        _run(statement, namespace)
    return namespace


def globals_of(source: str) -> set[str]:
    """The module-level names a function's source reads (it must parse)."""
    return set().union(*(_used(node) for node in ast.parse(source).body))


def define_more(
    nb: nbformat.NotebookNode, namespace: dict[str, Any], names: set[str], tag: str = "notebook"
) -> None:
    """Bind in `namespace` the names of `names` it lacks, as `define` would have (a changed
    function may read a notebook global, such as `SEED`, that the original did not); a name only a
    kernel would bind is left out, and the function reading it fails as it would without it."""
    missing = sorted(n for n in names if n not in namespace and not hasattr(builtins, n))
    found = statements(nb, tag) if missing else []
    for name in missing:  # each on its own: one that only a kernel binds leaves the others bound
        with contextlib.suppress(NeedsKernel):
            for statement in needed(found, (name,)):
                if not _bound(statement.node) <= namespace.keys():
                    _run(statement, namespace)


def _module_call(node: ast.stmt, modules: set[str]) -> bool:
    """Whether `node` is a bare call of a function of one of `modules` (`torch.set_num_threads(1)`)."""
    if not (isinstance(node, ast.Expr) and isinstance(node.value, ast.Call)):
        return False
    target = node.value.func
    while isinstance(target, ast.Attribute):
        target = target.value
    return isinstance(target, ast.Name) and target.id in modules and target is not node.value.func


def settings(nb: nbformat.NotebookNode, roots: tuple[str, ...], tag: str = "notebook") -> list:
    """The notebook's bare calls of an imported library's functions in the cells that import what
    `roots` need, when every name they read is bound there (Lab 3's `torch.set_num_threads(1)`),
    compiled: what a process that probes runs first (`apply`)."""
    found = statements(nb, tag)
    chosen = needed(found, roots)
    imports = [s for s in chosen if isinstance(s.node, ast.Import | ast.ImportFrom)]
    modules = {name for s in imports for name in _bound(s.node)}
    cells = {s.cell for s in imports}
    bound = set().union(*(_bound(s.node) for s in chosen)) if chosen else set()
    picked = [
        s
        for s in found
        if s.cell in cells
        and _module_call(s.node, modules)
        and _used(s.node) <= bound | set(dir(builtins))
    ]
    return [
        (s, compile(ast.Module(body=[s.node], type_ignores=[]), s.filename, "exec")) for s in picked
    ]


def apply(compiled: list, namespace: dict[str, Any]) -> None:
    """Run the notebook's `settings` in `namespace` (a setting that fails is left out, as it
    changes nothing of what the functions compute)."""
    for _, code in compiled:
        with contextlib.suppress(Exception):
            exec(code, namespace)


def redefine(namespace: dict[str, Any], source: str, function: str, cell: int, tag: str) -> None:
    """Define `function` in `namespace` from the code cell `source` (number `cell`), as running
    that cell would define it, its other statements left alone."""
    found = cell_statements(source, cell, f"<{tag} cell {cell}>")
    definitions = [
        s for s in found if isinstance(s.node, ast.FunctionDef) and s.node.name == function
    ]
    if not definitions:
        raise NeedsKernel(f"cell {cell} does not define {function}")
    _run(definitions[-1], namespace)


def probe(
    namespace: dict[str, Any], question_id: str, probe_module: str, inputs: dict, folder: Path
) -> ProbeRun:
    """Run the probe `probe_module` on `inputs` through artefact files in `folder`, as the kernel
    runs it; the probe's own failure is an error run, as execution/run.py reports a cell's."""
    failure = run_probe(namespace, question_id, probe_module, inputs, folder)
    if failure:
        return ProbeRun(question_id, "error", {}, failure)
    return read_run(question_id, outputs_of(question_id, folder))


def outputs_of(question_id: str, folder: Path) -> Path:
    """Where the probe of `question_id` run in `folder` leaves its outputs."""
    return artefact_io.probe_files(Path(folder) / question_id.lower())[1]


def run_probe(
    namespace: dict[str, Any], question_id: str, probe_module: str, inputs: dict, folder: Path
) -> str:
    """Run the probe, its outputs left in `folder` (`outputs_of`); "" when it ran, else its own
    failure in one line, as execution/run.py reports a cell's."""
    stem = Path(folder) / question_id.lower()
    artefact_io.save(artefact_io.probe_files(stem)[0], inputs)
    try:
        kernel_side.run(namespace, probe_module, str(stem))
    except Exception as error:  # noqa: BLE001 - the cell's error, whatever it is
        return f"{type(error).__name__}: {str(error)[:300]}"
    return ""


def read_run(question_id: str, outputs_path: Path) -> ProbeRun:
    """The run a probe left at `outputs_path` (an error run when it left none readable)."""
    try:
        return ProbeRun(question_id, "ok", artefact_io.load(outputs_path))
    except (OSError, ValueError) as error:
        return ProbeRun(question_id, "error", {}, str(error))
