"""Grade many submissions: each in its own `python -m grader grade` process, N at a time.

Those processes are forked from a `multiprocessing` forkserver that has imported the grader, torch
and gymnasium once: the same as starting `python -m grader grade` afresh, without 1.6 CPU seconds
of start-up per submission (a quarter of its CPU on this 2-core machine). A worker command of this
interpreter (`-m MODULE ...` or `-c CODE ...`) is forked so; any other runs as a plain subprocess.

A grader that crashes, hangs or is killed costs only its own submission, which still gets a report
(every question at 0, `execution.status` "kernel_died"). Beside each report a small `.meta.json`
records the grader version, the mode and the notebook's sha256: a later batch skips submissions
whose meta still matches, except those whose report the batch had to write itself (tried again).
The meta is written last, so a run cut short never looks finished.

After grading, the batch writes `gradebook.csv` (re-applying the TA's last merged scores of the
written answers, `manual-scores.merged.csv`), the written answers' reading pages (`answers/`) and,
when it is missing, `manual-scores.csv`; a TA's existing one only gains rows for new submissions.
"""

from __future__ import annotations

import csv
import glob
import hashlib
import json
import multiprocessing
import os
import re
import runpy
import signal
import subprocess
import sys
import threading
import time
import unicodedata
from collections.abc import Callable, Iterable
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from tqdm import tqdm

from grader import __version__
from grader.answers import manual, pages
from grader.answers.declared import AnswerSpec, solution_answers
from grader.atomic import replacing, write_atomically
from grader.model.lab import load_lab
from grader.model.results import GradingResults, Isolation
from grader.pipeline import GradingConfig, not_graded
from grader.reference.solution import solution_path
from grader.reports.html import feedback_html
from grader.reports.render import feedback_markdown

Outcome = Literal["graded", "fallback", "skipped", "interrupted", "failed"]
GRADEBOOK = "gradebook.csv"
TIMEOUT_MARGIN = 300.0  # seconds a grader gets beyond its own budget before the batch stops it
STOP_GRACE = 5.0  # seconds a stopped worker gets before it is killed
FORKSERVER_LOST = 255  # multiprocessing's exit status of a forked worker whose status it lost
# What a forked grader would otherwise import itself, once per submission.
PRELOAD = [
    "grader.batch",  # where the worker's function lives: each fork would import it to find it
    "grader.cli.grade",
    "grader.reports.html",
    "torch",  # (not torch._dynamo: only optimisers need it, and the grader's process runs none)
    "gymnasium",
    "grader.execution.warm",  # last: the caches every grading fills alike (the lab's questions)
]


@dataclass(frozen=True)
class Submission:
    path: Path  # the notebook, absolute
    relative: str  # its path relative to the input folder, posix style: the gradebook's "file"
    stem: str  # the name of its outputs in the output folder, safe and unique

    def output(self, out: Path, suffix: str) -> Path:
        return out / f"{self.stem}{suffix}"


# A worker command: (submission, json report, markdown feedback, full, isolation) -> argv.
Command = Callable[[Submission, Path, Path, bool, Isolation], list[str]]


def page_of(report: Path) -> Path:
    """The feedback page beside a report: `<stem>.json` -> `<stem>.html`."""
    return report.with_suffix(".html")


def grade_command(
    submission: Submission, report: Path, feedback: Path, full: bool, isolation: Isolation
) -> list[str]:
    """The real worker: the `grade` verb in a fresh interpreter, isolated as the batch chose."""
    argv = [sys.executable, "-m", "grader", "grade", str(submission.path)]
    argv += ["--json", str(report), "--feedback", str(feedback)]
    argv += ["--html", str(page_of(report)), "--isolation", isolation]
    return argv + (["--full"] if full else [])


