"""The similarity check, by pair of students: for each pair of a class's submissions, the graded
functions they have alike and the evidence summed over them, the textbook discounted. Similarity
is a reason to look, never a verdict.

When a batch grades a submission it records, beside the report, the code of each graded function
as the student wrote it (`<stem>.code.json`, {function: text}: the function and the top-level
statements it uses, comments and layout kept), read from the notebook's cells in the grader's own
process (`record_code`), the other graded functions left out, so that a function is compared on
its own code and its helpers; cells left as the student notebook has them are not recorded.

Each function is compared as MOSS's winnowing (copydetect's) compares code: normalised first
(`ast.unparse` of each top-level statement but the imports: comments, blank lines, layout,
parentheses and quotes made alike; statements that do nothing, such as an assignment nobody
reads, left out, so that dead statements padded between a copy's lines do not break it up),
then tokenised (the standard library's tokenize) with every name made `V`/`F`/`O` (renamed
variables match), then every k-gram of K characters hashed but those that span two statements
(the order of the cells does not matter). What is not evidence between two students is removed
from every function's fingerprints: the starter code (the student notebook: its stubs and
provided cells), the solution notebook's code, and what more than `common_share` of the class
has. Pairs are then counted for the whole class at once, a matrix product over the fingerprints
that two or more submissions share, each weighted down by how much of the class shares it. A
function counts for a pair when `threshold` of the smaller side's counted fingerprints are found
in the other and their weight reaches `min_function`; a pair is listed when the weight summed
over its functions reaches `min_shared` (more than one short function's: the textbook's five
lines written alike by two students is not enough), ranked by it. A pair whose common code is
the solution's, in two functions or more and more of it than the textbook's short functions, is
listed apart ("matches the solution": worth knowing, not a copy between them). Only the listed
pairs are compared side by side: the shared fingerprints' runs (copydetect's slices) are taken
back to each student's own text, token by token.
"""

from __future__ import annotations

import ast
import builtins
import csv
import functools
import io
import json
import keyword
import math
import multiprocessing
import os
import re
import tokenize
from collections.abc import Iterable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from grader.answers.pages import keys_for
from grader.atomic import write_atomically
from grader.batch.gradebook import class_outputs
from grader.batch.resume import META, read_json
from grader.checks.source import ParsedCells, function_statements
from grader.model.lab import Lab
from grader.model.results import GradingResults, load_report
from grader.reports.similarity_page import (
    PageSettings,
    SharedFunction,
    Side,
    SimilarPair,
    similarity_html,
)

CODE = ".code.json"  # beside each report: {graded function: the student's code of it}
CSV_NAME, PAGE_NAME = "similarity.csv", "similarity.html"
# Defaults chosen on tests/fixtures/similarity (12 independent implementations of each graded
# function, disguised copies of them): see benchmarks/similarity.py for what they find.
THRESHOLD = 0.8  # the share of the smaller side's counted fingerprints found in the other
MIN_SHARED = 40.0  # a pair's evidence summed over its functions: more than a short function's
MIN_FUNCTION = 5.0  # a function's evidence for it to count (about one statement of its own)
COMMON_SHARE = 0.2  # a fingerprint more than this share of the class has is not evidence...
COMMON_MIN = 5  # ...when at least this many have it (a ring of four is not "the class")
SOLUTION_FUNCTIONS = 2  # "matches the solution": in at least this many functions...
SOLUTION_SHARED = 80.0  # ...and this much of it: more than the textbook's short functions
K = 25  # copydetect's noise threshold: k-grams of 25 characters of normalised code
BETWEEN = ";"  # between two statements: no k-gram spans it (unparsed code has no other ";")
WINDOW = 1  # winnowing window (1: every k-gram, copydetect's default guarantee = noise)
SHOWN = 200  # pairs of each list shown side by side on the page (the CSV lists every one)
MARKING_BUDGET = 4_000_000  # tokens x tokens aligned to mark a function (~2,000 tokens each)
PARALLEL_FROM = 300  # distinct functions from which tokenising is shared among the cores
CHUNK = 4096  # fingerprint columns per block of the matrix product (memory: N x CHUNK floats)
COLUMNS = (
    "rank",
    "kind",
    "a",
    "b",
    "evidence",
    "functions",
    "shared_functions",
    "most_alike",
    "a_key",
    "b_key",
    "a_file",
    "b_file",
    "a_page",
    "b_page",
)
SKIPPED = {tokenize.COMMENT, tokenize.NL, tokenize.NEWLINE, tokenize.INDENT, tokenize.DEDENT}
SKIPPED |= {tokenize.ENDMARKER, tokenize.ENCODING}
KEPT_NAMES = frozenset(dir(builtins)) | {"self", "cls"}  # (kept as they are, as pygments does)
# Calls that change nothing: a statement made of them (and of names, numbers, operators) whose
# result nobody reads is dead. `print` is not among them: it shows something.
PURE_CALLS = frozenset(
    "abs all any bin bool chr complex dict divmod float format frozenset hash hex id int "
    "isinstance len list max min oct ord pow range repr round set sorted str sum tuple "
    "type".split()
)


