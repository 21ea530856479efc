"""Running the workers: each submission's grader in a process of its own, in its own session, N at
a time, stopped all at once on request; and the report the batch writes itself for a worker that
left none.

Workers are forked from a `multiprocessing` forkserver that has imported the grader, torch and
gymnasium once: the same as starting `python -m grader grade` afresh, without 1.6 CPU seconds of
start-up per submission (a quarter of its CPU on this 2-core machine). A worker command of this
interpreter (`-m MODULE ...` or `-c CODE ...`) is forked so; any other runs as a plain subprocess.
"""

from __future__ import annotations

import contextlib
import json
import multiprocessing
import multiprocessing.connection
import multiprocessing.context
import multiprocessing.forkserver
import multiprocessing.popen_forkserver
import os
import runpy
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from grader.atomic import write_atomically
from grader.batch.discovery import Submission
from grader.batch.resume import read_json
from grader.execution import limits
from grader.model.lab import LAB_VARIABLE, Lab
from grader.model.results import ExecutionStatus, GradingResults, Isolation
from grader.pipeline import not_graded
from grader.reports.render import feedback_markdown

STOP_GRACE = 5.0  # seconds a stopped worker gets before it is killed
# multiprocessing's exit status of a forked worker whose status it could not read: now only when
# the forkserver itself died (its pipe closed unwritten); before _StatusReadOnce, also a race.
FORKSERVER_LOST = 255
# What a forked grader would otherwise import itself, once per submission: the grader's own
# modules, then what the lab's judges need (its question modules: `judging_modules`), then
# PREPARE: what every grading of the batch makes alike (its lab's inputs, ...), made once.
PRELOAD = [
    "grader.batch.workers",  # the worker's function: each fork would import it to find it
    "grader.cli.grade",
    "grader.execution.run",  # a grading's kernel and its client (the pipeline imports it late)
    "grader.reports.html",
    "grader.execution.warm",  # the caches every grading fills alike (nbformat's validators)
    "numpy.ma",  # (what the judges import on their first use)
    "encodings.cp437",
]
PREPARE = "grader.batch.preload"  # last: it names the batch's lab by GRADER_LAB


# ---- the forkserver --------------------------------------------------------------------------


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


class _StatusReadOnce(multiprocessing.popen_forkserver.Popen):
    """The forkserver's Popen, its worker's exit status read by one thread only.

    The forkserver sends a worker's status once down a pipe, then closes it. The stock `poll` reads
    it unsynchronised, and every `Process.start()` polls all running children
    (`multiprocessing.process._cleanup`): when a batch thread started its next worker just as
    another's ended, it read that status first, and the thread joining it read end of file and
    stored 255 over it (CPython gh-130895, gh-140867). The batch then ran the worker again, or
    wrote "the grader died" for a submission that graded fine. Here a poll that finds another
    thread reading waits for it when it may block, and says "not yet" when it may not."""

    def __init__(self, process_obj: multiprocessing.process.BaseProcess) -> None:
        self._reading = threading.Lock()
        super().__init__(process_obj)

    def poll(self, flag: int = os.WNOHANG) -> int | None:
        may_block = flag != os.WNOHANG
        if may_block and self.returncode is None:
            multiprocessing.connection.wait([self.sentinel])  # without the lock: it takes long
        if not self._reading.acquire(blocking=may_block):
            return self.returncode
        try:
            return super().poll(os.WNOHANG)
        finally:
            self._reading.release()


class _ForkServerProcess(multiprocessing.context.ForkServerProcess):
    @staticmethod
    def _Popen(process_obj: multiprocessing.process.BaseProcess) -> _StatusReadOnce:
        return _StatusReadOnce(process_obj)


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
        if self.process.exitcode is None:  # None too while another thread reads its status
            with contextlib.suppress(ProcessLookupError):  # it ended meanwhile
                os.kill(self.pid, sig)


def _start_server(lab: Lab, env: dict[str, str]) -> None:
    """Start the forkserver, its environment naming the batch's `lab` (for PREPARE) and holding
    the workers' thread counts (`env`'s limits.THREAD_VARIABLES): the server inherits this
    process's environment as it starts, and only then. The thread counts must be there before
    torch is imported: its thread pool's size is read then, and a worker forked from the server
    keeps it whatever its own environment says (two threads for the judges' tiny tensors cost a
    worker 0.15 CPU-s of 0.45, spinning, for the same results)."""
    settings = {
        LAB_VARIABLE: lab.spec,
        **{name: env[name] for name in limits.THREAD_VARIABLES if name in env},
    }
    before = {name: os.environ.get(name) for name in settings}
    os.environ.update(settings)
    try:
        multiprocessing.forkserver.ensure_running()
    finally:
        for name, value in before.items():
            if value is None:
                del os.environ[name]
            else:
                os.environ[name] = value


