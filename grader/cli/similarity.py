"""`python -m grader similarity GRADED_DIR`: the similarity check on an already graded class (what
`batch --similarity` runs): for each graded function, the pairs of submissions whose code is more
alike than independent work usually is, in `similarity.html` (side by side, the shared parts
marked) and `similarity.csv`. Similarity is a reason to look, not a verdict."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from grader.batch.similarity import (
    CSV_NAME,
    MIN_SHARED,
    PAGE_NAME,
    SHOWN,
    THRESHOLD,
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
        help="flag a pair when this share (0 to 1) of the smaller function's fingerprints is "
        f"found in the other [{THRESHOLD:g}]",
    )
    p.add_argument(
        "--min-shared",
        type=float,
        default=MIN_SHARED,
        metavar="N",
        help="and when their shared fingerprints, each weighted down by how much of the class has "
        f"it, reach N: short functions everyone writes alike stay below [{MIN_SHARED:g}]",
    )
    p.add_argument(
        "--shown",
        type=int,
        default=SHOWN,
        metavar="N",
        help=f"pairs shown side by side on the page; the CSV lists every flagged pair [{SHOWN}]",
    )
    return p


def run(out: Path, lab: Lab, threshold: float, min_shared: float, shown: int) -> int:
    """Run the check on `out` and say what it found; 2 when `out` is not a graded folder."""
    started = time.monotonic()
    try:
        result = check_similarity(out, lab, threshold, min_shared, shown)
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
    print(
        f"similarity: {result.compared} submissions compared, {len(result.pairs)} pairs flagged "
        f"in {time.monotonic() - started:.1f} s; {out / PAGE_NAME}, {out / CSV_NAME} "
        "(a reason to look, not a verdict)"
    )
    return 0


def main(argv: list[str] | None = None, lab: Lab | None = None) -> int:
    lab = lab or load_lab()
    args = parser().parse_args(argv)
    if not 0 < args.threshold <= 1:
        print("similarity: --threshold is a share: above 0, at most 1", file=sys.stderr)
        return USAGE_ERROR
    if args.min_shared < 0 or args.shown < 0:
        print("similarity: --min-shared and --shown cannot be negative", file=sys.stderr)
        return USAGE_ERROR
    return run(args.graded, lab, args.threshold, args.min_shared, args.shown)
