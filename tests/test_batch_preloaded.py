"""A batch makes once, in its forkserver, what every grading makes alike (grader/batch/preload.py:
the lab's questions, the reference, the inputs of the batch's seed, ...), and forks each worker
from it. Its reports must be those of plain `grade` processes, which make all of it themselves:
the same bytes, timings aside."""

from __future__ import annotations

import json
import os
import pickle
import subprocess
import sys
import threading
from pathlib import Path

import pytest
from corpus import make_submission, mutated

from grader import pipeline
from grader.batch.discovery import discover
from grader.checks import grading
from grader.model.lab import load_lab
from grader.reference import load_reference

WRONG_SIGN = """
def simple_policy(state, p_random):
    if random.random() < p_random:
        return random.randint(0, 1)
    return 0 if state[2] > 0 else 1
"""
TIMINGS = ("seconds", "resources")  # of `execution`: what a second run of a grading changes


def _without_timings(report: Path) -> dict:
    data = json.loads(report.read_text(encoding="utf-8"))
    for name in TIMINGS:
        data["execution"].pop(name, None)
    data["submission"] = Path(data["submission"]).name  # (a batch names it by its folder too)
    return data


def _page(path: Path, relative: str) -> str:
    """A feedback page, the submission named by its file's name (as `grade` names it)."""
    return path.read_text(encoding="utf-8").replace(relative, Path(relative).name)


def _grader(*argv: str) -> None:
    done = subprocess.run(
        [sys.executable, "-m", "grader", *argv], capture_output=True, text=True, timeout=900
    )
    assert done.returncode == 0, done.stderr[-2000:]


@pytest.mark.kernel
def test_a_batch_s_reports_are_those_of_plain_grade_processes(tmp_path):
    folder, out, alone = tmp_path / "class", tmp_path / "out", tmp_path / "alone"
    for name in ("right", "wrong-sign", "no-zero-grad", "broken"):
        (folder / name).mkdir(parents=True)
    make_submission(folder / "right", "lab3.ipynb")
    make_submission(folder / "wrong-sign", "lab3.ipynb", {"simple_policy": WRONG_SIGN})
    no_zero_grad = mutated("train_step", "optimiser.zero_grad()", "pass")
    make_submission(folder / "no-zero-grad", "lab3.ipynb", {"train_step": no_zero_grad})
    make_submission(
        folder / "broken", "lab3.ipynb", {"mse_loss": ""}, extra_cells=["raise ValueError('x')"]
    )
    _grader("batch", str(folder), "--out", str(out), "-j", "2")
    alone.mkdir()
    for submission in discover(str(folder)):
        report, feedback = submission.output(alone, ".json"), submission.output(alone, ".md")
        page = submission.output(alone, ".html")
        _grader(
            "grade",
            str(submission.path),
            "--json",
            str(report),
            "--feedback",
            str(feedback),
            "--html",
            str(page),
        )
        batched = submission.output(out, ".json")
        assert _without_timings(batched) == _without_timings(report), submission.relative
        for suffix in (".md", ".html"):
            assert _page(submission.output(out, suffix), submission.relative) == (
                submission.output(alone, suffix).read_text(encoding="utf-8")
            ), (submission.relative, suffix)
    scores = {
        s.relative: json.loads(s.output(out, ".json").read_text())["score"]
        for s in discover(str(folder))
    }
    assert scores["right/lab3.ipynb"] == max(scores.values()) > min(scores.values())


def test_the_warmed_inputs_are_those_a_grading_makes_and_each_grading_has_its_own():
    lab = load_lab()
    made = grading.prepare(lab, 7, load_reference(lab), probe_timeout=30.0)
    pipeline.warm(lab, seed=7, probe_timeout=30.0)
    try:
        first = pipeline.prepared_inputs(lab, 7, 30.0)
        assert pickle.dumps(first) == pickle.dumps(made)
        first["Q2"].clear()  # what one grading does to its inputs, the next does not see
        assert pickle.dumps(pipeline.prepared_inputs(lab, 7, 30.0)) == pickle.dumps(made)
        other = pipeline.prepared_inputs(lab, 8, 30.0)  # another seed: made afresh
        assert pickle.dumps(other) != pickle.dumps(made)
    finally:
        pipeline._WARMED.pop((lab.spec, 7, 30.0), None)


def test_warming_starts_no_thread_a_fork_would_lose():
    lab = load_lab()
    lab.questions  # noqa: B018 - (what importing torch starts is the preload's, not warm's)
    before = threading.active_count(), len(os.listdir("/proc/self/task"))
    pipeline.warm(lab, seed=11)
    try:
        assert (threading.active_count(), len(os.listdir("/proc/self/task"))) == before
    finally:
        pipeline._WARMED.pop((lab.spec, 11, pipeline.limits.PROBE_TIMEOUT), None)