# ---- running workers -------------------------------------------------------------------------


def _kill_group(proc: subprocess.Popen[bytes] | _Forked, sig: int) -> None:
    try:
        os.killpg(proc.pid, sig)  # the worker and whatever it started in its session
    except (ProcessLookupError, PermissionError, AttributeError):
        if proc.poll() is None:
            proc.send_signal(sig)


class Workers:
    """Runs worker subprocesses, each in its own session, and stops them all on request."""

    def __init__(self, env: dict[str, str], lab: Lab) -> None:
        self.env = env
        self.lab = lab
        self.stopping = threading.Event()
        self._lock = threading.Lock()
        self._running: set[subprocess.Popen[bytes] | _Forked] = set()
        self._server: multiprocessing.context.BaseContext | None = None

    def _start_forked(self, args: list[str], log: Path) -> _Forked:
        if self._server is None:
            self._server = multiprocessing.get_context("forkserver")
            self._server.set_forkserver_preload([*PRELOAD, *judging_modules(self.lab), PREPARE])
            _start_server(self.lab, self.env)
        process = _ForkServerProcess(target=_forked_worker, args=(args, str(log), self.env))
        process.start()
        return _Forked(process)

    def run(self, argv: list[str], log: Path, timeout: float) -> int | None:
        """The worker's exit status; None when it ran over `timeout` (then it is killed)."""
        forkable = len(argv) >= 3 and argv[0] == sys.executable and argv[1] in ("-m", "-c")
        fork = forkable and _main_is_safe_to_fork()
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
            except (OSError, EOFError) as error:  # no interpreter there, or the forkserver died
                # while starting it (EOFError): the same as a worker that died
                sink.write(f"cannot start the grader: {type(error).__name__}: {error}\n".encode())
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
    return limits.with_one_thread(env)


def available_cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


# ---- what a worker left, and the report for one that left none ------------------------------


def judging_modules(lab: Lab) -> list[str]:
    """The modules of the lab's questions (public and hidden): what its judges import (Lab 3's,
    torch and gymnasium) is then imported once, by the forkserver, not once per grader."""
    modules = [q.judges.__module__ for q in lab.questions]
    modules += [q.hidden_checks for q in lab.questions if q.hidden_checks]
    return list(dict.fromkeys(modules))


def worker_report(report: Path, lab: Lab) -> GradingResults | None:
    """The report a worker wrote, read back; None when there is none that reads as one."""
    data = read_json(report)
    try:
        return (
            GradingResults.from_dict(data, lab.name, lab.title) if isinstance(data, dict) else None
        )
    except (KeyError, TypeError, ValueError):
        return None


def _last_words(log: Path) -> str:
    try:
        lines = [
            ln.strip() for ln in log.read_text(encoding="utf-8", errors="replace").splitlines()
        ]
    except OSError:
        return ""
    return next((ln for ln in reversed(lines) if ln), "")[:200]


def why_no_report(returncode: int | None, log: Path, timeout: float) -> str:
    if returncode is None:
        return f"The grader ran over {timeout:g} s and was stopped; a TA can read its log."
    if returncode < 0:
        how = f"was killed (signal {-returncode})"
    else:
        how = f"stopped (exit status {returncode})"
    words = _last_words(log)
    return f"The grader {how} without writing a report" + (f": {words}" if words else ".")


def write_fallback_report(
    submission: Submission,
    report: Path,
    feedback: Path,
    lab: Lab,
    status: ExecutionStatus,
    why: str,
    seconds: float,
    isolation: Isolation,
) -> GradingResults:
    """For a grader that crashed, hung or was killed: its report and feedback, every question at
    0, `execution.status` `status` (grader_error, or timeout for one that ran over its time),
    saying `why`, and `isolation` the one the batch handed it (its kernel ran so, if it ran)."""
    results = not_graded(lab, submission.path.name, status, why, seconds, isolation)
    write_atomically(report, json.dumps(results.to_dict(), indent=2) + "\n")
    write_atomically(feedback, feedback_markdown(results))
    return results
