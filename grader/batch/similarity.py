"""The similarity check: for each graded function, every pair of a class's submissions compared on
their code, the starter code left out. Similarity is a reason to look, never a verdict.

When a batch grades a submission it records, beside the report, the source of each graded function
(`<stem>.code.json`, {function: source}), read from the notebook's cells in the grader's own process
(`record_code`): `checks.source.function_source` with the other graded functions left out, so a
function is compared on its own code and the helpers it uses. `ast.unparse` has dropped comments
and blank lines already, and a function's place among the cells does not matter.

`copydetect` (MOSS's winnowing) fingerprints each function: pygments tokens with every name made
`V`/`F`/`O` (renamed variables match), hashed k-grams; the fingerprints of the student notebook's
code (its stubs and provided cells) are removed. Pairs are then counted for the whole class at
once, a matrix product over the fingerprints that two or more submissions share, each weighted
down by how much of the class shares it (the answer every student writes weighs little). A pair
is flagged when enough of the smaller function is found in the other (`threshold`) and the rare
code they share is long enough (`min_shared`); only flagged pairs are compared side by side.
"""

from __future__ import annotations

import ast
import csv
import functools
import io
import math
import multiprocessing
import os
from collections.abc import Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from grader.atomic import write_atomically
from grader.batch.gradebook import class_outputs
from grader.batch.resume import META, read_json
from grader.checks.source import function_source
from grader.model.lab import Lab
from grader.reports.similarity_page import SimilarPair, similarity_html

CODE = ".code.json"  # beside each report: {graded function: its source}
CSV_NAME, PAGE_NAME = "similarity.csv", "similarity.html"
# Defaults chosen on tests/fixtures/similarity (12 independent implementations of each graded
# function, a disguised copy of each): no independent pair exceeds 0.66 of the smaller function
# (two textbook train_steps), and disguised copies are at 1.0, so 0.8 leaves room for a copier's
# edits; 20 weighted fingerprints is about the body of a 5-statement function (the textbook
# train_step), so one-line answers (mse_loss) are never flagged, whoever wrote them.
THRESHOLD = 0.8  # the share of the smaller function's fingerprints found in the other
MIN_SHARED = 20.0  # the shared fingerprints, each weighted by how rare it is in the class
K = 25  # copydetect's noise threshold: k-grams of 25 characters of normalised code
WINDOW = 1  # winnowing window (1: every k-gram, copydetect's default guarantee = noise)
SHOWN = 200  # pairs shown side by side on the page (the CSV lists every flagged pair)
PARALLEL_FROM = 300  # distinct functions from which tokenising is shared among the cores
CHUNK = 4096  # fingerprint columns per block of the matrix product (memory: N x CHUNK floats)
COLUMNS = (
    "rank",
    "function",
    "a",
    "b",
    "similarity",
    "a_share",
    "b_share",
    "shared_fingerprints",
    "weighted_shared",
    "shared_chars",
    "a_page",
    "b_page",
)


class SimilarityError(ValueError):
    """A folder the check cannot read as a graded class: the message says why and what to do."""


# ---- the code of each submission, recorded by the batch ---------------------------------------


def _statements(source: str) -> list[ast.stmt]:
    try:
        return ast.parse(source).body
    except SyntaxError:
        return []


def graded_sources(cells: Sequence[str], functions: Sequence[str]) -> dict[str, str]:
    """Each graded function's source in `cells` with what it uses, less the other graded
    functions' definitions ("" for a function the cells do not define)."""
    sources = {}
    for name in functions:
        text = function_source(cells, name)
        others = set(functions) - {name}
        kept = [
            s
            for s in _statements(text)
            if not (isinstance(s, ast.FunctionDef | ast.AsyncFunctionDef) and s.name in others)
        ]
        sources[name] = "\n\n".join(ast.unparse(s) for s in kept)
    return sources


def code_cells(notebook: Path) -> list[str]:
    """A notebook's code cells' sources, read (never run); [] for one that cannot be read."""
    import nbformat

    try:
        nb = nbformat.read(notebook, as_version=4)
        return [str(c.source) for c in nb.cells if c.get("cell_type") == "code"]
    except Exception:  # noqa: BLE001 - a broken notebook has no code to compare, nothing more
        return []


