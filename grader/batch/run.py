"""The batch itself: what it is asked (`BatchConfig`), one submission graded from start to meta
(`grade_one`), all of them `jobs` at a time with Ctrl-C stopping cleanly, then the gradebook and the
written answers' outputs (`run_batch`), and what came of it (`BatchSummary`)."""

from __future__ import annotations

import contextlib
import os
import shutil
import sys
import time
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from tqdm import tqdm

from grader.atomic import write_atomically
from grader.batch.answers import graded_answers, write_answer_outputs
from grader.batch.discovery import Submission, page_of
from grader.batch.gradebook import current_reports, left_the_class, write_class, write_gradebook
from grader.batch.overview import write_overview
from grader.batch.resume import (
    Regrade,
    code_digest,
    is_up_to_date,
    start_regrade,
    unfinished_regrade,
    write_meta,
)
from grader.batch.similarity import CODE, record_code
from grader.batch.stamp import CourseContext, stamp_reports
from grader.batch.workers import (
    Workers,
    why_no_report,
    worker_environment,
    worker_report,
    write_fallback_report,
)
from grader.execution.limits import TIMEOUT_MARGIN
from grader.execution.resources import prepare_parent
from grader.execution.zygote import (
    ZYGOTE_VARIABLE,
    running_zygote,
    zygote_can_serve,
    zygote_socket,
)
from grader.model.lab import Lab, load_lab
from grader.model.results import Isolation
from grader.pipeline import GradingConfig
from grader.reports.html import feedback_html

Outcome = Literal["graded", "fallback", "skipped", "interrupted", "failed"]
# A worker command: (submission, json report, markdown feedback, the batch's config) -> argv.
Command = Callable[[Submission, Path, Path, "BatchConfig"], list[str]]


def grade_command(
    submission: Submission, report: Path, feedback: Path, config: BatchConfig
) -> list[str]:
    """The real worker: the `grade` verb in a fresh interpreter, for the batch's lab, isolated
    and bounded as the batch chose."""
    argv = [sys.executable, "-m", "grader", "--lab", config.lab.spec, "grade", str(submission.path)]
    argv += ["--json", str(report), "--feedback", str(feedback)]
    argv += ["--html", str(page_of(report)), "--isolation", config.isolation]
    argv += list(config.worker_options)
    return argv + (["--full"] if config.full else [])


@dataclass(frozen=True)
class BatchConfig:
    out: Path
    jobs: int = 1
    full: bool = False
    force: bool = False
    timeout: float | None = None  # seconds per submission; None: the grader's budget + a margin
    command: Command = grade_command
    progress: bool = True
    isolation: Isolation = "bwrap"  # resolved by the caller (isolation.resolve_isolation)
    anonymous: bool = False  # the answer pages show keys only, no file names
    worker_options: tuple[str, ...] = ()  # what every worker's `grade` gets too (the limits)
    lab: Lab = field(default_factory=load_lab)  # the lab every submission is graded as
    course: CourseContext | None = None  # students, times, late policy (grader/batch/stamp.py)

    def worker_timeout(self) -> float:
        """The notebook's budget, every question's probe time, and a margin."""
        if self.timeout is not None:
            return self.timeout
        return GradingConfig(full=self.full).longest(self.lab) + TIMEOUT_MARGIN


@dataclass
class BatchSummary:
    outcomes: dict[str, Outcome] = field(default_factory=dict)  # submission.relative -> outcome
    interrupted: bool = False
    missing: list[str] = field(default_factory=list)  # submissions left without a report
    notes: list[str] = field(default_factory=list)  # what the TA should know (merged scores, pages)

    def count(self, outcome: Outcome) -> int:
        return sum(1 for o in self.outcomes.values() if o == outcome)


STAGING = ".staging"  # the output folder's subfolder where a submission's new outputs are made


def _install(staged: Path, final: Path) -> None:
    """Move a staged output over the old one in one step (the old one stays until then)."""
    if staged.exists():
        os.replace(staged, final)


def grade_one(submission: Submission, config: BatchConfig, workers: Workers) -> Outcome:
    """Grade one submission in a subprocess and leave its report, feedback, page and meta.

    The new outputs are made in a staging folder and replace the old ones only once all are
    written, one file at a time, the meta last: a run stopped midway (Ctrl-C during `--force`)
    leaves the submission's earlier outputs as they were."""
    out = config.out
    stage = out / STAGING / submission.stem
    shutil.rmtree(stage, ignore_errors=True)
    stage.mkdir(parents=True)
    try:
        report, feedback = submission.output(stage, ".json"), submission.output(stage, ".md")
        log = submission.output(stage, ".log")
        started = time.monotonic()
        argv = config.command(submission, report, feedback, config)
        returncode = workers.run(argv, log, config.worker_timeout())
        if workers.stopping.is_set():
            return "interrupted"
        results = worker_report(report, config.lab) if returncode == 0 else None
        outcome: Outcome = "graded"
        if results is None:
            why = why_no_report(returncode, log, config.worker_timeout())
            seconds = time.monotonic() - started
            status = "timeout" if returncode is None else "grader_error"
            results = write_fallback_report(
                submission, report, feedback, config.lab, status, why, seconds, config.isolation
            )
            outcome = "fallback"
        if outcome == "fallback" or not page_of(report).exists():  # the worker writes it otherwise
            write_atomically(page_of(report), feedback_html(results))
        record_code(submission.path, submission.output(stage, CODE), config.lab)  # (similarity)
        for suffix in (".json", ".md", ".html", ".log", CODE):
            _install(submission.output(stage, suffix), submission.output(out, suffix))
        write_meta(submission, out, config.full, fallback=outcome == "fallback")
        return outcome
    finally:
        shutil.rmtree(stage, ignore_errors=True)


