"""`python -m grader batch`: discovery, output names, gradebook, resume, crashed workers, Ctrl-C.

Most tests run a fake worker (a few lines of Python that write a report at once) through the same
subprocess machinery as the real one; a few grade real notebooks in real kernels."""

from __future__ import annotations

import collections
import csv
import json
import multiprocessing.forkserver
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import nbformat
import pytest
from corpus import make_submission
from lab3 import DEFAULT_SOLUTION, LAB, QUESTIONS, max_score, rubric_json
from nbformat.v4 import new_code_cell, new_notebook

import grader.batch
import grader.batch.resume
import grader.batch.workers
from grader.batch import (
    BatchConfig,
    BatchSummary,
    Submission,
    discover,
    gradebook_columns,
    output_stem,
    run_batch,
)
from grader.cli import batch as batch_cli
from grader.cli import gradebook as gradebook_cli
from grader.model.results import GradingResults
from grader.pipeline import not_graded

# A stand-in for `python -m grader grade`: full marks at once, unless the notebook asks otherwise.
FAKE_WORKER = r"""
import os, signal, sys, time
from pathlib import Path
from grader.reports.render import feedback_markdown
from grader.model.results import ExecutionResult, GradingResults, QuestionResult, TestResult
notebook, report, feedback, calls = map(Path, sys.argv[1:5])
RUBRIC = __import__("json").loads(sys.argv[5])["tests"]  # tests/lab3.py's rubric_json()
with calls.open("a", encoding="utf-8") as log:
    log.write(notebook.name + "\n")
text = notebook.read_text(encoding="utf-8", errors="replace")
if "FAKE-SIGKILL" in text:
    os.kill(os.getpid(), signal.SIGKILL)
if "FAKE-CRASH" in text:
    raise RuntimeError("the grader fell over")
graded_before = calls.read_text(encoding="utf-8").splitlines().count(notebook.name) > 1
if "FAKE-HANG" in text and ("FAKE-HANG-LATER" not in text or graded_before):
    Path(str(calls) + ".pid").write_text(str(os.getpid()))
    time.sleep(600)
questions = tuple(
    QuestionResult(q, tuple(TestResult(name, points, points, "passed", "", hidden)
                            for name, points, hidden in tests))
    for q, tests in RUBRIC.items()
)
results = GradingResults(notebook.name, questions, ExecutionResult("ok", 0.1), "fake")
report.write_text(__import__("json").dumps(results.to_dict()), encoding="utf-8")
feedback.write_text(feedback_markdown(results), encoding="utf-8")
"""


RUBRIC = rubric_json()  # the fake worker's last argument


def fake_worker(notebook: Path, report: Path, feedback: Path, calls: Path) -> list[str]:
    """The command line of FAKE_WORKER grading `notebook` (and logging it to `calls`)."""
    files = (notebook, report, feedback, calls)
    return [sys.executable, "-c", FAKE_WORKER, *map(str, files), RUBRIC]


def fake_command(calls: Path):
    def command(sub: Submission, report: Path, feedback: Path, config) -> list[str]:
        return fake_worker(sub.path, report, feedback, calls)

    return command