def record_code(notebook: Path, target: Path, lab: Lab) -> None:
    """Write `<stem>.code.json`: the submission's graded functions' sources, from its cells but
    those left as the student notebook has them."""
    import json

    starter = set(_starter_cells(lab.student_path))
    cells = [c for c in code_cells(notebook) if c not in starter]  # (as handed out: boilerplate)
    try:
        sources = graded_sources(cells, lab.graded_functions)
    except (RecursionError, MemoryError, ValueError):  # code too deep to parse: none to compare
        sources = {}
    write_atomically(target, json.dumps(sources, indent=1, ensure_ascii=False) + "\n")


@functools.lru_cache(maxsize=4)
def _starter_cells(student: Path) -> tuple[str, ...]:
    return tuple(code_cells(student))


def starter_code(lab: Lab) -> str:
    """What every submission starts from: the student notebook's code cells (stubs and provided
    cells), each normalised as the recorded sources are."""
    parts = []
    for cell in _starter_cells(lab.student_path):
        statements = _statements(cell)
        parts.append("\n\n".join(ast.unparse(s) for s in statements) if statements else cell)
    return "\n\n".join(parts)


# ---- comparing --------------------------------------------------------------------------------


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


def _filtered(code: str) -> tuple[str, Any]:
    """copydetect's tokenising: the code with names made V/F/O, comments and spaces dropped, and
    the offsets back to the text."""
    from copydetect.utils import filter_code

    return filter_code(code, "code.py", "python")