def _outcome_after_stop(future: Future[Outcome]) -> Outcome:
    """A submission's outcome once Ctrl-C stopped the batch: what its grading came to if it had
    finished, else interrupted (stopped midway, or never started)."""
    if not future.done() or future.cancelled():
        return "interrupted"
    try:
        return future.result()
    except OSError:
        return "failed"


def regrade_notes(regrade: Regrade) -> list[str]:
    """What the TA should know of the forced regrade a batch runs."""
    if regrade.resumed:
        return [
            f"carrying on the forced regrade started {regrade.started}: the {len(regrade.done)} "
            f"submissions it had regraded are not graded again, unless changed since (remove "
            f"{regrade.path} to start over)"
        ]
    if regrade.abandoned:
        return [
            f"the forced regrade started {regrade.abandoned} was for other grader code or mode: "
            "this one starts over"
        ]
    return []


def run_batch(submissions: list[Submission], config: BatchConfig) -> BatchSummary:
    """Grade what is not up to date, `config.jobs` at a time; Ctrl-C stops cleanly."""
    config.out.mkdir(parents=True, exist_ok=True)
    write_class(config.out, (sub.relative for sub in submissions))  # the class, as found now
    summary = BatchSummary()
    todo = []
    # Step 1: skip what an earlier batch already graded (same grader, mode and notebook); under
    # --force, what the forced regrade this one carries on had graded before it was stopped.
    regrade = None
    if config.force:
        regrade = start_regrade(config.out, code_digest(config.lab), config.full)
        summary.notes += regrade_notes(regrade)
    elif started := unfinished_regrade(config.out):
        summary.notes.append(
            f"the forced regrade started {started} has not finished: this batch grades only what "
            "is not up to date; the same command with --force carries the regrade on"
        )
    for sub in submissions:
        done = regrade is None or sub.relative in regrade.done
        if done and is_up_to_date(sub, config.out, config.full):
            summary.outcomes[sub.relative] = "skipped"
        else:
            todo.append(sub)
    env = worker_environment()
    env.update(prepare_parent(env))  # the gradings' cgroups (v2: settled once, for every worker)
    stack = contextlib.ExitStack()
    # Kernels forked from a preloaded zygote: the one this process has, else one of the batch's
    # (for the grader's own workers: another command may start no kernel at all).
    graders = config.command is grade_command
    if zygote_can_serve(config.isolation, None) and todo and graders and zygote_socket(env) is None:
        zygote = stack.enter_context(running_zygote(config.lab.preload, env))
        if zygote is not None:
            env[ZYGOTE_VARIABLE] = zygote.socket
    workers = Workers(env, config.lab)
    bar = tqdm(
        total=len(submissions),
        initial=len(submissions) - len(todo),
        unit="nb",
        desc="grading",
        disable=not config.progress,
        file=sys.stderr,
        dynamic_ncols=True,
    )
    # Step 2: the rest in parallel, one subprocess each; a KeyboardInterrupt stops the workers.
    pool = ThreadPoolExecutor(max_workers=max(1, config.jobs), thread_name_prefix="grade")
    futures: dict[Future[Outcome], Submission] = {}
    try:
        for sub in todo:
            futures[pool.submit(grade_one, sub, config, workers)] = sub
        for future in as_completed(futures):
            sub = futures[future]
            try:
                outcome = future.result()
            except OSError as error:  # the output folder itself failed us (full disk, rights)
                bar.write(f"{sub.relative}: cannot write its report: {error}")
                outcome = "failed"
            if outcome == "fallback":
                bar.write(
                    f"{sub.relative}: no report from the grader; wrote one (grader_error, or "
                    "timeout: its message says why)"
                )
            summary.outcomes[sub.relative] = outcome
            if outcome == "graded" and regrade is not None:
                regrade.record(sub.relative)
            bar.update()
    except KeyboardInterrupt:
        summary.interrupted = True
        workers.stop()
        pool.shutdown(wait=True, cancel_futures=True)
    finally:
        pool.shutdown(wait=True)
        bar.close()
        stack.close()
        with contextlib.suppress(OSError):
            (config.out / STAGING).rmdir()  # (empty once every submission's was removed)
    if summary.interrupted:  # what finished as it stopped, and what it never reached
        for future, sub in futures.items():
            if sub.relative not in summary.outcomes:
                summary.outcomes[sub.relative] = _outcome_after_stop(future)
                if summary.outcomes[sub.relative] == "graded" and regrade is not None:
                    regrade.record(sub.relative)
        for sub in todo:  # (stopped before it was even queued)
            summary.outcomes.setdefault(sub.relative, "interrupted")
    elif regrade is not None:
        regrade.finish()  # the next --force starts over
    # Each report named by its folder, with its students, time and late penalty where known.
    summary.notes += stamp_reports(submissions, config.out, config.lab, config.course)
    # Step 3: the gradebook, for whatever has a current report, with the TA's merged scores; the
    # written answers' pages and manual-scores.csv. Neither may cost the batch its reports.
    lab = config.lab
    current, summary.missing = current_reports(submissions, config.out, config.full)
    graded = [(sub.relative, report) for sub, report in current]
    write_gradebook(config.out, graded, lab, summary.notes)
    if gone := left_the_class(config.out):
        summary.notes.append(
            f"left the class (no longer in the input folder): {', '.join(gone)}; "
            "their reports stay in the output folder, out of the gradebook and the pages"
        )
    try:
        answers = graded_answers(graded, lab)
        write_answer_outputs(answers, config.out, config.anonymous, lab, summary.notes)
    except OSError as error:
        summary.notes.append(f"cannot write the written answers' pages: {error}")
    try:
        write_overview(config.out, graded, lab)
    except OSError as error:
        summary.notes.append(f"cannot write the class overview: {error}")
    return summary
