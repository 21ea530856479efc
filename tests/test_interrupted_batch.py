"""What Ctrl-C leaves a TA, told truly: the batch counts the submissions it did not grade (those
it was grading and those it never reached), and a forced regrade (`--force`) stopped midway carries
on where it stopped when the same command runs again, grading only what it had not reached; a
regrade that finished, or one for other grader code, starts over.

The class is graded by a fake worker (test_batch's) through the real batch; one submission's
worker hangs while a flag file exists, so that Ctrl-C always finds the batch at the same place."""

from __future__ import annotations

import signal
import subprocess
import sys
from pathlib import Path

import pytest
from test_batch import _wait_for, calls_of, fake_worker, notebook

import grader.batch.run
from grader.batch import BatchConfig, Submission, discover, run_batch
from grader.batch.resume import REGRADE, code_digest, start_regrade

HANG = r"""
import os, sys, time
from pathlib import Path
Path(sys.argv[1]).write_text(str(os.getpid()))
time.sleep(600)
"""
# Ahead of the hang, in the order a one-worker batch takes them: 4; after it, 7.
BEFORE, AFTER = ["a", "b", "c", "d"], ["f", "g", "h", "i", "j", "k", "l"]
CLASS = [*BEFORE, "e-hangs", *AFTER]


def command_for(calls: Path, flag: Path):
    """The fake worker; the hanging one for `e-hangs` while `flag` exists."""

    def command(sub: Submission, report: Path, feedback: Path, config) -> list[str]:
        if "hangs" in sub.relative and flag.exists():
            return [sys.executable, "-c", HANG, str(flag) + ".pid"]
        return fake_worker(sub.path, report, feedback, calls)

    return command


SCRIPT = """
import signal, sys
from pathlib import Path
signal.signal(signal.SIGINT, signal.default_int_handler)
sys.path.insert(0, {tests!r})
from test_interrupted_batch import command_for
import grader.batch.run
import grader.batch.run
from grader.batch import BatchConfig, discover, run_batch
grader.batch.run.code_digest = lambda lab: "the grader's code"  # (other work edits the tree)
from grader.cli.batch import interrupted_message
folder, out, calls, flag = sys.argv[1:5]
command = command_for(Path(calls), Path(flag))
force = sys.argv[5:] == ["--force"]
config = BatchConfig(out=Path(out), jobs=1, command=command, force=force, progress=False)
summary = run_batch(discover(folder), config)
print(summary.count("graded"), summary.count("interrupted"))
print(interrupted_message(summary) if summary.interrupted else "finished")
raise SystemExit(130 if summary.interrupted else 0)
"""


def a_class(tmp_path: Path) -> tuple[Path, Path, Path, Path]:
    folder = tmp_path / "in"
    for name in CLASS:
        notebook(folder / f"{name}.ipynb")
    return folder, tmp_path / "out", tmp_path / "calls", tmp_path / "hang"


def interrupted(folder: Path, out: Path, calls: Path, flag: Path, *options: str) -> list[str]:
    """The batch in a process of its own, Ctrl-C once `e-hangs` hangs; its two lines of output."""
    flag.touch()
    script = SCRIPT.format(tests=str(Path(__file__).parent))
    argv = [sys.executable, "-c", script, str(folder), str(out), str(calls), str(flag), *options]
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    pid_file = Path(str(flag) + ".pid")
    try:
        _wait_for(pid_file.exists)
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, stderr
    pid_file.unlink()
    flag.unlink()
    return stdout.splitlines()


def batch(folder: Path, out: Path, calls: Path, flag: Path, **options):
    """The batch in-process, for the grader's code the interrupted one saw (its digest is fixed:
    the tree may change under a test while others work in it; a change starts over, tested
    below)."""
    config = BatchConfig(out=out, command=command_for(calls, flag), progress=False, **options)
    return run_batch(discover(str(folder)), config)


@pytest.mark.kernel
def test_after_ctrl_c_the_batch_counts_what_it_did_not_grade(tmp_path):
    folder, out, calls, flag = a_class(tmp_path)
    counts, message = interrupted(folder, out, calls, flag)
    assert counts == "4 8"  # 4 graded; the one stopped and the 7 never reached
    assert message == (
        "interrupted; 8 submissions not graded; run the same command again to grade them"
    )
    assert calls_of(calls) == [f"{name}.ipynb" for name in BEFORE]


@pytest.mark.kernel
def test_a_forced_regrade_stopped_midway_carries_on_where_it_stopped(tmp_path, monkeypatch):
    monkeypatch.setattr(grader.batch.run, "code_digest", lambda lab: "the grader's code")
    folder, out, calls, flag = a_class(tmp_path)
    assert batch(folder, out, calls, flag).count("graded") == 12
    calls.unlink()
    counts, message = interrupted(folder, out, calls, flag, "--force")
    assert counts == "4 8"
    # every one of the 8 keeps the report of the first grading (a regrade replaces it at the end)
    assert message == (
        "interrupted; 8 submissions not graded (8 of them keep their earlier report); "
        "run the same command again to grade them"
    )
    assert (out / REGRADE).is_file()
    summary = batch(folder, out, calls, flag)  # without --force: nothing to grade, and said so
    assert summary.count("skipped") == 12
    assert any("has not finished" in note and "--force" in note for note in summary.notes)
    calls.unlink()
    summary = batch(folder, out, calls, flag, force=True)  # the same command again
    assert calls_of(calls) == sorted(f"{name}.ipynb" for name in ["e-hangs", *AFTER])
    assert (summary.count("graded"), summary.count("skipped")) == (8, 4)
    assert any("carrying on the forced regrade started" in note for note in summary.notes)
    assert not (out / REGRADE).exists()  # finished: the next --force starts over
    calls.unlink()
    summary = batch(folder, out, calls, flag, force=True)
    assert summary.count("graded") == 12 and len(calls_of(calls)) == 12
    assert not any("carrying on" in note for note in summary.notes)


def test_a_regrade_carries_on_only_for_the_same_code_and_mode(tmp_path):
    regrade = start_regrade(tmp_path, "code-1", full=False)
    assert not regrade.resumed and not regrade.done
    regrade.record("a.ipynb")
    regrade.record("b.ipynb")
    with (tmp_path / REGRADE).open("a", encoding="utf-8") as sink:
        sink.write('{"file": "c.ipy')  # a line cut off by the interruption
    again = start_regrade(tmp_path, "code-1", full=False)
    assert again.resumed and again.done == {"a.ipynb", "b.ipynb"}
    assert again.started == regrade.started
    assert not start_regrade(tmp_path, "code-1", full=True).resumed  # another mode: over
    other = start_regrade(tmp_path, "code-2", full=True)  # a check changed since: over
    assert not other.resumed and other.abandoned
    other.finish()
    assert not (tmp_path / REGRADE).exists()
    assert not start_regrade(tmp_path, "code-2", full=True).resumed


def test_the_code_s_digest_changes_with_the_lab_s_solution(tmp_path):
    from dataclasses import replace

    from lab3 import LAB

    lab = replace(LAB, solution=tmp_path / "solution.ipynb")
    (tmp_path / "solution.ipynb").write_text("{}", encoding="utf-8")
    digest = code_digest(lab)
    assert len(digest) == 16 and code_digest(lab) == digest
    (tmp_path / "solution.ipynb").write_text('{"cells": []}', encoding="utf-8")
    assert code_digest(lab) != digest  # a regrade for the old solution is not carried on