def notebook(path: Path, *sources: str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    nbformat.write(new_notebook(cells=[new_code_cell(s) for s in sources or ["x = 1"]]), path)
    return path


def gradebook(out: Path) -> list[dict[str, str]]:
    with (out / "gradebook.csv").open(encoding="utf-8", newline="") as source:
        return list(csv.DictReader(source))


def calls_of(calls: Path) -> list[str]:
    return sorted(calls.read_text(encoding="utf-8").splitlines()) if calls.exists() else []


def batch(folder: Path, out: Path, calls: Path, **options) -> BatchSummary:
    config = BatchConfig(out=out, command=fake_command(calls), progress=False, **options)
    return run_batch(discover(str(folder)), config)


# ---- discovery and names -------------------------------------------------------------------


def test_a_folder_means_every_notebook_under_it_but_checkpoints(tmp_path):
    for name in [
        "b.ipynb",
        "a/x.ipynb",
        "a/deep/y.ipynb",
        "a/.ipynb_checkpoints/x-checkpoint.ipynb",
    ]:
        notebook(tmp_path / "in" / name)
    (tmp_path / "in" / "notes.txt").write_text("not a notebook")
    found = [s.relative for s in discover(str(tmp_path / "in"))]
    assert found == ["a/deep/y.ipynb", "a/x.ipynb", "b.ipynb"]


def test_a_glob_is_expanded_by_python(tmp_path):
    for name in ["s1/lab3.ipynb", "s2/lab3.ipynb", "s2/other.ipynb"]:
        notebook(tmp_path / name)
    found = discover(str(tmp_path / "*" / "lab3.ipynb"))
    assert [s.relative for s in found] == ["s1/lab3.ipynb", "s2/lab3.ipynb"]
    assert all(s.path.is_absolute() for s in found)
    assert discover(str(tmp_path / "nothing-*.ipynb")) == []


def test_output_names_are_safe_unique_and_stable():
    paths = [
        "a/x.ipynb",
        "b/x.ipynb",
        "a_x.ipynb",
        "a b/x.ipynb",
        "a_b/x.ipynb",
        "A/x.ipynb",
        "Zoë Ünïcode lab 3.ipynb",
        "../weird/..name.ipynb",
        "名前.ipynb",
    ]
    stems = [output_stem(p) for p in paths]
    assert len(set(stems)) == len(stems)
    assert len({s.lower() for s in stems}) == len(stems)  # case-insensitive file systems too
    assert all(re.fullmatch(r"[\w][\w.-]*", s) for s in stems), stems
    assert stems == [output_stem(p) for p in paths]
    assert stems[0].startswith("a__x-") and "Zoë_Ünïcode_lab_3" in stems[6]


# ---- gradebook, resume, failures (fake worker) ---------------------------------------------


@pytest.fixture
def course(tmp_path):
    """Two same-named notebooks in different folders, a unicode name with spaces, a plain one."""
    folder = tmp_path / "submissions"
    for name in ["a/lab3.ipynb", "b/lab3.ipynb", "Zoë Ünïcode lab 3.ipynb", "plain.ipynb"]:
        notebook(folder / name)
    return folder


def test_every_submission_gets_its_files_and_a_gradebook_row(tmp_path, course):
    out, calls = tmp_path / "out", tmp_path / "calls"
    summary = batch(course, out, calls, jobs=2)
    assert summary.count("graded") == 4 and not summary.missing and not summary.interrupted
    rows = gradebook(out)
    assert list(rows[0]) == list(gradebook_columns(LAB))
    assert [r["file"] for r in rows] == sorted(
        ["a/lab3.ipynb", "b/lab3.ipynb", "Zoë Ünïcode lab 3.ipynb", "plain.ipynb"]
    )
    for row in rows:
        assert row["total"] == row["max"] == f"{max_score():g}" and row["status"] == "ok"
        assert all(row[q] for q in QUESTIONS)
    for sub in discover(str(course)):
        for suffix in (".json", ".md", ".html", ".meta.json"):
            assert sub.output(out, suffix).is_file(), (sub.relative, suffix)
        meta = json.loads(sub.output(out, ".meta.json").read_text(encoding="utf-8"))
        assert meta["source"] == sub.relative and meta["grader_version"] == grader.__version__
        assert "<!DOCTYPE html>" in sub.output(out, ".html").read_text(encoding="utf-8")


def test_resume_skips_what_is_graded_unless_forced_or_changed(tmp_path, course):
    out, calls = tmp_path / "out", tmp_path / "calls"
    batch(course, out, calls, jobs=2)
    assert len(calls_of(calls)) == 4
    # Same grader, same notebooks: nothing runs again, and the gradebook is whole.
    summary = batch(course, out, calls, jobs=2)
    assert summary.count("skipped") == 4 and len(calls_of(calls)) == 4
    assert len(gradebook(out)) == 4
    # A changed notebook is graded again, alone.
    notebook(course / "plain.ipynb", "x = 2")
    summary = batch(course, out, calls, jobs=2)
    assert summary.count("graded") == 1 and calls_of(calls).count("plain.ipynb") == 2
    # --force grades everything again; so does another mode (--full).
    summary = batch(course, out, calls, jobs=2, force=True)
    assert summary.count("graded") == 4 and len(calls_of(calls)) == 9
    assert batch(course, out, calls, jobs=2, full=True).count("graded") == 4


def test_a_submission_moved_out_of_the_class_leaves_batch_s_and_gradebook_s_rows_alike(
    tmp_path, course, capsys
):
    """One rule for a notebook that left the class folder: the class is what the last batch
    found; its report stays in the output folder, out of gradebook.csv whichever verb writes it,
    and both verbs say so."""
    out, calls = tmp_path / "out", tmp_path / "calls"
    batch(course, out, calls)
    (course / "plain.ipynb").rename(tmp_path / "plain.ipynb")
    summary = batch(course, out, calls)
    rows = [r["file"] for r in gradebook(out)]
    assert rows == sorted(["a/lab3.ipynb", "b/lab3.ipynb", "Zoë Ünïcode lab 3.ipynb"])
    assert any("left the class" in note and "plain.ipynb" in note for note in summary.notes)
    assert not summary.missing
    assert gradebook_cli.main([str(out)], LAB) == 0
    assert [r["file"] for r in gradebook(out)] == rows
    assert "plain.ipynb left the class" in capsys.readouterr().err
    overview = (out / "index.html").read_text(encoding="utf-8")
    assert "3 submissions graded" in overview and "plain.ipynb" not in overview
    assert list(out.glob("plain-*.json")), "its report stays"
    # The TA's sheet still has its row (the batch wrote it): the merge says so and goes on.
    sheet = out / "manual-scores.csv"
    assert "plain.ipynb" in sheet.read_text(encoding="utf-8")
    assert gradebook_cli.main([str(out), "--manual", str(sheet)], LAB) == 0
    assert "(plain.ipynb): left out, this file left the class" in capsys.readouterr().err


@pytest.mark.kernel
def test_a_new_grader_version_grades_again(tmp_path, course, monkeypatch):
    out, calls = tmp_path / "out", tmp_path / "calls"
    batch(course, out, calls)
    monkeypatch.setattr(grader.batch.resume, "__version__", "9.9.9")
    assert batch(course, out, calls).count("graded") == 4


def test_a_killed_or_crashed_grader_still_gives_a_report_and_a_row(tmp_path):
    folder, out, calls = tmp_path / "in", tmp_path / "out", tmp_path / "calls"
    notebook(folder / "killed.ipynb", "# FAKE-SIGKILL")
    notebook(folder / "crashed.ipynb", "# FAKE-CRASH")
    notebook(folder / "fine.ipynb")
    summary = batch(folder, out, calls, jobs=2)
    assert summary.count("fallback") == 2 and not summary.missing
    rows = {r["file"]: r for r in gradebook(out)}
    assert rows["fine.ipynb"]["status"] == "ok"
    for name, words in [("killed.ipynb", "killed (signal 9)"), ("crashed.ipynb", "fell over")]:
        row = rows[name]
        assert row["status"] == "grader_error" and row["total"] == "0"  # not the student's
        assert row["max"] == f"{max_score():g}" and all(row[q] == "0" for q in QUESTIONS)
        sub = next(s for s in discover(str(folder)) if s.relative == name)
        report = json.loads(sub.output(out, ".json").read_text(encoding="utf-8"))
        assert [q["id"] for q in report["questions"]] == list(QUESTIONS)
        assert report["execution"]["status"] == "grader_error"
        # the isolation the batch handed the grader, not "none": the overview lists "none" apart
        assert report["execution"]["isolation"] == "bwrap"
        assert words in report["execution"]["message"]
        assert words in sub.output(out, ".md").read_text(encoding="utf-8")
    # A report the batch had to write itself is tried again next time; real ones are not.
    summary = batch(folder, out, calls, jobs=2)
    assert summary.count("skipped") == 1 and summary.count("fallback") == 2


@pytest.mark.kernel
def test_a_grader_that_hangs_is_stopped_at_the_timeout(tmp_path):
    folder, out, calls = tmp_path / "in", tmp_path / "out", tmp_path / "calls"
    notebook(folder / "hangs.ipynb", "# FAKE-HANG")
    started = time.monotonic()
    summary = batch(folder, out, calls, timeout=2)
    assert time.monotonic() - started < 30
    assert summary.count("fallback") == 1
    (row,) = gradebook(out)
    assert row["status"] == "timeout"
    report = json.loads(next(out.glob("hangs-*.json")).read_text(encoding="utf-8"))
    assert "ran over 2 s" in report["execution"]["message"]


INTERRUPTIBLE = """
import signal, sys
from pathlib import Path
signal.signal(signal.SIGINT, signal.default_int_handler)
from grader.batch import BatchConfig, discover, run_batch
FAKE_WORKER, folder, out, calls, rubric = sys.argv[1:6]
force = sys.argv[6:] == ["--force"]
def command(sub, report, feedback, config):
    return [sys.executable, "-c", FAKE_WORKER, str(sub.path), str(report), str(feedback), calls,
            rubric]
config = BatchConfig(out=Path(out), jobs=2, command=command, force=force)
summary = run_batch(discover(folder), config)
raise SystemExit(130 if summary.interrupted else 0)
"""


def _wait_for(condition, seconds: float = 60) -> None:
    deadline = time.monotonic() + seconds
    while not condition():
        assert time.monotonic() < deadline, "timed out waiting"
        time.sleep(0.1)


def _gone(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    status = Path(f"/proc/{pid}/status")
    return status.exists() and "State:\tZ" in status.read_text()  # a zombie is gone too


@pytest.mark.kernel
def test_ctrl_c_stops_workers_keeps_finished_reports_and_writes_the_gradebook(tmp_path):
    folder, out, calls = tmp_path / "in", tmp_path / "out", tmp_path / "calls"
    notebook(folder / "a-hangs.ipynb", "# FAKE-HANG")
    for name in ["b.ipynb", "c.ipynb", "d.ipynb"]:
        notebook(folder / name)
    argv = [sys.executable, "-c", INTERRUPTIBLE, FAKE_WORKER, str(folder), str(out), str(calls)]
    argv.append(RUBRIC)
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    pid_file = Path(str(calls) + ".pid")
    _wait_for(lambda: pid_file.exists() and len(list(out.glob("*.meta.json"))) == 3)
    proc.send_signal(signal.SIGINT)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr.decode()
    assert [r["file"] for r in gradebook(out)] == ["b.ipynb", "c.ipynb", "d.ipynb"]
    assert _gone(int(pid_file.read_text()))
    assert not list(out.glob("a-hangs-*.meta.json"))  # no report pretends it was graded


def outputs(out: Path) -> dict[str, bytes]:
    """Every file of a graded folder, by its path in it."""
    return {p.relative_to(out).as_posix(): p.read_bytes() for p in out.rglob("*") if p.is_file()}


@pytest.mark.kernel
def test_ctrl_c_during_a_forced_regrade_leaves_every_earlier_output_as_it_was(tmp_path):
    folder, out, calls = tmp_path / "in", tmp_path / "out", tmp_path / "calls"
    notebook(folder / "a-hangs-when-regraded.ipynb", "# FAKE-HANG-LATER")
    for name in ["b.ipynb", "c.ipynb", "d.ipynb"]:
        notebook(folder / name)
    assert batch(folder, out, calls).count("graded") == 4
    before = outputs(out)
    argv = [sys.executable, "-c", INTERRUPTIBLE, FAKE_WORKER, str(folder), str(out), str(calls)]
    argv += [RUBRIC, "--force"]
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    pid_file = Path(str(calls) + ".pid")
    _wait_for(lambda: pid_file.exists())  # the regrade is under way: one worker hangs in it
    time.sleep(0.5)
    proc.send_signal(signal.SIGINT)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr.decode()
    after = outputs(out)
    # Every report, feedback page, meta, the gradebook and the answer pages: as they were (the
    # fake grader writes the same report again for what it regraded before Ctrl-C).
    assert {name: after.get(name) for name in before} == before
    assert [r["file"] for r in gradebook(out)] == [
        "a-hangs-when-regraded.ipynb",
        "b.ipynb",
        "c.ipynb",
        "d.ipynb",
    ]
    assert not (out / ".staging").exists()


TA_SCRIPT = """
import sys
from pathlib import Path
sys.path.insert(0, {tests!r})
with open({runs!r}, "a") as runs:  # no `if __name__ == "__main__"`: as a TA might write it
    runs.write("ran\\n")
import test_batch as tb
from grader.batch import BatchConfig, discover, run_batch
config = BatchConfig(out=Path({out!r}), jobs=2, command=tb.fake_command(Path({calls!r})))
summary = run_batch(discover({folder!r}), config)
raise SystemExit(0 if summary.count("graded") == 2 else 1)
"""


@pytest.mark.kernel
def test_a_ta_script_without_a_main_guard_runs_once(tmp_path):
    folder, runs = tmp_path / "in", tmp_path / "runs"
    notebook(folder / "a.ipynb")
    notebook(folder / "b.ipynb")
    script = tmp_path / "grade_my_class.py"
    script.write_text(
        TA_SCRIPT.format(
            tests=str(Path(__file__).parent),
            runs=str(runs),
            out=str(tmp_path / "out"),
            calls=str(tmp_path / "calls"),
            folder=str(folder),
        )
    )
    done = subprocess.run(
        [sys.executable, str(script)], capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 0, done.stderr
    assert runs.read_text() == "ran\n"  # not once more in each worker


def test_the_cli_exit_statuses(tmp_path, monkeypatch, capsys):
    assert batch_cli.main([str(tmp_path / "*.ipynb"), "--out", str(tmp_path / "out")]) == 2
    notebook(tmp_path / "one.ipynb")
    assert batch_cli.main([str(tmp_path), "--out", str(tmp_path / "out"), "-j", "0"]) == 2
    for summary, status in [
        (BatchSummary({"one.ipynb": "graded"}), 0),
        (BatchSummary({"one.ipynb": "failed"}, missing=["one.ipynb"]), 1),
        (BatchSummary({}, interrupted=True, missing=["one.ipynb"]), 130),
    ]:
        monkeypatch.setattr(batch_cli, "run_batch", lambda subs, config, s=summary: s)
        assert batch_cli.main([str(tmp_path), "--out", str(tmp_path / "out")]) == status


def test_reports_read_back_into_the_same_results():
    results = not_graded(LAB, "x.ipynb", "kernel_died", "The grader was killed (signal 9).", 1.5)
    assert GradingResults.from_dict(json.loads(json.dumps(results.to_dict()))) == results
    assert results.score == 0 and results.max_score == max_score()


# ---- real kernels --------------------------------------------------------------------------

KILLS_ITS_GRADER = "import os, signal\nos.kill(os.getppid(), signal.SIGKILL)"
WRONG_SIGN = """
def simple_policy(state, p_random):
    if random.random() < p_random:
        return random.randint(0, 1)
    return 0 if state[2] > 0 else 1
"""


@pytest.mark.kernel
def test_a_small_class_end_to_end_with_real_kernels(tmp_path):
    folder, out = tmp_path / "class", tmp_path / "out"
    (folder / "a").mkdir(parents=True)
    (folder / "b").mkdir()
    make_submission(folder / "a", "lab3.ipynb")
    make_submission(folder / "b", "lab3.ipynb", {"simple_policy": WRONG_SIGN})
    make_submission(folder, "Zoë Ünïcode lab 3.ipynb")
    (folder / "invalid.ipynb").write_text("{ this is not a notebook", encoding="utf-8")
    notebook(folder / "kills-its-grader.ipynb", KILLS_ITS_GRADER)
    # Only an unisolated kernel can reach its grader: kills-its-grader stands for a grader crash.
    config = BatchConfig(out=out, jobs=2, progress=False, isolation="none")
    summary = run_batch(discover(str(folder)), config)
    assert not summary.missing and summary.count("fallback") == 1
    rows = {r["file"]: (r["Q2"], r["status"]) for r in gradebook(out)}
    assert float(rows.pop("b/lab3.ipynb")[0]) < 2  # the wrong sign loses points
    assert rows == {
        "Zoë Ünïcode lab 3.ipynb": ("2", "ok"),
        "a/lab3.ipynb": ("2", "ok"),
        "invalid.ipynb": ("0", "invalid_notebook"),
        "kills-its-grader.ipynb": ("0", "grader_error"),
    }
    wrong = next(s for s in discover(str(folder)) if s.relative == "b/lab3.ipynb")
    page = wrong.output(out, ".html").read_text(encoding="utf-8")
    assert "check the sign of the angle" in page and "hidden test: " in page
    overview = (out / "index.html").read_text(encoding="utf-8")  # the class overview
    mistake = overview[overview.index("check the sign of the angle") :]
    assert f'href="{wrong.stem}.html"' in mistake[: mistake.index("</tr>")]
    for status in ("status: invalid_notebook", "status: grader_error", "isolation: none"):
        assert status in overview


@pytest.mark.kernel
def test_the_real_batch_command_gives_the_solution_full_marks(tmp_path):
    folder, out = tmp_path / "class", tmp_path / "out"
    folder.mkdir()
    (folder / "solution.ipynb").write_bytes(DEFAULT_SOLUTION.read_bytes())
    argv = [sys.executable, "-m", "grader", "batch", str(folder), "--out", str(out), "-j", "1"]
    done = subprocess.run(argv, capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stderr
    (row,) = gradebook(out)
    assert row["status"] == "ok" and float(row["total"]) == max_score(), row
    # the page comes from the worker's own result: Q5 shows the model's rollout
    (page,) = out.glob("solution-*.html")
    q5_section = (
        page.read_text(encoding="utf-8").split('<section id="Q5">')[1].split("</section>")[0]
    )
    assert '<svg role="img" aria-label="true and predicted trajectories' in q5_section
    assert q5_section.count("<polyline ") >= 8


class _LostByTheForkserver:
    """A forked worker whose exit status multiprocessing could not read (it says 255): what is
    left when the forkserver itself dies."""

    pid = 2**22 + 1  # no such process: stopping it is a no-op

    def poll(self) -> int:
        return grader.batch.FORKSERVER_LOST

    def wait(self, timeout: float | None = None) -> int:
        return grader.batch.FORKSERVER_LOST

    def send_signal(self, sig: int) -> None:
        pass


def test_a_worker_whose_status_is_lost_is_not_run_again(tmp_path, monkeypatch):
    monkeypatch.setattr(
        grader.batch.Workers, "_start_forked", lambda self, args, log: _LostByTheForkserver()
    )
    monkeypatch.setattr(grader.batch.workers, "_main_is_safe_to_fork", lambda: True)
    workers = grader.batch.Workers(dict(os.environ), LAB)
    log, ran = tmp_path / "worker.log", tmp_path / "ran"
    script = f"open({str(ran)!r}, 'a').write('ran')"
    assert workers.run([sys.executable, "-c", script], log, timeout=60) == 255
    assert not ran.exists()  # a worker that may have run is never run a second time


def test_a_forkserver_that_dies_while_starting_a_worker_costs_only_that_submission(
    tmp_path, monkeypatch
):
    # multiprocessing raises EOFError when the forkserver is gone before it sends the worker's
    # pid: that submission gets a fallback report, the others their grades, and the batch goes on.
    started = []

    def start_or_die(self, args, log):
        started.append(log)
        if len(started) == 1:
            raise EOFError("the forkserver is gone")
        return original(self, args, log)

    original = grader.batch.Workers._start_forked
    monkeypatch.setattr(grader.batch.Workers, "_start_forked", start_or_die)
    monkeypatch.setattr(grader.batch.workers, "_main_is_safe_to_fork", lambda: True)
    folder, out, calls = tmp_path / "in", tmp_path / "out", tmp_path / "calls"
    notebook(folder / "a.ipynb")
    notebook(folder / "b.ipynb")
    summary = batch(folder, out, calls, jobs=1)
    assert summary.count("fallback") == 1 and summary.count("graded") == 1
    assert not summary.missing and len(gradebook(out)) == 2
    assert "EOFError" in (out / started[0].name).read_text()  # (its log, moved into place)


def test_a_worker_runs_once_though_another_thread_polls_it_as_it_ends(tmp_path, monkeypatch):
    """The lost status that graded a submission twice under load, made to happen every time.

    The forkserver sends a worker's exit status once, down a pipe. Every Process.start() polls
    all running children, so at -j 2 one thread may start its next worker just as the other's
    worker ends. Here, as this thread is about to read its worker's status, another thread
    grades a second submission (its start polls the first worker) before the read goes on."""
    monkeypatch.setattr(grader.batch.workers, "_main_is_safe_to_fork", lambda: True)
    workers = grader.batch.Workers(grader.batch.worker_environment(), LAB)
    calls = tmp_path / "calls"

    def argv(name: str) -> list[str]:
        sub = notebook(tmp_path / name)
        return fake_worker(sub, tmp_path / f"{name}.json", tmp_path / f"{name}.md", calls)

    here, reads, others = threading.current_thread(), collections.Counter(), []
    read_signed = multiprocessing.forkserver.read_signed

    def grade_another() -> None:
        others.append(workers.run(argv("b.ipynb"), tmp_path / "b.log", 600))

    def read_after_another_start(fd: int) -> int:
        if threading.current_thread() is here:
            reads[fd] += 1
            if reads[fd] == 2 and not others:  # this worker's status (the first read: its pid)
                other = threading.Thread(target=grade_another)
                other.start()
                other.join()
        return read_signed(fd)

    monkeypatch.setattr(multiprocessing.forkserver, "read_signed", read_after_another_start)
    assert workers.run(argv("a.ipynb"), tmp_path / "a.log", 600) == 0
    assert others == [0]  # the race was staged, and the other worker ran well too
    assert calls_of(calls) == ["a.ipynb", "b.ipynb"]  # each ran once
