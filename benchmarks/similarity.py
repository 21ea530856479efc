"""The similarity check's figures (issue 23, then issue 32: by pair of students, the textbook
discounted).

1. A class of twelve (tests/similarity_corpus.py: each student's own notebook of the corpus's
   implementations) with disguised copies: six whole notebooks copied by six more students
   (renamed and commented, cells reversed, reformatted, padded with dead statements, and
   combinations), two of the twelve with two functions of another's transplanted. The share of
   the planted copies found, and of the independent pairs listed; then the same check without
   the discount (no solution, nothing common) for comparison.
2. The twelve again, three pairs of them writing the textbook (tests/fixtures/similarity/
   textbook: the solution's short functions with other names and comments; train_step in
   another order; with the loss inline): how many of those pairs are listed, with the discount,
   without it, and as the check was before issue 32.
3. A class of 1,000 (each function a variant of one of the corpus's implementations, 20 planted
   copies disguised as above): the graded folder's code recorded from 1,000 notebooks (what the
   batch does per submission), then `similarity` on it: seconds each, and what it listed.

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
from similarity_corpus import (  # noqa: E402
    DISGUISES,
    FUNCTIONS,
    TEXTBOOK_PAIRS,
    TRANSPLANTED,
    disguised,
    disguised_class,
    independent,
    textbook_class,
    variant,
)

from grader.batch.similarity import (  # noqa: E402
    CODE,
    Entry,
    Settings,
    check_similarity,
    graded_sources,
    record_code,
    similar_pairs,
    solution_code,
    starter_code,
)
from grader.model.lab import load_lab  # noqa: E402


def entries_of(students: dict[str, dict[str, str]]) -> list[Entry]:
    return [Entry(s, s, graded_sources(list(c.values()), FUNCTIONS)) for s, c in students.items()]


def pair(a: str, b: str) -> tuple[str, str]:
    return (a, b) if a < b else (b, a)


def listed(comparison, kind: str = "shared code") -> set[tuple[str, str]]:
    return {pair(p.a.relative, p.b.relative) for p in comparison.pairs if p.kind == kind}


def disguised_results(lab) -> None:
    students, copies = disguised_class()
    entries = entries_of(students)
    planted = {pair(c.original, c.copier): c for c in copies}
    independent_pairs = {
        pair(a, b) for a, b in itertools.combinations(students, 2) if pair(a, b) not in planted
    }
    print(
        f"1. a class of {len(students)}: 12 students, 6 whole-notebook copies by 6 more, 2 with "
        f"two functions transplanted; {len(planted)} planted pairs, {len(independent_pairs)} "
        "independent ones"
    )
    runs = {
        "with the discount": similar_pairs(
            entries, FUNCTIONS, starter_code(lab), solution_code(lab)
        ),
        "without (no solution, nothing common)": similar_pairs(
            entries, FUNCTIONS, starter_code(lab), (), Settings(common_min=10**9)
        ),
    }
    for name, comparison in runs.items():
        found = listed(comparison)
        print(
            f"  {name}: copies found {len(found & set(planted))}/{len(planted)}, independent "
            f"pairs listed {len(found & independent_pairs)}/{len(independent_pairs)}, "
            f"'matches the solution' {len(listed(comparison, 'matches the solution'))}"
        )
    comparison = runs["with the discount"]
    by_pair = {pair(p.a.relative, p.b.relative): p for p in comparison.pairs}
    ranks = {pair(p.a.relative, p.b.relative): r for r, p in enumerate(comparison.pairs, 1)}
    for key, copy in planted.items():
        p = by_pair.get(key)
        what = (
            f"rank {ranks[key]}, evidence {p.evidence:.0f} over {len(p.functions)} functions"
            if p
            else "NOT FOUND"
        )
        print(f"    {copy.original} -> {copy.copier} ({copy.how}): {what}")
    top = max((p.evidence for k, p in by_pair.items() if k in independent_pairs), default=0.0)
    low = min((p.evidence for k, p in by_pair.items() if k in planted), default=0.0)
    print(f"  least evidence of a copy found {low:.0f}; most of an independent pair {top:.0f}")


def textbook_results(lab) -> None:
    students = textbook_class()
    entries = entries_of(students)
    textbook = {pair(a, b) for a, b, _ in TEXTBOOK_PAIRS}
    print(
        f"2. the twelve, {len(textbook)} pairs of them writing the textbook: "
        + "; ".join(f"{a} and {b} {', '.join(f)}" for a, b, f in TEXTBOOK_PAIRS)
    )
    runs = {
        "with the discount": similar_pairs(
            entries, FUNCTIONS, starter_code(lab), solution_code(lab)
        ),
        "without the discount": similar_pairs(
            entries, FUNCTIONS, starter_code(lab), (), Settings(common_min=10**9)
        ),
        "as before issue 32 (no discount, one function enough: 20)": similar_pairs(
            entries, FUNCTIONS, starter_code(lab), (), Settings(min_shared=20, common_min=10**9)
        ),
    }
    for name, comparison in runs.items():
        print(
            f"  {name}: textbook pairs listed {len(listed(comparison) & textbook)}/"
            f"{len(textbook)} (any pair listed: {len(listed(comparison))}; 'matches the "
            f"solution': {len(listed(comparison, 'matches the solution'))})"
        )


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
        planted: dict[tuple[str, str], str] = {}
        students, bases = [], []  # each student's code, and which implementation it came from
        for n in range(size):
            if n >= size - 20:  # a copy of an earlier student's code, disguised
                original = rng.randrange(size - 20)
                how = DISGUISES[n % len(DISGUISES)]
                if how == "two functions transplanted":  # into a notebook of their own
                    picked = {f: rng.randrange(len(pools[f])) for f in FUNCTIONS}
                    sources = {f: variant(pools[f][picked[f]], rng) for f in FUNCTIONS}
                    for f in TRANSPLANTED:
                        sources[f] = disguised(how, students[original][f], n)
                        picked[f] = bases[original][f]
                    bases.append(picked)
                else:
                    sources = {f: disguised(how, students[original][f], n) for f in FUNCTIONS}
                    bases.append(bases[original])
                planted[(f"s{original:04d}.ipynb", f"s{n:04d}.ipynb")] = how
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
        rows = len((out / "similarity.csv").read_text().splitlines()) - 1
    own = [p for p in result.pairs if p.kind == "shared code"]
    flagged = {(p.a.relative, p.b.relative) for p in own}
    print(f"3. a class of {size}: code recorded from the notebooks in {recorded:.1f} s")
    print(
        f"  similarity: {compared:.1f} s for {result.compared} submissions x {len(FUNCTIONS)} "
        f"functions; {len(own)} pairs sharing code, "
        f"{len(result.pairs) - len(own)} matching the solution; similarity.csv {rows} rows "
        f"(one a pair); page {page // 1024} KiB"
    )
    found = {key: how for key, how in planted.items() if key in flagged}
    print(f"  planted copies found: {len(found)}/{len(planted)}")
    for how in DISGUISES:
        total = sum(1 for h in planted.values() if h == how)
        print(f"    {how}: {sum(1 for h in found.values() if h == how)}/{total}")
    others = [p for p in own if (p.a.relative, p.b.relative) not in planted]
    base = {f"s{n:04d}.ipynb": b for n, b in enumerate(bases)}

    def same(p) -> bool:  # every function they have alike is two variants of one implementation
        return all(base[p.a.relative][f] == base[p.b.relative][f] for f in p.function_names)

    alike = [p for p in others if same(p)]
    unlike = [p for p in others if not same(p)]
    print(
        f"  other pairs listed: {len(alike)} between two variants of the same implementations "
        f"(the same code with other statements between), {len(unlike)} otherwise"
    )
    for p in itertools.islice(unlike, 3):
        print(f"    e.g. {p.a.relative} {p.b.relative} {p.function_names} {p.evidence:.0f}")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--class-size", type=int, default=1000, help="submissions in the class")
    args = p.parse_args()
    lab = load_lab()
    disguised_results(lab)
    textbook_results(lab)
    class_results(lab, args.class_size)


if __name__ == "__main__":
    main()