@dataclass(frozen=True)
class BatchConfig:
    out: Path
    jobs: int = 1
    full: bool = False
    force: bool = False
    timeout: float | None = None  # seconds per submission; None: the grader's budget + a margin
    command: Command = grade_command
    progress: bool = True
    isolation: Isolation = "bwrap"  # resolved by the caller (sandbox.resolve_isolation)
    anonymous: bool = False  # the answer pages show keys only, no file names

    def worker_timeout(self) -> float:
        """The notebook's budget, every question's probe time, and a margin."""
        if self.timeout is not None:
            return self.timeout
        return GradingConfig(full=self.full).longest() + TIMEOUT_MARGIN


@dataclass
class BatchSummary:
    outcomes: dict[str, Outcome] = field(default_factory=dict)  # submission.relative -> outcome
    interrupted: bool = False
    missing: list[str] = field(default_factory=list)  # submissions left without a report
    notes: list[str] = field(default_factory=list)  # what the TA should know (merged scores, pages)

    def count(self, outcome: Outcome) -> int:
        return sum(1 for o in self.outcomes.values() if o == outcome)


# ---- finding submissions and naming their outputs ------------------------------------------


def output_stem(relative: str) -> str:
    """A file-name-safe stem for a relative path; a digest of the path keeps stems unique even
    where sanitising makes two names alike (`a/x` vs `a_x`, case-insensitive file systems)."""
    text = unicodedata.normalize("NFC", relative)
    text = text[: -len(".ipynb")] if text.lower().endswith(".ipynb") else text
    readable = re.sub(r"[^\w.-]+", "_", text.replace("/", "__")).strip("._")[:80] or "notebook"
    digest = hashlib.sha256(relative.encode("utf-8")).hexdigest()[:10]
    return f"{readable}-{digest}"


def _is_checkpoint(path: Path) -> bool:
    return ".ipynb_checkpoints" in path.parts


def discover(target: str) -> list[Submission]:
    """Every `*.ipynb` under a folder (recursively), or every file a glob matches; sorted."""
    folder = Path(target)
    if folder.is_dir():
        base = folder.resolve()
        paths = [p for p in base.rglob("*.ipynb") if p.is_file()]
    else:
        paths = [Path(p).resolve() for p in glob.glob(target, recursive=True)]
        paths = [p for p in paths if p.is_file()]
        base = Path(os.path.commonpath([p.parent for p in paths])) if paths else Path.cwd()
    paths = sorted(p for p in paths if not _is_checkpoint(p.relative_to(base)))
    subs = [Submission(p, p.relative_to(base).as_posix(), "") for p in paths]
    subs = [Submission(s.path, s.relative, output_stem(s.relative)) for s in subs]
    stems = [s.stem for s in subs]
    assert len(set(stems)) == len(stems), "two submissions map to one output name"
    return sorted(subs, key=lambda s: s.relative)


# ---- resume: the meta file beside each report ----------------------------------------------


def notebook_digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _meta_of(submission: Submission, full: bool) -> dict[str, Any]:
    return {
        "source": submission.relative,
        "sha256": notebook_digest(submission.path),
        "grader_version": __version__,
        "full": full,
    }


def _current_meta(submission: Submission, out: Path, full: bool) -> dict[str, Any] | None:
    """The meta beside the report, when it matches this grader, mode and notebook content."""
    meta = _read_json(submission.output(out, ".meta.json"))
    report = _read_json(submission.output(out, ".json"))
    if not isinstance(meta, dict) or not isinstance(report, dict):
        return None
    same = {k: meta.get(k) for k in ("source", "sha256", "grader_version", "full")}
    return meta if same == _meta_of(submission, full) else None


def _read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


def is_up_to_date(submission: Submission, out: Path, full: bool) -> bool:
    """Graded before by this grader version, in this mode, from this very notebook content.
    A report the batch wrote because the grader gave none does not count: it is tried again."""
    meta = _current_meta(submission, out, full)
    return meta is not None and not meta.get("fallback", False)


# ---- reports -------------------------------------------------------------------------------


def _last_words(log: Path) -> str:
    try:
        lines = [
            ln.strip() for ln in log.read_text(encoding="utf-8", errors="replace").splitlines()
        ]
    except OSError:
        return ""
    return next((ln for ln in reversed(lines) if ln), "")[:200]