class SimilarityError(ValueError):
    """A folder the check cannot read as a graded class: the message says why and what to do."""


@dataclass(frozen=True)
class Settings:
    """How alike a pair must be to be listed (the verb's options), and what the class shares."""

    threshold: float = THRESHOLD
    min_shared: float = MIN_SHARED
    shown: int = SHOWN
    min_function: float = MIN_FUNCTION
    common_share: float = COMMON_SHARE
    common_min: int = COMMON_MIN
    solution_functions: int = SOLUTION_FUNCTIONS
    solution_shared: float = SOLUTION_SHARED


# ---- the code of each submission, recorded by the batch ---------------------------------------


def _lines(text: str) -> list[str]:
    return re.split(r"(?<=\n)", text)


def own_text(text: str, statement: ast.stmt) -> str:
    """A top-level statement as the student wrote it: its lines (decorators and the comment
    lines just above it included), comments and layout kept."""
    lines = _lines(text)
    first = min([statement.lineno] + [d.lineno for d in getattr(statement, "decorator_list", [])])
    start = first - 1
    while start > 0 and lines[start - 1].lstrip().startswith("#"):
        start -= 1
    end = statement.end_lineno or statement.lineno
    return "".join(lines[start:end]).rstrip()


def graded_sources(cells: Sequence[str], functions: Sequence[str]) -> dict[str, str]:
    """Each graded function's code in `cells` as written, with the statements it uses, less the
    other graded functions' definitions ("" for a function the cells do not define)."""
    place = {id(cell): n for n, cell in enumerate(cells)}
    parsed = ParsedCells(cells)  # (each cell parsed once at most, for every function)
    sources = {}
    for name in functions:
        others = set(functions) - {name}
        chosen = sorted(  # in the notebook's order
            function_statements(cells, name, parsed),
            key=lambda found: (place.get(id(found[0]), len(cells)), found[1].lineno),
        )
        kept = [
            own_text(text, s)
            for text, s in chosen
            if not (isinstance(s, ast.FunctionDef | ast.AsyncFunctionDef) and s.name in others)
        ]
        sources[name] = "\n\n".join(dict.fromkeys(kept))  # (two statements on one line: once)
    return sources


def code_cells(notebook: Path) -> list[str]:
    """A notebook's code cells' sources, read (never run); [] for one that cannot be read. Not
    validated against nbformat's schema, as the grading did (its report says whether it was
    valid): only the sources are taken, and validating took half the time of a batch's record."""
    import nbformat
    import nbformat.reader

    try:
        nb = nbformat.convert(nbformat.reader.reads(notebook.read_text(encoding="utf-8")), 4)
        return [str(c.source) for c in nb.cells if c.get("cell_type") == "code"]
    except Exception:  # noqa: BLE001 - a broken notebook has no code to compare, nothing more
        return []


def record_code(notebook: Path, target: Path, lab: Lab) -> None:
    """Write `<stem>.code.json`: the submission's graded functions' code, from its cells but
    those left as the student notebook has them."""
    starter = set(_cells_of(lab.student_path))
    cells = [c for c in code_cells(notebook) if c not in starter]  # (as handed out: boilerplate)
    try:
        sources = graded_sources(cells, lab.graded_functions)
    except (RecursionError, MemoryError, ValueError):  # code too deep to parse: none to compare
        sources = {}
    write_atomically(target, json.dumps(sources, indent=1, ensure_ascii=False) + "\n")


@functools.lru_cache(maxsize=8)
def _cells_of(notebook: Path) -> tuple[str, ...]:
    return tuple(code_cells(notebook))


def starter_code(lab: Lab) -> tuple[str, ...]:
    """What every submission starts from: the student notebook's code cells (stubs and provided
    cells)."""
    return _cells_of(lab.student_path)


