"""`python -m grader batch DIR_OR_GLOB --out DIR`: grade many submissions in parallel, one report,
feedback page and HTML page each, plus `gradebook.csv`, the written answers' reading pages
(`answers/index.html`) and `manual-scores.csv` for the TA's scores. Already graded submissions are
skipped."""

from __future__ import annotations

import argparse
import os
import sys
from dataclasses import replace
from pathlib import Path

from grader.batch import (
    GRADEBOOK,
    TIMEOUT_MARGIN,
    BatchConfig,
    BatchSummary,
    available_cores,
    discover,
    run_batch,
)
from grader.batch.shards import K8S_INDEX, SLURM_COUNT, SLURM_ID, ShardError, shard_of, write_record
from grader.batch.similarity import MIN_SHARED, SHOWN, THRESHOLD, record_missing_code
from grader.batch.stamp import CourseContext
from grader.cli.grade import add_limit_options, limit_arguments
from grader.cli.similarity import run as run_similarity
from grader.course import CourseError, load_course
from grader.course.gradescope_export import prepare_input
from grader.execution import limits
from grader.execution.isolation import (
    ISOLATION_CHOICES,
    IsolationUnavailable,
    no_isolation_warning,
    resolve_isolation,
)
from grader.model.lab import Lab, load_lab

EXIT_INTERRUPTED = 130


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m grader batch", description=__doc__)
    p.add_argument(
        "target",
        metavar="DIR_OR_GLOB_OR_ZIP",
        help="a folder (every *.ipynb under it), a quoted glob, or a Gradescope 'Export "
        "Submissions' folder or zip (students and times from its submission_metadata.yml)",
    )
    p.add_argument(
        "--out",
        type=Path,
        required=True,
        metavar="DIR",
        help="the folder for reports and gradebook",
    )
    p.add_argument(
        "-j",
        "--jobs",
        type=int,
        metavar="N",
        default=available_cores(),
        help=f"submissions graded at once [{available_cores()}: the number of cores]",
    )
    p.add_argument("--full", action="store_true", help="run as a student would (videos, training)")
    p.add_argument("--force", action="store_true", help="re-grade submissions already graded")
    p.add_argument(
        "--timeout",
        type=float,
        metavar="SECONDS",
        help="seconds before one submission's grader is stopped "
        f"[its own time budget and probes' time + {TIMEOUT_MARGIN:g}]",
    )
    p.add_argument(
        "--anonymous",
        action="store_true",
        help="the written answers' pages show each submission's key only, not its file name",
    )
    p.add_argument(
        "--isolation",
        choices=ISOLATION_CHOICES,
        default=limits.ISOLATION,
        help=limits.ISOLATION_HELP,
    )
    p.add_argument(
        "--shard",
        metavar="K/N",
        help="grade only the K-th (from 0) of N stable, disjoint parts of the class, into "
        "OUT/shard-K-of-N/ (then `merge OUT`); /N, or no --shard in a Slurm array task, takes K "
        f"from {SLURM_ID} (or {K8S_INDEX}) and N from {SLURM_COUNT}",
    )
    p.add_argument(
        "--course",
        type=Path,
        metavar="course.toml",
        help="apply the course's late policy (due date, grace, penalty, extensions; "
        "docs/ta-guide.md): each report gains `student` and `late`, the gradebook "
        "submitted_at, late_days, penalty and final",
    )
    p.add_argument(
        "--submitted-from-mtime",
        action="store_true",
        help="where neither the export nor the course's manifest gives a submission's time, take "
        "its file's modification time (said so in every report); never done without this flag",
    )
    p.add_argument(
        "--similarity",
        action="store_true",
        help="after grading, compare the submissions' graded functions pair by pair: "
        "OUT/similarity.html and similarity.csv (with --shard: run `similarity OUT` after merge)",
    )
    add_limit_options(p)  # each submission's, as `grade` takes them
    return p


