"""Issue 23's figures for the similarity check.

1. The corpus (tests/fixtures/similarity): for each graded function, the independent
   implementations and a disguised copy of each (names renamed, comments and blank lines added,
   cells reversed), compared at the default threshold: copies found, false flags among the
   independent pairs.
2. A class of 1,000 (each function a variant of one of the corpus's implementations, 20 planted
   whole-notebook copies): the graded folder's code recorded from 1,000 notebooks (what the batch
   does per submission), then `similarity` on it: seconds each, and what it flagged.

    .venv/bin/python benchmarks/similarity.py [--class-size 1000]
"""

from __future__ import annotations

import argparse
import itertools
import json
import random
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

import nbformat  # noqa: E402
from similarity_corpus import FUNCTIONS, copy_of, independent, split_cells, variant  # noqa: E402

from grader.batch.similarity import (  # noqa: E402
    CODE,
    Entry,
    check_similarity,
    graded_sources,
    record_code,
    similar_pairs,
    starter_code,
)
from grader.model.lab import load_lab  # noqa: E402


def corpus_results(lab) -> None:
    starter = starter_code(lab)
    print("corpus: function, independent, copies found, false flags among independent pairs")
    total_found = total_copies = total_false = 0
    for function in FUNCTIONS:
        students = independent(function)
        entries = [Entry(s, s, graded_sources([c], FUNCTIONS)) for s, c in students.items()]
        entries += [
            Entry(f"{s}-copy", f"{s}-copy", graded_sources(split_cells(copy_of(c)), FUNCTIONS))
            for s, c in students.items()
        ]
        pairs = similar_pairs(entries, [function], starter)
        found = {p.a for p in pairs if p.b == f"{p.a}-copy"}
        false = [p for p in pairs if not p.a.endswith("-copy") and not p.b.endswith("-copy")]
        total_found, total_copies = total_found + len(found), total_copies + len(students)
        total_false += len(false)
        missed = sorted(set(students) - found)
        print(
            f"  {function:14s} {len(students):3d} {len(found):3d}/{len(students)} "
            f"{len(false):3d}   not found: {', '.join(missed) or '-'}"
        )
    print(f"  all: {total_found}/{total_copies} copies found, {total_false} false flags")


def notebook_with(student_nb, sources: dict[str, str]):
    """The student notebook with each stub's cell replaced by the student's code."""
    nb = nbformat.from_dict(json.loads(json.dumps(student_nb)))
    for cell in nb.cells:
        if cell.cell_type != "code":
            continue
        named = [f for f in FUNCTIONS if f"def {f}(" in cell.source]
        if named:
            cell.source = "\n\n".join(sources[f] for f in named)
    return nb


def class_results(lab, size: int) -> None:
    rng = random.Random(23)
    pools = {f: list(independent(f).values()) for f in FUNCTIONS}
    student_nb = nbformat.read(lab.student_path, as_version=4)
    with tempfile.TemporaryDirectory() as tmp:
        notebooks, out = Path(tmp) / "class", Path(tmp) / "graded"
        notebooks.mkdir()
        out.mkdir()
        planted = set()
        students, bases = [], []  # each student's code, and which implementation it came from
        for n in range(size):
            if n >= size - 20:  # a copy of an earlier student's notebook, disguised
                original = rng.randrange(size - 20)
                sources = {f: copy_of(students[original][f], f"c{n}") for f in FUNCTIONS}
                planted.add((f"s{original:04d}.ipynb", f"s{n:04d}.ipynb"))
                bases.append(bases[original])
            else:
                picked = {f: rng.randrange(len(pools[f])) for f in FUNCTIONS}
                sources = {f: variant(pools[f][picked[f]], rng) for f in FUNCTIONS}
                bases.append(picked)
            students.append(sources)
            nbformat.write(notebook_with(student_nb, sources), notebooks / f"s{n:04d}.ipynb")
        started = time.monotonic()
        for n in range(size):
            stem = f"s{n:04d}"
            record_code(notebooks / f"{stem}.ipynb", out / f"{stem}{CODE}", lab)
            (out / f"{stem}.meta.json").write_text(json.dumps({"source": f"{stem}.ipynb"}))
        recorded = time.monotonic() - started
        started = time.monotonic()
        result = check_similarity(out, lab)
        compared = time.monotonic() - started
        page = (out / "similarity.html").stat().st_size
    flagged = {(p.a, p.b) for p in result.pairs}
    by_function = {f: sum(1 for p in result.pairs if p.function == f) for f in FUNCTIONS}
    found = sum(1 for pair in planted if pair in flagged)
    print(f"class of {size}: code recorded from the notebooks in {recorded:.1f} s")
    print(
        f"  similarity: {compared:.1f} s for {result.compared} submissions x {len(FUNCTIONS)} "
        f"functions; {len(result.pairs)} pairs flagged ({by_function}); page {page // 1024} KiB"
    )
    print(f"  planted copies found (flagged in at least one function): {found}/{len(planted)}")
    others = [p for p in result.pairs if (p.a, p.b) not in planted]
    base = {f"s{n:04d}.ipynb": b for n, b in enumerate(bases)}
    alike = [p for p in others if base[p.a][p.function] == base[p.b][p.function]]
    unlike = [p for p in others if base[p.a][p.function] != base[p.b][p.function]]
    print(
        f"  other pairs flagged: {len(alike)} between two variants of one implementation "
        f"(the same code, padded differently), {len(unlike)} between different implementations"
    )
    for p in itertools.islice(unlike, 3):
        print(f"    e.g. {p.function} {p.a} {p.b} {p.similarity:.2f} {p.weighted_shared:.0f}")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--class-size", type=int, default=1000, help="submissions in the class")
    args = p.parse_args()
    lab = load_lab()
    corpus_results(lab)
    class_results(lab, args.class_size)


if __name__ == "__main__":
    main()