def _why_no_report(returncode: int | None, log: Path, timeout: float) -> str:
    if returncode is None:
        return f"The grader ran over {timeout:g} s and was stopped; a TA can read its log."
    if returncode < 0:
        how = f"was killed (signal {-returncode})"
    else:
        how = f"stopped (exit status {returncode})"
    words = _last_words(log)
    return f"The grader {how} without writing a report" + (f": {words}" if words else ".")


# ---- running workers -----------------------------------------------------------------------


def _forked_worker(args: list[str], log: str, env: dict[str, str]) -> None:
    """A worker forked from the preloaded server, run as `python ARGS` would run it (ARGS is
    `-m MODULE ...` or `-c CODE ...`): in its own session, in the worker environment, its output
    to the log."""
    os.setsid()  # Ctrl-C reaches the batch only; it stops workers, group and all
    sink = os.open(log, os.O_WRONLY | os.O_APPEND)
    os.dup2(sink, 1)
    os.dup2(sink, 2)
    os.close(sink)
    os.environ.clear()
    os.environ.update(env)  # the kernel it starts inherits it
    option, target, *rest = args
    if option == "-m":
        sys.argv = [target, *rest]
        runpy.run_module(target, run_name="__main__", alter_sys=True)
    else:
        sys.argv = ["-c", *rest]
        exec(compile(target, "<string>", "exec"), {"__name__": "__main__"})


def _main_is_safe_to_fork() -> bool:
    """multiprocessing re-imports the parent's main script in each forked child; that is harmless
    for `python -m PACKAGE` (skipped) and for no script at all (`-c`, a notebook), not for a TA's
    own script, which would run again. There, workers are plain subprocesses."""
    main = sys.modules.get("__main__")
    spec = getattr(main, "__spec__", None)
    if spec is not None and spec.name.endswith("__main__"):
        return True
    return getattr(main, "__file__", None) is None


class _Forked:
    """A forked worker, with the part of Popen's interface the batch uses."""

    def __init__(self, process: multiprocessing.process.BaseProcess) -> None:
        self.process = process
        self.pid = process.pid

    def poll(self) -> int | None:
        return self.process.exitcode

    def wait(self, timeout: float | None = None) -> int:
        self.process.join(timeout)
        if self.process.exitcode is None:
            raise subprocess.TimeoutExpired("python -m grader", timeout or 0)
        return self.process.exitcode

    def send_signal(self, sig: int) -> None:
        if self.process.exitcode is None:
            os.kill(self.pid, sig)


def _kill_group(proc: subprocess.Popen[bytes] | _Forked, sig: int) -> None:
    try:
        os.killpg(proc.pid, sig)  # the worker and whatever it started in its session
    except (ProcessLookupError, PermissionError, AttributeError):
        if proc.poll() is None:
            proc.send_signal(sig)