def interrupted_message(summary: BatchSummary) -> str:
    """What Ctrl-C left: how many submissions this run did not grade, and how many of them
    still have an earlier report (a --force regrade's, kept as it was)."""
    stopped = [f for f, outcome in summary.outcomes.items() if outcome == "interrupted"]
    kept = len(set(stopped) - set(summary.missing))
    earlier = f" ({kept} of them keep their earlier report)" if kept else ""
    return (
        f"interrupted; {len(stopped)} submission{'s' * (len(stopped) != 1)} not graded"
        f"{earlier}; run the same command again to grade them"
    )


def main(argv: list[str] | None = None, lab: Lab | None = None) -> int:
    lab = lab or load_lab()
    args = parser().parse_args(argv)
    if args.jobs < 1:
        print("batch: -j must be at least 1", file=sys.stderr)
        return 2
    try:
        shard = shard_of(args.shard, os.environ)
    except ShardError as error:
        print(f"batch: {error}", file=sys.stderr)
        return 2
    try:  # a Gradescope export (a zip is extracted under --out), the course's policy
        prepared = prepare_input(args.target, args.out)
        policy = load_course(args.course) if args.course is not None else None
    except CourseError as error:
        print(f"batch: {error}", file=sys.stderr)
        return 2
    course = CourseContext(policy, prepared.export, args.submitted_from_mtime)
    submissions = discover(prepared.target)
    if not submissions:
        print(f"batch: no notebooks found in {args.target}", file=sys.stderr)
        return 2
    out = args.out
    # the export's folders are checked against the whole class, not this task's part of it
    course = replace(course, whole_class=tuple(s.relative for s in submissions))
    if shard is not None:  # this task's part of the class, in a folder of its own
        submissions = [s for s in submissions if shard.owns(s)]
        out = shard.folder(args.out)
        out.mkdir(parents=True, exist_ok=True)
        write_record(shard, args.out, submissions, finished=False, anonymous=args.anonymous)
    try:  # chosen once here, so that every submission of the batch is isolated alike
        isolation, _, note = resolve_isolation(args.isolation, None)
    except IsolationUnavailable as error:
        print(f"batch: {error}", file=sys.stderr)
        return 2
    if isolation == "none":
        print(f"batch: {no_isolation_warning(note)}", file=sys.stderr)
    config = BatchConfig(
        out=out,
        jobs=args.jobs,
        full=args.full,
        force=args.force,
        timeout=args.timeout,
        isolation=isolation,
        anonymous=args.anonymous,
        worker_options=tuple(limit_arguments(args)),
        lab=lab,
        course=course,
    )
    summary = run_batch(submissions, config)
    part = f" (shard {shard} of the class)" if shard is not None else ""
    stopped = summary.count("interrupted")
    print(
        f"{len(submissions)} submissions{part}: {summary.count('graded')} graded, "
        f"{summary.count('skipped')} already up to date, "
        f"{summary.count('fallback')} without a report from the grader (see their .log); "
        + (f"{stopped} not graded (interrupted); " if summary.interrupted else "")
        + f"gradebook: {out / GRADEBOOK}; class overview: {out / 'index.html'}; "
        f"written answers: {out / 'answers' / 'index.html'}"
    )
    if shard is not None and not summary.interrupted:
        write_record(shard, args.out, submissions, finished=True, anonymous=args.anonymous)
        print(f"batch: when every shard has finished, `python -m grader merge {args.out}`")
    if args.similarity and not summary.interrupted:
        record_missing_code(submissions, out, lab)  # those graded before the code was recorded
        if shard is not None:
            print(
                "batch: --similarity compares the whole class: after `merge`, run "
                f"`python -m grader similarity {args.out}"
                + (" --anonymous`" if args.anonymous else "`")
            )
        else:
            run_similarity(out, lab, THRESHOLD, MIN_SHARED, SHOWN, args.anonymous)
    for note in summary.notes:
        print(f"batch: {note}", file=sys.stderr)
    if summary.interrupted:
        print(f"batch: {interrupted_message(summary)}", file=sys.stderr)
        return EXIT_INTERRUPTED
    if summary.missing:
        print(f"batch: no report for {', '.join(summary.missing)}", file=sys.stderr)
        return 1
    return 0
