"""`python -m grader grade NOTEBOOK`: grade one submission, print a score table, write reports."""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
from pathlib import Path

from grader.execution import limits
from grader.execution.home import cache_root
from grader.execution.isolation import (
    ISOLATION_CHOICES,
    IsolationUnavailable,
    no_isolation_warning,
)
from grader.model.lab import Lab, load_lab
from grader.model.results import GradingResults
from grader.pipeline import DEFAULT_SEED, GradingConfig, grade_notebook, handed_over
from grader.reports.render import feedback_markdown, score_table

UNITS = {"": 1, "K": 2**10, "M": 2**20, "G": 2**30, "T": 2**40}


def _bytes(text: str, least: int, what: str) -> int:
    """A size: bytes (the contract's unit), or a number with a binary unit (`4GiB`, `512M`);
    0 means no limit, and a size below `least` is a unit mistake."""
    match = re.fullmatch(r"\s*(\d+(?:\.\d+)?)\s*(?:([KMGT])(?:i?B)?|B)?\s*", text, re.IGNORECASE)
    if match is None:
        raise argparse.ArgumentTypeError(f"{text!r} is not a size: give bytes, or e.g. 4GiB")
    number, unit = match.groups()
    size = int(float(number) * UNITS[(unit or "").upper()])
    if 0 < size < least:
        raise argparse.ArgumentTypeError(
            f"{text} bytes is too little for {what}: the limit is in bytes (1GiB is "
            f"{2**30}); 0 for no limit"
        )
    return size


def memory_bytes(text: str) -> int:
    """`--memory-limit`'s value (see `_bytes`)."""
    return _bytes(text, limits.MIN_MEMORY_LIMIT, "a kernel")


def disk_bytes(text: str) -> int:
    """`--disk-limit`'s value (see `_bytes`)."""
    return _bytes(text, limits.MIN_DISK_LIMIT, "a notebook's folder")


def _count(kind: type) -> object:
    def parse(text: str) -> object:
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
        if value < 0:
            raise argparse.ArgumentTypeError(f"{text} is negative; 0 for no limit")
        return value

    return parse


# What bounds everything a notebook starts, together: (option, parse, default, metavar, help).
LIMITS = (
    (
        "--memory-limit",
        memory_bytes,
        limits.MEMORY_LIMIT,
        "BYTES",
        "the memory of everything the notebook starts, together (page cache and tmpfs included, "
        f"no swap), in bytes or with a unit (512MiB, 4GiB) [{limits.MEMORY_LIMIT // 2**30}GiB]",
    ),
    (
        "--max-processes",
        _count(int),
        limits.MAX_PROCESSES,
        "N",
        f"processes (and threads) the notebook may run at once [{limits.MAX_PROCESSES}]",
    ),
    (
        "--cpus",
        _count(float),
        limits.CPUS,
        "N",
        f"CPUs' worth of time for everything the notebook starts [{limits.CPUS:g}]",
    ),
    (
        "--disk-limit",
        disk_bytes,
        limits.DISK_LIMIT,
        "BYTES",
        "what the notebook's folder may hold (and /tmp and /dev/shm each), in bytes or with a "
        f"unit [{limits.DISK_LIMIT // 2**30}GiB]",
    ),
)
LIMIT_OPTIONS = tuple(option[2:].replace("-", "_") for option, *_ in LIMITS)  # args' names


def add_limit_options(p: argparse.ArgumentParser) -> None:
    """The options bounding what a notebook's processes use together (grade and batch); 0 turns
    one off."""
    for option, parse, default, metavar, text in LIMITS:
        p.add_argument(
            option, type=parse, default=default, metavar=metavar, help=f"{text}; 0: no limit"
        )