def solution_code(lab: Lab) -> tuple[str, ...]:
    """The lab's reference: the solution notebook's code cells."""
    return _cells_of(lab.solution_path)


# ---- statements that do nothing ---------------------------------------------------------------


def _pure(node: ast.AST) -> bool:
    """An expression that changes nothing: no call but to PURE_CALLS, no await, yield or :=."""
    for n in ast.walk(node):
        if isinstance(n, ast.Await | ast.Yield | ast.YieldFrom | ast.NamedExpr | ast.Lambda):
            return False
        if isinstance(n, ast.Call) and not (
            isinstance(n.func, ast.Name) and n.func.id in PURE_CALLS
        ):
            return False
    return True


def _names_stored(target: ast.AST) -> list[str] | None:
    """The plain names an assignment's target binds; None when it binds anything else."""
    if isinstance(target, ast.Name):
        return [target.id]
    if isinstance(target, ast.Starred):
        return _names_stored(target.value)
    if isinstance(target, ast.Tuple | ast.List):
        names = []
        for element in target.elts:
            inner = _names_stored(element)
            if inner is None:
                return None
            names += inner
        return names
    return None


def _is_dead(statement: ast.stmt, read: set[str]) -> bool:
    if isinstance(statement, ast.Pass):
        return True
    if isinstance(statement, ast.Expr):
        return _pure(statement.value)
    if isinstance(statement, ast.Assign | ast.AugAssign | ast.AnnAssign):
        if statement.value is not None and not _pure(statement.value):
            return False
        targets = statement.targets if isinstance(statement, ast.Assign) else [statement.target]
        names = [_names_stored(t) for t in targets]
        return all(n is not None and not set(n) & read for n in names)
    return False


def dead_statements(tree: ast.AST) -> list[ast.stmt]:
    """The statements that do nothing: an assignment of a pure value to names nobody reads, a
    pure expression, `pass`; again until none is left (a name read only by dead statements)."""
    dead: dict[int, ast.stmt] = {}
    while True:
        read: set[str] = set()
        statements: list[ast.stmt] = []
        stack: list[ast.AST] = [tree]
        while stack:
            node = stack.pop()
            if id(node) in dead:
                continue
            if isinstance(node, ast.stmt):
                statements.append(node)
            if isinstance(node, ast.Name) and not isinstance(node.ctx, ast.Store):
                read.add(node.id)
            elif isinstance(node, ast.Global | ast.Nonlocal):
                read.update(node.names)
            stack.extend(ast.iter_child_nodes(node))
        new = [s for s in statements if _is_dead(s, read)]
        if not new:
            return list(dead.values())
        dead.update((id(s), s) for s in new)


class _WithoutDead(ast.NodeTransformer):
    def __init__(self, dead: Iterable[ast.stmt]) -> None:
        self.dead = {id(s) for s in dead}

    def generic_visit(self, node: ast.AST) -> ast.AST:
        super().generic_visit(node)
        for name in ("body", "orelse", "finalbody"):
            body = getattr(node, name, None)
            if isinstance(body, list) and any(id(s) in self.dead for s in body):
                kept = [s for s in body if id(s) not in self.dead]
                setattr(node, name, kept or ([] if name != "body" else [ast.Pass()]))
        return node


@functools.lru_cache(maxsize=4096)
def normalised(code: str) -> str:
    """The code as it is compared: `ast.unparse` of each top-level statement but the imports
    (comments, blank lines and layout gone, parentheses and quotes made alike), its statements
    that do nothing left out, the statements apart (`BETWEEN`); the text itself when it does not
    parse."""
    try:
        tree = ast.parse(code)
        tree = _WithoutDead(dead_statements(tree)).visit(tree)
        kept = [s for s in tree.body if not isinstance(s, ast.Import | ast.ImportFrom)]
        return f"\n{BETWEEN}\n".join(ast.unparse(s) for s in kept)
    except (SyntaxError, ValueError, RecursionError, MemoryError):
        return code


def normalised_cells(cells: Iterable[str]) -> str:
    """A notebook's cells `normalised` each, apart."""
    return f"\n{BETWEEN}\n".join(normalised(c) for c in cells)


def _line_starts(text: str) -> list[int]:
    starts, at = [0], 0
    for line in _lines(text):
        at += len(line)
        starts.append(at)
    return starts


