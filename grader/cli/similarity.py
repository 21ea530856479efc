"""`python -m grader similarity GRADED_DIR`: the similarity check on an already graded class (what
`batch --similarity` runs): the pairs of students whose code is more alike than independent work
usually is, one a pair with the functions they share, ranked by the evidence summed over them
(the starter code, the solution's and what much of the class wrote not counted), in
`similarity.html` (each student's own code side by side, the shared parts marked) and
`similarity.csv`. Similarity is a reason to look, not a verdict."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from grader.batch.similarity import (
    COMMON_SHARE,
    CSV_NAME,
    MIN_SHARED,
    PAGE_NAME,
    SHOWN,
    THRESHOLD,
    Settings,
    SimilarityError,
    check_similarity,
)
from grader.model.lab import Lab, load_lab

USAGE_ERROR = 2


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m grader similarity", description=__doc__)
    p.add_argument("graded", type=Path, metavar="GRADED_DIR", help="a batch's output folder")
    p.add_argument(
        "--threshold",
        type=float,
        default=THRESHOLD,
        metavar="SHARE",
        help="a function counts for a pair when this share (0 to 1) of the smaller side's "
        f"counted fingerprints is found in the other [{THRESHOLD:g}]",
    )
    p.add_argument(
        "--min-shared",
        type=float,
        default=MIN_SHARED,
        metavar="N",
        help="list a pair when the fingerprints it shares, each weighted down by how much of the "
        "class has it, summed over its functions, reach N: one short function written alike (the "
        f"textbook's) stays below [{MIN_SHARED:g}]",
    )
    p.add_argument(
        "--common-share",
        type=float,
        default=COMMON_SHARE,
        metavar="SHARE",
        help="code that more than this share (0 to 1) of the class wrote is not evidence "
        f"between two of them [{COMMON_SHARE:g}]",
    )
    p.add_argument(
        "--shown",
        type=int,
        default=SHOWN,
        metavar="N",
        help="pairs of each list shown side by side on the page; the CSV lists every pair "
        f"[{SHOWN}]",
    )
    p.add_argument(
        "--anonymous",
        action="store_true",
        help="name no student and no file on the page and in the CSV, only their keys (the "
        "keys of the answer pages and manual-scores.csv)",
    )
    return p


def run(
    out: Path,
    lab: Lab,
    threshold: float,
    min_shared: float,
    shown: int,
    anonymous: bool = False,
    common_share: float = COMMON_SHARE,
) -> int:
    """Run the check on `out` and say what it found; 2 when `out` is not a graded folder."""
    started = time.monotonic()
    settings = Settings(threshold, min_shared, shown, common_share=common_share)
    try:
        result = check_similarity(out, lab, settings, anonymous)
    except SimilarityError as error:
        print(f"similarity: {error}", file=sys.stderr)
        return USAGE_ERROR
    if result.without_code:
        print(
            f"similarity: {len(result.without_code)} submissions were graded before their code "
            "was recorded and are not compared: run `batch ... --similarity` on the class again "
            "(it records their code without grading them again)",
            file=sys.stderr,
        )
    shared = sum(1 for p in result.pairs if p.kind == "shared code")
    print(
        f"similarity: {result.compared} submissions compared, {shared} pairs sharing code of "
        f"their own, {len(result.pairs) - shared} matching the solution, in "
        f"{time.monotonic() - started:.1f} s; {out / PAGE_NAME}, {out / CSV_NAME} "
        "(a reason to look, not a verdict)"
    )
    return 0


def main(argv: list[str] | None = None, lab: Lab | None = None) -> int:
    lab = lab or load_lab()
    args = parser().parse_args(argv)
    if not 0 < args.threshold <= 1 or not 0 < args.common_share <= 1:
        print(
            "similarity: --threshold and --common-share are shares: above 0, at most 1",
            file=sys.stderr,
        )
        return USAGE_ERROR
    if args.min_shared < 0 or args.shown < 0:
        print("similarity: --min-shared and --shown cannot be negative", file=sys.stderr)
        return USAGE_ERROR
    return run(
        args.graded,
        lab,
        args.threshold,
        args.min_shared,
        args.shown,
        args.anonymous,
        args.common_share,
    )