class Workers:
    """Runs worker subprocesses, each in its own session, and stops them all on request."""

    def __init__(self, env: dict[str, str]) -> None:
        self.env = env
        self.stopping = threading.Event()
        self._lock = threading.Lock()
        self._running: set[subprocess.Popen[bytes] | _Forked] = set()
        self._server: multiprocessing.context.BaseContext | None = None

    def _start_forked(self, args: list[str], log: Path) -> _Forked:
        if self._server is None:
            self._server = multiprocessing.get_context("forkserver")
            self._server.set_forkserver_preload(PRELOAD)
        process = self._server.Process(target=_forked_worker, args=(args, str(log), self.env))
        process.start()
        return _Forked(process)

    def run(self, argv: list[str], log: Path, timeout: float) -> int | None:
        """The worker's exit status; None when it ran over `timeout` (then it is killed)."""
        forkable = len(argv) >= 3 and argv[0] == sys.executable and argv[1] in ("-m", "-c")
        fork = forkable and _main_is_safe_to_fork()
        status = self._run_once(argv, log, timeout, fork)
        if fork and status == FORKSERVER_LOST and log.stat().st_size == 0:
            # multiprocessing says 255 when it cannot read a forked worker's status from the
            # forkserver (seen once under load, its log empty): run it again, as a subprocess.
            status = self._run_once(argv, log, timeout, fork=False)
        return status

    def _run_once(self, argv: list[str], log: Path, timeout: float, fork: bool) -> int | None:
        with self._lock, log.open("wb") as sink:
            if self.stopping.is_set():
                return None
            try:
                if fork:
                    proc: subprocess.Popen[bytes] | _Forked = self._start_forked(argv[1:], log)
                else:
                    proc = subprocess.Popen(
                        argv,
                        stdin=subprocess.DEVNULL,
                        stdout=sink,
                        stderr=subprocess.STDOUT,
                        env=self.env,
                        start_new_session=True,  # Ctrl-C reaches the batch only
                    )
            except OSError as error:  # no interpreter there: the same as a worker that died
                sink.write(f"cannot start the grader: {error}\n".encode())
                return 127
            self._running.add(proc)
        try:
            return proc.wait(timeout)
        except subprocess.TimeoutExpired:
            _kill_group(proc, signal.SIGKILL)
            proc.wait()
            return None
        finally:
            with self._lock:
                self._running.discard(proc)

    def stop(self) -> None:
        """Terminate every running worker (SIGTERM, then SIGKILL after a grace period)."""
        self.stopping.set()
        with self._lock:
            running = list(self._running)
        for proc in running:
            _kill_group(proc, signal.SIGTERM)
        deadline = time.monotonic() + STOP_GRACE
        for proc in running:
            try:
                proc.wait(max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                _kill_group(proc, signal.SIGKILL)
                proc.wait()


def worker_environment() -> dict[str, str]:
    env = dict(os.environ)
    env.setdefault("SDL_VIDEODRIVER", "dummy")
    env.setdefault("MPLBACKEND", "Agg")
    # The lab's networks are tiny: one torch thread per kernel does the work for less CPU than
    # several (measured: 6.7 against 8 to 9 CPU seconds per submission), and N kernels side by side
    # do not fight over the cores. The TA's own setting wins.
    for name in ("OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        env.setdefault(name, "1")
    return env


def available_cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def grade_one(submission: Submission, config: BatchConfig, workers: Workers) -> Outcome:
    """Grade one submission in a subprocess and leave its report, feedback, page and meta."""
    out = config.out
    report, feedback = submission.output(out, ".json"), submission.output(out, ".md")
    meta, log = submission.output(out, ".meta.json"), submission.output(out, ".log")
    meta.unlink(missing_ok=True)  # from here on the old outputs no longer count
    report.unlink(missing_ok=True)
    page_of(report).unlink(missing_ok=True)
    started = time.monotonic()
    argv = config.command(submission, report, feedback, config.full, config.isolation)
    returncode = workers.run(argv, log, config.worker_timeout())
    if workers.stopping.is_set():
        return "interrupted"
    data = _read_json(report) if returncode == 0 else None
    try:
        results = GradingResults.from_dict(data) if isinstance(data, dict) else None
    except (KeyError, TypeError, ValueError):
        results = None
    outcome: Outcome = "graded"
    if results is None:
        why = _why_no_report(returncode, log, config.worker_timeout())
        results = not_graded(submission.path.name, "kernel_died", why, time.monotonic() - started)
        write_atomically(report, json.dumps(results.to_dict(), indent=2) + "\n")
        write_atomically(feedback, feedback_markdown(results))
        outcome = "fallback"
    if outcome == "fallback" or not page_of(report).exists():  # the worker writes it otherwise
        write_atomically(page_of(report), feedback_html(results))
    record = {**_meta_of(submission, config.full), "fallback": outcome == "fallback"}
    write_atomically(meta, json.dumps(record, indent=2) + "\n")
    return outcome


# ---- the gradebook -------------------------------------------------------------------------


def gradebook_columns() -> tuple[str, ...]:
    """The automatic scores and total (`total`/`max`: the automatic score alone), then the TA's
    scores of the written answers and their total (empty until merged), the status, a comment."""
    written = manual.scored_ids()
    automatic = ("file", *load_lab().question_ids, "total", "max")
    return (*automatic, *written, "written", "written_max", "status", "comment")


def gradebook_row(
    relative: str, report: dict[str, Any], scores: manual.ManualRow | None = None
) -> dict[str, str]:
    by_id = {q["id"]: f"{q['score']:g}" for q in report.get("questions", [])}
    row = {"file": relative, **{q: by_id.get(q, "") for q in load_lab().question_ids}}
    row["total"] = f"{report['score']:g}"
    row["max"] = f"{report['max_score']:g}"
    given = {} if scores is None else {q: v for q, v in scores.scores.items() if v is not None}
    for qid in manual.scored_ids():
        row[qid] = f"{given[qid]:g}" if qid in given else ""
    row["written"] = f"{round(sum(given.values()), 6):g}" if given else ""
    row["written_max"] = f"{sum(manual.points_of().values()):g}"
    row["status"] = report.get("execution", {}).get("status", "")
    row["comment"] = scores.comment if scores is not None else ""
    return row


def _write_csv(path: Path, rows: Iterable[dict[str, str]], header: Iterable[str]) -> None:
    with replacing(path) as tmp, tmp.open("w", newline="", encoding="utf-8") as sink:
        writer = csv.DictWriter(sink, fieldnames=list(header))
        writer.writeheader()
        writer.writerows(rows)


def saved_scores(out: Path, known: Iterable[str]) -> manual.ManualScores:
    """The TA's last merged scores (manual-scores.merged.csv), for the submissions `known`; what no
    longer fits (a submission gone, a rubric changed) is left out and said in `problems`."""
    path = out / manual.MERGED
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        return manual.ManualScores()
    except (OSError, UnicodeDecodeError) as error:
        return manual.ManualScores(problems=[f"{path}: cannot be read: {error}"])
    return manual.read(text, known, str(path))


def write_gradebook_rows(
    out: Path, graded: list[tuple[str, dict[str, Any]]], scores: manual.ManualScores
) -> None:
    """gradebook.csv for (relative path, report) pairs, with the TA's scores merged in."""
    rows = [
        gradebook_row(relative, report, scores.rows.get(relative))
        for relative, report in sorted(graded, key=lambda pair: pair[0])
    ]
    _write_csv(out / GRADEBOOK, rows, gradebook_columns())


def current_reports(
    submissions: Iterable[Submission], config: BatchConfig
) -> tuple[list[tuple[Submission, dict[str, Any]]], list[str]]:
    """The submissions with a current report (and those reports), and the others' paths."""
    graded, missing = [], []
    for sub in sorted(submissions, key=lambda s: s.relative):
        report = _read_json(sub.output(config.out, ".json"))
        if isinstance(report, dict) and _current_meta(sub, config.out, config.full):
            graded.append((sub, report))
        else:
            missing.append(sub.relative)
    return graded, missing


def write_gradebook(
    submissions: Iterable[Submission], config: BatchConfig, notes: list[str] | None = None
) -> list[str]:
    """One row per submission that has a current report, sorted by file, with the TA's merged
    scores re-applied; returns the others. What of the merged scores no longer fits goes to
    `notes`."""
    graded, missing = current_reports(submissions, config)
    pairs = [(sub.relative, report) for sub, report in graded]
    scores = saved_scores(config.out, [relative for relative, _ in pairs])
    if notes is not None:
        notes += [f"left out of the gradebook: {p}" for p in scores.problems]
    write_gradebook_rows(config.out, pairs, scores)
    return missing


# ---- the written answers: reading pages and manual-scores.csv -------------------------------


def graded_answers(pairs: Iterable[tuple[str, dict[str, Any]]]) -> list[pages.Graded]:
    """Reports read back for the answer pages; one that cannot be is left out, not fatal."""
    out = []
    for relative, report in pairs:
        try:
            out.append(pages.Graded(relative, GradingResults.from_dict(report)))
        except (KeyError, TypeError, ValueError):
            continue
    return out


def solution_specs() -> tuple[AnswerSpec, ...]:
    """The solution's declared questions (model answers, notes); none when it cannot be read."""
    try:
        return solution_answers(solution_path())[0]
    except Exception:  # noqa: BLE001 - no solution here: pages from the reports alone
        return ()


def write_answer_outputs(
    graded: list[pages.Graded], out: Path, anonymous: bool, notes: list[str] | None = None
) -> None:
    """`answers/` (index and one page per question) and `manual-scores.csv`: written when missing;
    an existing one (the TA's, maybe half filled) only gains rows for new submissions."""
    folder = out / "answers"
    folder.mkdir(exist_ok=True)
    for name, html in pages.answer_pages(solution_specs(), graded, anonymous).items():
        write_atomically(folder / name, html)
    keys = pages.keys_for(g.relative for g in graded)
    path = out / manual.MANUAL
    if not path.exists():
        write_atomically(path, manual.template(keys))
        return
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as error:
        if notes is not None:
            notes.append(f"{path}: left as it is, cannot be read: {error}")
        return
    grown = manual.with_new_rows(text, keys)
    if grown is not None:
        write_atomically(path, grown)


# ---- a graded folder, as the gradebook verb reads it ---------------------------------------


def graded_folder(out: Path) -> list[tuple[str, dict[str, Any]]]:
    """(relative path, report) for every report in a batch's output folder that has its meta."""
    pairs = []
    for meta_path in sorted(out.glob("*.meta.json")):
        meta = _read_json(meta_path)
        stem = meta_path.name[: -len(".meta.json")]
        report = _read_json(out / f"{stem}.json")
        if (
            isinstance(meta, dict)
            and isinstance(meta.get("source"), str)
            and isinstance(report, dict)
        ):
            pairs.append((meta["source"], report))
    return sorted(pairs, key=lambda pair: pair[0])


# ---- the batch -----------------------------------------------------------------------------


def run_batch(submissions: list[Submission], config: BatchConfig) -> BatchSummary:
    """Grade what is not up to date, `config.jobs` at a time; Ctrl-C stops cleanly."""
    config.out.mkdir(parents=True, exist_ok=True)
    summary = BatchSummary()
    todo = []
    # Step 1: skip what an earlier batch already graded (same grader, mode and notebook).
    for sub in submissions:
        if not config.force and is_up_to_date(sub, config.out, config.full):
            summary.outcomes[sub.relative] = "skipped"
        else:
            todo.append(sub)
    workers = Workers(worker_environment())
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
    try:
        futures = {pool.submit(grade_one, sub, config, workers): sub for sub in todo}
        for future in as_completed(futures):
            sub = futures[future]
            try:
                outcome = future.result()
            except OSError as error:  # the output folder itself failed us (full disk, rights)
                bar.write(f"{sub.relative}: cannot write its report: {error}")
                outcome = "failed"
            if outcome == "fallback":
                bar.write(f"{sub.relative}: no report from the grader; wrote one (kernel_died)")
            summary.outcomes[sub.relative] = outcome
            bar.update()
    except KeyboardInterrupt:
        summary.interrupted = True
        workers.stop()
        pool.shutdown(wait=True, cancel_futures=True)
    finally:
        pool.shutdown(wait=True)
        bar.close()
    # Step 3: the gradebook, for whatever has a current report, with the TA's merged scores; the
    # written answers' pages and manual-scores.csv. Neither may cost the batch its reports.
    summary.missing = write_gradebook(submissions, config, summary.notes)
    graded, _ = current_reports(submissions, config)
    try:
        answers = graded_answers((sub.relative, report) for sub, report in graded)
        write_answer_outputs(answers, config.out, config.anonymous, summary.notes)
    except OSError as error:
        summary.notes.append(f"cannot write the written answers' pages: {error}")
    return summary