def _tokens(text: str) -> list[tuple[int, int, str]]:
    """(offset, token type, text) of each token of the code but layout and comments (the
    standard library's tokenize); [] for a text it cannot read."""
    starts = _line_starts(text)
    found = []
    try:
        for t in tokenize.generate_tokens(io.StringIO(text).readline):
            if t.type in SKIPPED or not t.string.strip():
                continue
            found.append((starts[t.start[0] - 1] + t.start[1], t.type, t.string))
    except (tokenize.TokenError, SyntaxError, IndexError):
        return []
    return found


def filtered(code: str) -> tuple[str, np.ndarray]:
    """The tokens of the code's `normalised` text as they are compared, one string: names are
    `V` (`F` the name a `def` binds, `O` a class's), strings `S`, keywords, builtins, numbers and
    operators as they are, no space (copydetect's tokenising, with the standard library's
    tokenizer); and for each character, where it comes from in the normalised text."""
    text = normalised(code)
    out: list[str] = []
    origin: list[int] = []
    before = ""
    for at, kind, value in _tokens(text):
        if kind == tokenize.NAME and not (keyword.iskeyword(value) or value in KEPT_NAMES):
            piece = "F" if before == "def" else "O" if before == "class" else "V"
            origin.append(at)
        elif kind == tokenize.STRING or kind == getattr(tokenize, "FSTRING_START", -1):
            piece = "S"
            origin.append(at)
        elif kind in (
            getattr(tokenize, "FSTRING_MIDDLE", -1),
            getattr(tokenize, "FSTRING_END", -1),
        ):
            before = value
            continue
        else:
            piece = value
            origin.extend(range(at, at + len(value)))
        out.append(piece)
        before = value
    return "".join(out), np.array(origin, dtype=np.int64)


def marks_in_own_text(
    own: str, compared: str, marks: Sequence[tuple[int, int]]
) -> list[tuple[int, int]]:
    """The parts of the student's own text that are the `marks` of its normalised text: the
    two texts' tokens aligned (difflib), each marked token of one is the matching token of
    the other; runs of them with nothing but spaces between are joined."""
    import difflib

    if not marks:
        return []
    mine, theirs = _tokens(own), _tokens(compared)
    a, b = [v for _, _, v in theirs], [v for _, _, v in mine]
    to_own: dict[int, int] = {}
    if a == b:
        to_own = {n: n for n in range(len(a))}
    elif len(a) * len(b) <= MARKING_BUDGET:  # (difflib can take their product: not for a flood)
        for block in difflib.SequenceMatcher(None, a, b, autojunk=False).get_matching_blocks():
            for n in range(block.size):
                to_own[block.a + n] = block.b + n
    picked = sorted(
        {
            to_own[n]
            for n, (at, _, value) in enumerate(theirs)
            if n in to_own and any(at < end and at + len(value) > start for start, end in marks)
        }
    )
    spans: list[tuple[int, int]] = []
    for n in picked:
        start, end = mine[n][0], mine[n][0] + len(mine[n][2])
        if spans and not own[spans[-1][1] : start].strip():
            spans[-1] = (spans[-1][0], end)
        else:
            spans.append((start, end))
    return spans


# ---- fingerprints -----------------------------------------------------------------------------


@dataclass(frozen=True)
class Entry:
    """One submission of a graded folder: its file, its outputs' stem, its functions' code."""

    relative: str
    stem: str
    code: dict[str, str]


def graded_code(out: Path) -> tuple[list[Entry], list[str]]:
    """(submissions with their recorded code, files graded without it) of a graded folder's
    class (as the last batch found it); SimilarityError when it is not a graded folder."""
    if not out.is_dir():
        raise SimilarityError(f"{out}: no such folder")
    entries, without = [], []
    for source, stem in class_outputs(out):  # (those that left the class are not compared)
        code = read_json(out / f"{stem}{CODE}")
        if isinstance(code, dict):
            entries.append(Entry(source, stem, {str(k): str(v) for k, v in code.items()}))
        else:
            without.append(source)
    if not entries and not without:
        raise SimilarityError(
            f"{out}: not a graded folder (no <stem>{META} of a batch): run `batch ... --out {out}`"
        )
    if not entries:
        raise SimilarityError(
            f"{out}: its {len(without)} submissions were graded before the batch recorded their "
            f"code (no <stem>{CODE}): run `python -m grader batch CLASS --out {out} --similarity` "
            "(it records the code of those already graded, without grading them again)"
        )
    return sorted(entries, key=lambda e: e.relative), without


@dataclass(frozen=True)
class _Prints:
    """A function's code as it is compared: its `filtered` text, where each character comes
    from in the normalised text, and its fingerprints."""

    text: str
    origin: np.ndarray
    hashes: np.ndarray