def _all_filtered(codes: Sequence[str]) -> list[tuple[str, Any]]:
    """`_filtered` for each code (the slow part: pygments), each distinct text once, on the
    machine's cores where a large class makes that worth a fork."""
    distinct = list(dict.fromkeys(codes))
    done: dict[str, tuple[str, Any]] = {}
    workers = min(len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else 1, 4)
    if len(distinct) >= PARALLEL_FROM and workers > 1:
        try:
            context = multiprocessing.get_context("fork")
            with ProcessPoolExecutor(workers, mp_context=context) as pool:
                chunk = max(1, len(distinct) // (4 * workers))
                done = dict(
                    zip(distinct, pool.map(_filtered, distinct, chunksize=chunk), strict=True)
                )
        except (OSError, ValueError, BrokenProcessPool):  # no fork here: in this process
            done = {}
    for code in distinct:
        if code not in done:
            done[code] = _filtered(code)
    return [done[code] for code in codes]


class _Fingerprint:
    """copydetect's fingerprint of one function, the starter code's fingerprints removed."""

    def __init__(self, code: str, filtered: tuple[str, Any], boilerplate: frozenset[int]) -> None:
        from copydetect import CodeFingerprint
        from copydetect.utils import get_token_coverage

        text, offsets = filtered
        fp = CodeFingerprint("code.py", K, WINDOW, filter=False, fp=io.StringIO(text))
        fp.raw_code, fp.offsets = code, offsets
        fp.hashes = {h for h in fp.hashes if h not in boilerplate}
        fp.hash_idx = {h: i for h, i in fp.hash_idx.items() if h not in boilerplate}
        fp.token_coverage = get_token_coverage(fp.hash_idx, K, len(fp.filtered_code))
        self.copydetect = fp
        self.hashes = np.fromiter(fp.hashes, dtype=np.int64, count=len(fp.hashes))


def _boilerplate(starter: str) -> frozenset[int]:
    from copydetect import CodeFingerprint

    if not starter.strip():
        return frozenset()
    fp = CodeFingerprint("starter.py", K, WINDOW, fp=io.StringIO(starter), language="python")
    return frozenset(fp.hashes)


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


def _compare(a: Any, b: Any) -> tuple[int, list[tuple[int, int]], list[tuple[int, int]]]:
    """copydetect's side-by-side comparison: (shared characters of normalised code, the shared
    parts of a's text, of b's) as (start, end) offsets."""
    from copydetect import compare_files

    overlap, _, (slices_a, slices_b) = compare_files(a, b)

    def spans(slices: Any) -> list[tuple[int, int]]:
        if len(slices) == 0 or len(slices[0]) == 0:
            return []
        return [(int(s), int(e)) for s, e in zip(slices[0], slices[1], strict=True)]

    return int(overlap), spans(slices_a), spans(slices_b)


def similar_pairs(
    entries: Sequence[Entry],
    functions: Iterable[str],
    starter: str = "",
    threshold: float = THRESHOLD,
    min_shared: float = MIN_SHARED,
    shown: int = SHOWN,
) -> list[SimilarPair]:
    """The pairs flagged for each function, most rare shared code first; the first `shown` with
    the shared parts of both sides marked (copydetect's comparison of the two)."""
    boilerplate = _boilerplate(starter)
    found: list[tuple[SimilarPair, Any, Any]] = []
    for function in functions:
        have = [e for e in entries if e.code.get(function, "").strip()]
        codes = [e.code[function] for e in have]
        prints = [
            _Fingerprint(c, f, boilerplate)
            for c, f in zip(codes, _all_filtered(codes), strict=True)
        ]
        shared, weighted, sizes = pair_counts([p.hashes for p in prints])
        smaller = np.minimum.outer(sizes, sizes)
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(smaller > 0, shared / smaller, 0.0)
        flagged = np.triu((ratio >= threshold) & (weighted >= min_shared), k=1)
        for i, j in zip(*np.nonzero(flagged), strict=True):
            pair = SimilarPair(
                function=function,
                a=have[i].relative,
                b=have[j].relative,
                a_stem=have[i].stem,
                b_stem=have[j].stem,
                similarity=float(ratio[i, j]),
                a_share=float(shared[i, j] / sizes[i]),
                b_share=float(shared[i, j] / sizes[j]),
                shared=int(shared[i, j]),
                weighted_shared=float(weighted[i, j]),
                a_code=have[i].code[function],
                b_code=have[j].code[function],
            )
            found.append((pair, prints[i].copydetect, prints[j].copydetect))
    found.sort(key=lambda f: (-f[0].weighted_shared * f[0].similarity, f[0].function, f[0].a))
    pairs = []
    for rank, (pair, a, b) in enumerate(found):
        if rank < shown:
            overlap, a_marks, b_marks = _compare(a, b)
            pair = replace(
                pair, shared_chars=overlap, a_marks=tuple(a_marks), b_marks=tuple(b_marks)
            )
        pairs.append(pair)
    return pairs


@dataclass(frozen=True)
class SimilarityRun:
    pairs: list[SimilarPair]
    compared: int  # submissions with recorded code
    without_code: list[str]  # graded before the code was recorded


def check_similarity(
    out: Path,
    lab: Lab,
    threshold: float = THRESHOLD,
    min_shared: float = MIN_SHARED,
    shown: int = SHOWN,
) -> SimilarityRun:
    """Compare a graded folder's submissions and write `similarity.csv` and `similarity.html`
    in it; SimilarityError when it is not a graded folder."""
    entries, without = graded_code(out)
    functions = list(lab.graded_functions)
    pairs = similar_pairs(entries, functions, starter_code(lab), threshold, min_shared, shown)
    write_csv(pairs, out / CSV_NAME)
    page = similarity_html(pairs, functions, len(entries), threshold, min_shared, without, shown)
    write_atomically(out / PAGE_NAME, page)
    return SimilarityRun(pairs, len(entries), without)


def write_csv(pairs: Sequence[SimilarPair], path: Path) -> None:
    """Every flagged pair, ranked as on the page: one row each (`shared_chars` only for those
    the page shows side by side)."""
    text = io.StringIO()
    writer = csv.writer(text, lineterminator="\n")
    writer.writerow(COLUMNS)
    for rank, p in enumerate(pairs, start=1):
        writer.writerow(
            [
                rank,
                p.function,
                p.a,
                p.b,
                f"{p.similarity:.3f}",
                f"{p.a_share:.3f}",
                f"{p.b_share:.3f}",
                p.shared,
                f"{p.weighted_shared:.1f}",
                "" if p.shared_chars is None else p.shared_chars,
                f"{p.a_stem}.html",
                f"{p.b_stem}.html",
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
