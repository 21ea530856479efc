"""What a batch's forkserver settles once for all its workers, so that no worker pays for it again
(issue 31: the grader's own CPU a submission): torch's thread pool sized as the workers'
environment says, and the isolation's check a worker's `grade` asks for."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
from lab3 import LAB

import grader.batch.workers
from grader.batch.workers import Workers, worker_environment
from grader.execution.isolation import bwrap_problem

# Each test starts a batch's forkserver (the grader, the lab's questions, torch: seconds), as a
# batch's first worker does.
pytestmark = pytest.mark.kernel


def _worker_prints(code: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> str:
    """What a worker forked from the batch's forkserver prints, running `code`."""
    monkeypatch.setattr(grader.batch.workers, "_main_is_safe_to_fork", lambda: True)
    log = tmp_path / "worker.log"
    status = Workers(worker_environment(), LAB).run([sys.executable, "-c", code], log, 300)
    assert status == 0, log.read_text(encoding="utf-8")
    return log.read_text(encoding="utf-8").strip()


def test_a_worker_s_judges_use_the_torch_threads_its_environment_names(tmp_path, monkeypatch):
    """The forkserver imports torch for the workers, and torch sizes its thread pool as it is
    imported: a worker's own environment comes too late. Started with two threads on this
    machine's two cores, the judges' tiny tensors cost a worker a third more CPU, for the same
    verdicts."""
    wanted = worker_environment()["OMP_NUM_THREADS"]
    code = "import torch\nprint(torch.get_num_threads())"
    assert _worker_prints(code, tmp_path, monkeypatch) == wanted


def test_a_worker_does_not_run_bubblewrap_to_learn_what_its_server_knows(tmp_path, monkeypatch):
    if bwrap_problem() is not None:
        pytest.skip(f"no bubblewrap here: {bwrap_problem()}")
    code = (
        "import subprocess\n"
        "from grader.execution.isolation import resolve_isolation\n"
        "ran = []\n"
        "def run(*args, **kwargs):\n"
        "    ran.append(args)\n"
        "    return subprocess.CompletedProcess(args, 0, '', '')\n"
        "subprocess.run = run\n"
        "print(resolve_isolation('bwrap', None)[0], len(ran))"
    )
    assert _worker_prints(code, tmp_path, monkeypatch) == "bwrap 0"


def test_a_worker_has_the_bounds_of_its_statistical_tests_made(tmp_path, monkeypatch):
    """The exact binomial bounds of Lab 3's statistical tests (thousands of log-gamma terms each)
    are made once, by the forkserver as it imports the lab's questions, not once a grading."""
    code = (
        "from grader.checks.stats import binomial_bounds\n"
        "from grader.labs.lab3.questions.q2 import NUM_RANDOM_CALLS\n"
        "from grader.labs.lab3.questions.q4 import MAX_POLICY_ROWS, P_HALF\n"
        "from grader.labs.lab3.stats import bounds\n"
        "made = binomial_bounds.cache_info().misses\n"
        "bounds(NUM_RANDOM_CALLS, 0.5), bounds(NUM_RANDOM_CALLS, 0.25)\n"
        "bounds(MAX_POLICY_ROWS, P_HALF / 2)\n"
        "print(made, binomial_bounds.cache_info().misses - made)"
    )
    made, now = _worker_prints(code, tmp_path, monkeypatch).split()
    assert int(made) >= 3 and now == "0"


def test_a_worker_finds_what_its_grading_runs_already_imported(tmp_path, monkeypatch):
    """The kernel's client (nbclient, jupyter_client, zmq: 0.14 s) and the rest of a grading come
    with the fork: a worker that imported them itself would pay for them once per submission."""
    modules = ("grader.cli.grade", "grader.execution.run", "nbclient", "zmq", "torch")
    code = f"import sys\nprint(sorted(m for m in {modules!r} if m not in sys.modules))"
    assert _worker_prints(code, tmp_path, monkeypatch) == "[]"