def _prints(code: str) -> _Prints:
    text, origin = filtered(code)
    return _Prints(text, origin, np.fromiter(_where(text), dtype=np.int64))


def _all_prints(codes: Sequence[str]) -> dict[str, _Prints]:
    """`_prints` of each distinct code (the slow part: parsing, unparsing, tokenising), on the
    machine's cores where a large class makes that worth a fork (forked workers hash strings
    as this process does)."""
    distinct = list(dict.fromkeys(codes))
    done: dict[str, _Prints] = {}
    workers = min(len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else 1, 4)
    if len(distinct) >= PARALLEL_FROM and workers > 1:
        try:
            context = multiprocessing.get_context("fork")
            with ProcessPoolExecutor(workers, mp_context=context) as pool:
                chunk = max(1, len(distinct) // (4 * workers))
                done = dict(
                    zip(distinct, pool.map(_prints, distinct, chunksize=chunk), strict=True)
                )
        except (OSError, ValueError, BrokenProcessPool):  # no fork here: in this process
            done = {}
    for code in distinct:
        if code not in done:
            done[code] = _prints(code)
    return done


def _where(text: str) -> dict[int, list[int]]:
    """Each fingerprint of a filtered text and where it starts: its k-grams hashed (every one:
    a winnowing window of 1, copydetect's default), but those that span two statements (which
    depend on the order of the cells, not on what the student wrote)."""
    count = len(text) - K + 1
    where: dict[int, list[int]] = {}
    if count > 0:
        between = np.frombuffer(text.encode("utf-32-le"), dtype=np.uint32) == ord(BETWEEN)
        seen = np.concatenate([[0], np.cumsum(between)])
        for i in np.flatnonzero(seen[K : K + count] == seen[:count]).tolist():
            where.setdefault(hash(text[i : i + K]), []).append(i)
    return where


@functools.lru_cache(maxsize=8)
def _fingerprints_of(cells: tuple[str, ...]) -> np.ndarray:
    """The fingerprints of a notebook's cells (the starter code, the solution: once a process)."""
    found = [_prints(c).hashes for c in cells if c.strip()]
    return np.unique(np.concatenate(found)) if found else np.zeros(0, dtype=np.int64)


def _shared_parts(prints: _Prints, shared: np.ndarray) -> list[tuple[int, int]]:
    """Where the `shared` fingerprints are in the normalised text: copydetect's slices of the
    filtered text, each k-gram's run, taken back to the characters they came from."""
    from copydetect.utils import get_copied_slices

    where = _where(prints.text)
    found = [i for h in shared.tolist() for i in where.get(h, ())]
    if not found or not len(prints.origin):
        return []
    starts, ends = get_copied_slices(np.array(found), K)
    last = len(prints.origin) - 1
    return [
        (int(prints.origin[min(int(a), last)]), int(prints.origin[min(int(b) - 1, last)]) + 1)
        for a, b in zip(starts, ends, strict=True)
    ]


def rarity_weights(document_frequency: np.ndarray, class_size: int) -> np.ndarray:
    """A shared fingerprint's weight: 1 when only the pair has it, falling (log) to 0 when the
    whole class has it. `log(N/df) / log(N/2)`, clipped to [0, 1]."""
    if class_size <= 2:
        return np.ones(len(document_frequency))
    weights = np.log(class_size / document_frequency) / math.log(class_size / 2)
    return np.clip(weights, 0.0, 1.0)


def pair_counts(
    fingerprints: Sequence[np.ndarray], class_size: int | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(shared fingerprints, rarity-weighted shared, sizes) for every pair of documents: N x N
    matrices from binary document x fingerprint blocks multiplied, only over the fingerprints
    two or more documents have."""
    n = len(fingerprints)
    sizes = np.array([len(f) for f in fingerprints], dtype=np.float64)
    shared = np.zeros((n, n), dtype=np.float32)
    weighted = np.zeros((n, n), dtype=np.float32)
    if n < 2 or not sizes.any():
        return shared, weighted, sizes
    every = np.concatenate(fingerprints)
    owner = np.repeat(np.arange(n), [len(f) for f in fingerprints])
    values, column = np.unique(every, return_inverse=True)
    frequency = np.bincount(column, minlength=len(values))
    keep = np.flatnonzero(frequency >= 2)
    if not len(keep):
        return shared, weighted, sizes
    renumber = np.full(len(values), -1)
    renumber[keep] = np.arange(len(keep))
    mask = renumber[column] >= 0
    rows, cols = owner[mask], renumber[column][mask]
    weights = rarity_weights(frequency[keep], class_size or n).astype(np.float32)
    for start in range(0, len(keep), CHUNK):
        inside = (cols >= start) & (cols < start + CHUNK)
        block = np.zeros((n, min(CHUNK, len(keep) - start)), dtype=np.float32)
        block[rows[inside], cols[inside] - start] = 1.0
        shared += block @ block.T
        weighted += (block * weights[start : start + CHUNK]) @ block.T
    return shared, weighted, sizes


# ---- one function over the class --------------------------------------------------------------


@dataclass
class _Function:
    """One graded function compared over the class: who has it (global indices), the parts of
    their fingerprints that count, and the pairs it makes."""

    name: str
    members: np.ndarray  # the entries that wrote it
    codes: list[str]
    own: list[np.ndarray]  # fingerprints that are evidence (no starter, solution, common)
    solution_part: list[np.ndarray]  # fingerprints of the solution's (but common ones)
    matches_solution: np.ndarray  # bool per member: mostly the solution's code
    # the pairs it makes, as parallel arrays of (global i < global j, similarity, shared, weight)
    own_pairs: tuple[np.ndarray, ...] = ()
    solution_pairs: tuple[np.ndarray, ...] = ()
    local: dict[int, int] = field(default_factory=dict)  # global index -> member's

    def index(self, solution: bool) -> dict[tuple[int, int], int]:
        """(global i, global j) -> the pair's place in `own_pairs` or `solution_pairs`."""
        i, j = (self.solution_pairs if solution else self.own_pairs)[:2]
        return {(a, b): k for k, (a, b) in enumerate(zip(i.tolist(), j.tolist(), strict=True))}

    def matches(self, i: int) -> bool:
        return i in self.local and bool(self.matches_solution[self.local[i]])


def _upper_pairs(
    members: np.ndarray, keep: np.ndarray, *values: np.ndarray
) -> tuple[np.ndarray, ...]:
    """The pairs `keep` marks (its upper triangle), as global indices and their values."""
    i, j = np.nonzero(np.triu(keep, k=1))
    return (members[i], members[j], *(v[i, j] for v in values))


def _split(values: np.ndarray, owner: np.ndarray, count: int) -> list[np.ndarray]:
    """`values` (in the order of `owner`, which is sorted) as one array per owner."""
    return np.split(values, np.cumsum(np.bincount(owner, minlength=count))[:-1])


def _compare_function(
    name: str,
    entries: Sequence[Entry],
    prints: Mapping[str, _Prints],
    discounted: np.ndarray,
    solution: np.ndarray,
    settings: Settings,
) -> _Function:
    members = np.array([n for n, e in enumerate(entries) if e.code.get(name, "").strip()], int)
    codes = [entries[n].code[name] for n in members]
    count = len(members)
    hashes = [prints[c].hashes for c in codes]
    every = np.concatenate(hashes) if hashes else np.zeros(0, dtype=np.int64)
    owner = np.repeat(np.arange(count), [len(h) for h in hashes])
    kept = ~np.isin(every, discounted)  # the starter code is nobody's
    every, owner = every[kept], owner[kept]
    values, inverse, frequency = np.unique(every, return_inverse=True, return_counts=True)
    common = (frequency >= settings.common_min) & (frequency > settings.common_share * count)
    in_common, in_solution = common[inverse], np.isin(values, solution)[inverse]
    sizes = np.bincount(owner, minlength=count)
    from_solution = np.bincount(owner, weights=in_solution, minlength=count)
    matches = (sizes > 0) & (from_solution >= settings.threshold * np.maximum(sizes, 1))
    counted = ~in_solution & ~in_common
    solution_only = in_solution & ~in_common
    own = _split(every[counted], owner[counted], count)
    solution_part = _split(every[solution_only], owner[solution_only], count)
    function = _Function(name, members, codes, own, solution_part, matches)
    function.local = {int(m): k for k, m in enumerate(members)}
    shared, weighted, sizes = pair_counts(own, count)
    smaller = np.minimum.outer(sizes, sizes)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(smaller > 0, shared / smaller, 0.0)
    alike = (ratio >= settings.threshold) & (weighted >= settings.min_function)
    function.own_pairs = _upper_pairs(members, alike, ratio, shared, weighted)
    s_shared, s_weighted, s_sizes = pair_counts(solution_part, count)
    s_smaller = np.minimum.outer(s_sizes, s_sizes)
    with np.errstate(divide="ignore", invalid="ignore"):
        s_ratio = np.where(s_smaller > 0, s_shared / s_smaller, 0.0)
    keep = np.outer(matches, matches) & (s_weighted > 0)
    function.solution_pairs = _upper_pairs(members, keep, s_ratio, s_shared, s_weighted)
    return function


# ---- the pairs of students --------------------------------------------------------------------


@dataclass(frozen=True)
class Comparison:
    """The pairs listed (those sharing code of their own first, then those that match the
    solution, each ranked by evidence), and how many submissions match the solution in each
    function."""

    pairs: list[SimilarPair]
    matching_solution: dict[str, int] = field(default_factory=dict)


def _totals(functions: Sequence[_Function], n: int, solution: bool) -> tuple[np.ndarray, ...]:
    """(evidence summed over the functions, functions counted) for every pair, N x N."""
    total = np.zeros((n, n), dtype=np.float64)
    counted = np.zeros((n, n), dtype=np.int32)
    for f in functions:
        i, j, _, _, weight = f.solution_pairs if solution else f.own_pairs
        np.add.at(total, (i, j), weight)
        np.add.at(counted, (i, j), 1)
    return total, counted


def _ranked(
    total: np.ndarray, chosen: np.ndarray, entries: Sequence[Entry]
) -> list[tuple[int, int]]:
    i, j = np.nonzero(chosen)
    return sorted(
        zip(i.tolist(), j.tolist(), strict=True),
        key=lambda p: (-total[p], entries[p[0]].relative, entries[p[1]].relative),
    )


def similar_pairs(
    entries: Sequence[Entry],
    functions: Iterable[str],
    starter: Sequence[str] = (),
    solution: Sequence[str] = (),
    settings: Settings = Settings(),
    keys: Mapping[str, str] | None = None,
) -> Comparison:
    """The pairs of submissions listed, by pair: those that share code of their own (`kind`
    "shared code"), then those whose common code is the solution's ("matches the solution");
    the first `settings.shown` of each with the shared parts of both sides marked."""
    names = list(functions)
    prints = _all_prints([e.code[f] for e in entries for f in names if e.code.get(f, "").strip()])
    discounted = _fingerprints_of(tuple(starter))
    reference = _fingerprints_of(tuple(solution))
    reference = reference[~np.isin(reference, discounted)]
    compared = [
        _compare_function(f, entries, prints, discounted, reference, settings) for f in names
    ]
    n = len(entries)
    own_total, _ = _totals(compared, n, solution=False)
    flagged = own_total >= max(settings.min_shared, 1e-9)
    solution_total, solution_count = _totals(compared, n, solution=True)
    apart = (
        ~flagged
        & (solution_count >= settings.solution_functions)
        & (solution_total >= settings.solution_shared)
    )
    keys = keys or {}

    def side(index: int) -> Side:
        e = entries[index]
        return Side(e.relative, e.stem, keys.get(e.relative, ""))

    pairs: list[SimilarPair] = []
    for kind, total, chosen in (
        ("shared code", own_total, flagged),
        ("matches the solution", solution_total, apart),
    ):
        solution_kind = kind != "shared code"
        indices = [f.index(solution_kind) for f in compared]
        for rank, (i, j) in enumerate(_ranked(total, chosen, entries)):
            mark = rank < settings.shown
            shared = tuple(
                sorted(
                    (
                        _shared(f, where[(i, j)], i, j, solution_kind, prints, mark)
                        for f, where in zip(compared, indices, strict=True)
                        if (i, j) in where
                    ),
                    key=lambda s: (-s.evidence, s.function),
                )
            )
            also = ()
            if not solution_kind:
                alike = {s.function for s in shared}
                also = tuple(
                    f.name
                    for f in compared
                    if f.name not in alike and f.matches(i) and f.matches(j)
                )
            pairs.append(
                SimilarPair(side(i), side(j), kind, float(total[i, j]), shared, also, mark)  # type: ignore[arg-type]
            )
    matching = {f.name: int(f.matches_solution.sum()) for f in compared}
    return Comparison(pairs, matching)


def _shared(
    f: _Function,
    k: int,
    i: int,
    j: int,
    solution: bool,
    prints: Mapping[str, _Prints],
    mark: bool,
) -> SharedFunction:
    """Function `f` as pair (i, j) has it alike (its `k`-th pair), both sides' shared parts
    marked when `mark`."""
    _, _, ratio, shared, weight = f.solution_pairs if solution else f.own_pairs
    a, b = f.local[i], f.local[j]
    kept = f.solution_part if solution else f.own
    code_a, code_b = f.codes[a], f.codes[b]
    marks_a: list[tuple[int, int]] = []
    marks_b: list[tuple[int, int]] = []
    if mark:
        both = np.intersect1d(kept[a], kept[b])
        marks_a = marks_in_own_text(code_a, normalised(code_a), _shared_parts(prints[code_a], both))
        marks_b = marks_in_own_text(code_b, normalised(code_b), _shared_parts(prints[code_b], both))
    return SharedFunction(
        function=f.name,
        similarity=float(ratio[k]),
        evidence=float(weight[k]),
        shared=int(shared[k]),
        a_code=code_a,
        b_code=code_b,
        a_marks=tuple(marks_a),
        b_marks=tuple(marks_b),
        both_match_solution=f.matches(i) and f.matches(j),
    )


# ---- the graded folder's outputs --------------------------------------------------------------


def student_name(report: GradingResults | None) -> str:
    """The students a report names, joined by " & ": "" when the batch did not know them."""
    people = report.student.submitters if report is not None and report.student else ()
    return " & ".join(p.name.strip() for p in people if p.name.strip())


def _named(pairs: Sequence[SimilarPair], out: Path) -> list[SimilarPair]:
    """The pairs with each side's students' names, from its report (read once per side)."""
    names: dict[str, str] = {}
    for p in pairs:
        for s in (p.a, p.b):
            if s.stem not in names:
                names[s.stem] = student_name(load_report(out / f"{s.stem}.json"))
    return [
        replace(p, a=replace(p.a, name=names[p.a.stem]), b=replace(p.b, name=names[p.b.stem]))
        for p in pairs
    ]


@dataclass(frozen=True)
class SimilarityRun:
    pairs: list[SimilarPair]
    compared: int  # submissions with recorded code
    without_code: list[str]  # graded before the code was recorded


def check_similarity(
    out: Path, lab: Lab, settings: Settings = Settings(), anonymous: bool = False
) -> SimilarityRun:
    """Compare a graded folder's submissions and write `similarity.csv` and `similarity.html`
    in it; SimilarityError when it is not a graded folder."""
    entries, without = graded_code(out)
    functions = list(lab.graded_functions)
    keys = keys_for([e.relative for e in entries] + without, lab)
    found = similar_pairs(entries, functions, starter_code(lab), solution_code(lab), settings, keys)
    pairs = _named(found.pairs, out)
    write_csv(pairs, out / CSV_NAME, anonymous)
    page = similarity_html(
        pairs,
        len(entries),
        PageSettings(
            threshold=settings.threshold,
            min_shared=settings.min_shared,
            common_share=settings.common_share,
            anonymous=anonymous,
            shown=settings.shown,
            functions=functions,
            matching_solution=found.matching_solution,
        ),
        [keys[w] for w in without] if anonymous else without,
    )
    write_atomically(out / PAGE_NAME, page)
    return SimilarityRun(pairs, len(entries), without)


def write_csv(pairs: Sequence[SimilarPair], path: Path, anonymous: bool = False) -> None:
    """Every listed pair, ranked as on the page: one row each. With `anonymous`, keys only."""
    text = io.StringIO()
    writer = csv.writer(text, lineterminator="\n")
    writer.writerow(COLUMNS)
    for rank, p in enumerate(pairs, start=1):
        files = (
            ["", "", "", ""]
            if anonymous
            else [
                p.a.relative,
                p.b.relative,
                f"{p.a.stem}.html",
                f"{p.b.stem}.html",
            ]
        )
        writer.writerow(
            [
                rank,
                p.kind,
                p.a.label(anonymous),
                p.b.label(anonymous),
                f"{p.evidence:.1f}",
                len(p.functions),
                " ".join(p.function_names),
                f"{p.similarity:.3f}",
                p.a.key,
                p.b.key,
                *files,
            ]
        )
    write_atomically(path, text.getvalue())


def record_missing_code(submissions: Iterable[Any], out: Path, lab: Lab) -> int:
    """Record the code of the graded submissions that have none yet (graded before the batch
    recorded it); how many. `submissions`: the batch's (`Submission`s)."""
    count = 0
    for submission in submissions:
        graded = submission.output(out, META).is_file()
        if graded and not submission.output(out, CODE).is_file():
            record_code(submission.path, submission.output(out, CODE), lab)
            count += 1
    return count
