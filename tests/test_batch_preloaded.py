"""A batch makes once, in its forkserver, what every grading makes alike (grader/batch/preload.py:
the lab's questions, the reference, the inputs of the batch's seed, ...), and forks each worker
from it: what it hands over is what a grading would make itself, each grading gets its own, and
warming starts no thread a fork would lose. That a batch's reports are those of plain `grade`
processes, byte for byte, is shown on the varied class: tests/test_class_reports.py."""

from __future__ import annotations

import os
import pickle
import tempfile
import threading
from pathlib import Path

from grader import pipeline
from grader.checks import grading
from grader.kernel_side import artefact_io
from grader.model.lab import load_lab
from grader.reference import load_reference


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
        pipeline._FILES.pop((lab.spec, 7, 30.0), None)


def test_warming_starts_no_thread_a_fork_would_lose():
    lab = load_lab()
    lab.questions  # noqa: B018 - (what importing torch starts is the preload's, not warm's)
    before = threading.active_count(), len(os.listdir("/proc/self/task"))
    pipeline.warm(lab, seed=11)
    try:
        assert (threading.active_count(), len(os.listdir("/proc/self/task"))) == before
    finally:
        pipeline._WARMED.pop((lab.spec, 11, pipeline.limits.PROBE_TIMEOUT), None)
        pipeline._FILES.pop((lab.spec, 11, pipeline.limits.PROBE_TIMEOUT), None)


def test_the_warmed_probe_files_hold_what_each_probe_is_sent():
    # (written as they are for every grading of the batch, instead of encoded by each)
    lab = load_lab()
    pipeline.warm(lab, seed=7, probe_timeout=30.0)
    try:
        files = pipeline._FILES[(lab.spec, 7, 30.0)]
        made = grading.prepare(lab, 7, load_reference(lab), probe_timeout=30.0)
        requests = grading.requests(lab, made, files)
        assert [r.question for r in requests] == list(files)
        for request in requests:
            with tempfile.TemporaryDirectory() as folder:
                artefact_io.write(Path(folder) / "in", request.files)
                sent = artefact_io.load(Path(folder) / "in")
            assert pickle.dumps(sorted(sent.items())) == pickle.dumps(
                sorted(request.inputs.items())
            )
    finally:
        pipeline._WARMED.pop((lab.spec, 7, 30.0), None)
        pipeline._FILES.pop((lab.spec, 7, 30.0), None)
