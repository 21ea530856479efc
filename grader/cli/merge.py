"""`python -m grader merge OUT [--status]`: join the shards that `batch --shard K/N` wrote under
OUT (`OUT/shard-K-of-N/`) into what one `batch` writes in OUT: every submission's report, feedback
and page, `gradebook.csv` (with the TA's merged scores re-applied), the written answers' pages and
`manual-scores.csv`. Nothing changes when a shard is missing or has not finished, or when two
shards graded one submission differently: each problem is named (exit 1). `--status` only prints
each shard's progress, for a TA watching an array of tasks."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from grader.batch import (
    GRADEBOOK,
    graded_answers,
    graded_folder,
    left_the_class,
    write_answer_outputs,
    write_class,
    write_gradebook,
)
from grader.batch.overview import write_overview
from grader.batch.shards import ShardError, merge_shards, progress, shard_states
from grader.model.lab import Lab, load_lab

EXIT_MISFIT, EXIT_USAGE = 1, 2


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m grader merge", description=__doc__)
    p.add_argument(
        "out", type=Path, metavar="OUT", help="the folder every `batch --shard` wrote to"
    )
    p.add_argument(
        "--status",
        action="store_true",
        help="only print how many submissions each shard has graded, of those it owns",
    )
    return p


def main(argv: list[str] | None = None, lab: Lab | None = None) -> int:
    lab = lab or load_lab()
    try:
        args = parser().parse_args(argv)
    except SystemExit as stop:
        return EXIT_USAGE if stop.code else 0
    out: Path = args.out
    if not out.is_dir():
        print(f"merge: no such folder: {out}", file=sys.stderr)
        return EXIT_USAGE
    try:
        if args.status:
            lines = progress(out)
            print("\n".join(lines) if lines else f"merge: no shard-K-of-N folders in {out}")
            return 0 if lines else EXIT_USAGE
        anonymous = any(state.anonymous for state in shard_states(out))
        merged = merge_shards(out)
    except ShardError as error:
        for problem in str(error).split("; "):
            print(f"merge: {problem}", file=sys.stderr)
        return EXIT_MISFIT
    notes: list[str] = []
    write_class(out, merged)  # the class is what the shards owned
    graded = [(relative, report) for relative, report in graded_folder(out) if relative in merged]
    if gone := left_the_class(out):
        notes.append(f"left the class (no shard owns them): {', '.join(gone)}; their reports stay")
    write_gradebook(out, graded, lab, notes)
    try:
        write_answer_outputs(graded_answers(graded, lab), out, anonymous, lab, notes)
    except OSError as error:
        notes.append(f"cannot write the written answers' pages: {error}")
    try:
        write_overview(out, graded, lab)
    except OSError as error:
        notes.append(f"cannot write the class overview: {error}")
    for note in notes:
        print(f"merge: {note}", file=sys.stderr)
    count = len(shard_states(out))
    print(
        f"merged {count} shards: {len(graded)} submissions; gradebook: {out / GRADEBOOK}; "
        f"class overview: {out / 'index.html'}"
    )
    return 0