def limit_arguments(args: argparse.Namespace) -> list[str]:
    """The limit options as given, for a worker's `grade` command line."""
    given = []
    for name in LIMIT_OPTIONS:
        value = getattr(args, name)
        given += [
            f"--{name.replace('_', '-')}",
            f"{value:g}" if isinstance(value, float) else str(value),
        ]
    return given


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m grader grade", description=__doc__)
    p.add_argument("notebook", type=Path, help="the submission (.ipynb)")
    p.add_argument("--json", type=Path, help="write the JSON report here")
    p.add_argument("--gradescope", type=Path, help="write Gradescope's results.json here")
    p.add_argument("--feedback", type=Path, help="write the student's Markdown feedback here")
    p.add_argument("--html", type=Path, help="write the student's feedback page (HTML) here")
    p.add_argument("--full", action="store_true", help="run as a student would (videos, training)")
    p.add_argument("--fail-under", type=float, metavar="SCORE", help="exit 1 below this score")
    p.add_argument(
        "--cell-timeout",
        type=float,
        help=f"seconds per cell [{limits.CELL_TIMEOUT:g}; {limits.FULL_CELL_TIMEOUT:g} with --full]",
    )
    p.add_argument(
        "--budget",
        type=float,
        help=f"seconds for the notebook's cells [{limits.BUDGET:g}; {limits.FULL_BUDGET:g} "
        "with --full]",
    )
    add_limit_options(p)
    p.add_argument("--run-as", metavar="USER", help="run the student's kernel as USER (root only)")
    p.add_argument(
        "--isolation",
        choices=ISOLATION_CHOICES,
        default=limits.ISOLATION,
        help=limits.ISOLATION_HELP,
    )
    p.add_argument("--seed", type=int, default=DEFAULT_SEED, help="seed of the grader's inputs")
    return p


def _gradescope(results: GradingResults) -> str:
    # (imported only when asked for, as the HTML's renderer: not before every kernel's start)
    from grader.gradescope.results import gradescope_results

    return json.dumps(gradescope_results(results), indent=2)


def _html(results: GradingResults) -> str:
    from grader.reports.html import feedback_html  # markdown-it: 0.06 s, only for --html

    return feedback_html(results)


def write_reports(results: GradingResults, args: argparse.Namespace) -> None:
    writes = {
        args.json: lambda: json.dumps(results.to_dict(), indent=2),
        args.gradescope: lambda: _gradescope(results),
        args.feedback: lambda: feedback_markdown(results),
        args.html: lambda: _html(results),
    }
    for path, render in writes.items():
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(
                render() + ("" if path in (args.feedback, args.html) else "\n"), encoding="utf-8"
            )


def main(argv: list[str] | None = None, lab: Lab | None = None) -> int:
    # One thread a pool unless the TA says otherwise, as a batch's workers have (limits): before
    # torch is imported here (two threads spun through the judges' tiny tensors), and the kernel
    # keeps them, so one notebook runs alike in `grade` and in a batch.
    os.environ.update(limits.with_one_thread(dict(os.environ)))
    lab = lab or load_lab()
    args = parser().parse_args(argv)
    if not args.notebook.exists():
        print(f"grade: no such file: {args.notebook}", file=sys.stderr)
        return 2
    config = GradingConfig(
        isolation=args.isolation,
        full=args.full,
        cell_timeout=args.cell_timeout,
        budget=args.budget,
        memory_limit=args.memory_limit or None,
        max_processes=args.max_processes or None,
        cpus=args.cpus or None,
        disk_limit=args.disk_limit or None,
        run_as=args.run_as,
        seed=args.seed,
        **handed_over(os.environ),  # a batch's zygote and cgroup parent: read here, once
        kernel_cache=cache_root(os.environ),  # the kernels' warm home (execution/home.py)
    )
    try:  # resolved once, here: the grading uses it as it is
        config, note = config.resolved()
    except (IsolationUnavailable, KeyError) as error:
        print(f"grade: {str(error).strip(chr(39))}", file=sys.stderr)
        return 2
    if config.isolation == "none":
        print(f"grade: {no_isolation_warning(note)}", file=sys.stderr)
    results = grade_notebook(args.notebook, config, lab)
    try:
        write_reports(results, args)
    except OSError as error:
        print(f"grade: cannot write the report: {error}", file=sys.stderr)
        return 2
    print(score_table(results))
    if args.fail_under is not None and results.score < args.fail_under:
        print(f"score {results.score:g} is below --fail-under {args.fail_under:g}", file=sys.stderr)
        return 1
    return 0
