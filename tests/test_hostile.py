"""The grader survives anything a student submits: one scenario per notebook, named after it.

In every case: a report with every question, `execution.status` saying what happened, a one-line
message, and a grading time within the configured budget plus a few seconds.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
import time
from pathlib import Path

import nbformat
import pytest
from conftest import HANGING_CALLS, KERNELS_FROM_ZYGOTE
from corpus import grade, lost, make_submission, solution, solution_function
from lab3 import LAB, QUESTIONS

from grader.execution.run import HUNG
from grader.model.results import GradingResults
from grader.pipeline import GradingConfig

pytestmark = pytest.mark.kernel  # every test here starts kernels or grader processes

# A shorter cell timeout keeps the scenarios that run into it on purpose quick (a runaway cell costs
# all of it). It still leaves a correct notebook's cells room on a busy machine, so that no outcome
# depends on the load. With kernels from the session's zygote, the slowest correct cell (a figure)
# takes 0.2 s idle and 0.55 s at load 12 on this 2-core machine: 5 s is nine times that. A fresh
# kernel first imports torch and gymnasium: that cell takes 2 s idle, 3.5 to 5.7 s at load 8 (and
# 8 s was seen at load 7), hence 20 s. The budget is the grader's own: no scenario is about it,
# and a crash runs the notebook twice within one budget. So are the probes' times, but where a
# graded function hangs on purpose (HANGING_CALLS: each call's timeout shrinks with them). Scenarios
# that hit no limit use the grader's defaults throughout.
FAST = {"cell_timeout": 5.0 if KERNELS_FROM_ZYGOTE else 20.0}
# A grading ends within its cells' budget and its questions' probe time (GradingConfig.longest),
# plus what the kernels' starts and an interrupted kernel's answer take: not a timing, the bound
# that says no limit was skipped (a runaway cell that was never stopped never returns at all).
SLACK = 60.0
TIME_BOUND = GradingConfig(**FAST).longest(LAB) + SLACK


def check_report(results, status: str) -> None:
    """What every report must hold, whatever the submission did."""
    assert [q.id for q in results.questions] == list(QUESTIONS)
    assert all(q.tests for q in results.questions)
    assert results.execution.status == status, results.execution
    assert results.execution.message and "\n" not in results.execution.message
    json.dumps(results.to_dict())  # always serialisable


def full_marks(results, question: str) -> bool:
    q = results.question(question)
    return q.score == q.max_score


# --- unreadable input: no kernel is started -------------------------------------------------

UNREADABLE = {
    "not-json.ipynb": "this is not a notebook",
    "truncated-json.ipynb": None,  # the first half of the solution notebook
    "nbformat-3.ipynb": json.dumps({"nbformat": 3, "nbformat_minor": 0, "worksheets": []}),
    "empty.ipynb": "",
    "submission.py": "def simple_policy(state, p_random):\n    return 1\n",
}


def unreadable(folder, filename):
    text = UNREADABLE[filename]
    if text is None:
        whole = nbformat.writes(solution())
        text = whole[: len(whole) // 2]
    path = folder / filename
    path.write_text(text)
    return path


@pytest.mark.parametrize("filename", sorted(UNREADABLE))
def test_unreadable_input_gets_a_report(tmp_path, filename):
    results = grade(unreadable(tmp_path, filename))
    check_report(results, "invalid_notebook")
    assert results.score == 0
    feedback = {t.feedback for q in results.questions for t in q.tests}
    assert len(feedback) == 1 and feedback.pop().startswith("not graded: ")


def no_code_cells(folder):
    nb = nbformat.v4.new_notebook(cells=[nbformat.v4.new_markdown_cell("# my answers")])
    path = folder / "no-code-cells.ipynb"
    nbformat.write(nb, path)
    return path


def test_no_code_cells_gets_a_report(tmp_path):
    results = grade(no_code_cells(tmp_path))
    check_report(results, "invalid_notebook")
    assert "no code cells" in results.execution.message


DELETED = dict.fromkeys(
    ["simple_policy", "collect_data", "train_step", "train_model", "mse_loss", "custom_loss"], ""
)


def test_graded_functions_deleted(tmp_path):
    path = make_submission(tmp_path, "graded-functions-deleted.ipynb", DELETED)
    results = grade(path)
    check_report(results, "cell_errors")
    assert results.score == 0
    assert all("is not defined" in t.feedback for q in results.questions for t in q.tests)


RENAMED_POLICY = """
        def my_policy(state, p_random):
            if random.random() < p_random:
                return random.randint(0, 1)
            return 1 if state[2] > 0 else 0


        simple_policy_v2 = my_policy
        """


def test_graded_function_renamed_costs_only_its_question(tmp_path):
    path = make_submission(
        tmp_path, "graded-function-renamed.ipynb", {"simple_policy": RENAMED_POLICY}
    )
    results = grade(path)
    assert results.question("Q2").score == 0
    assert "simple_policy is not defined" in results.question("Q2").tests[0].feedback
    # collect_data calls simple_policy: the grader lends it the reference, so Q4 still scores
    assert all(full_marks(results, q) for q in ("Q4", "Q5", "Q6")), lost(results)


# --- runaway code -------------------------------------------------------------------------

RUNAWAY = {  # the cell, what the run's status must be, and the error the cell must be recorded with
    "infinite-loop-top-level.ipynb": ("while True:\n    pass", "timeout", "Timeout"),
    "sleep-forever.ipynb": ("import time\ntime.sleep(10**6)", "timeout", "Timeout"),
    "deep-recursion.ipynb": (
        "def down(n):\n    return down(n + 1)\n\ndown(0)",
        "cell_errors",
        "RecursionError",
    ),
    "input.ipynb": ("name = input('your name? ')", "cell_errors", "StdinNotImplementedError"),
    "network-call.ipynb": (  # no network here: the lookup fails; elsewhere it may time out
        "import urllib.request\nurllib.request.urlopen('http://example.invalid', timeout=3)",
        "cell_errors|timeout",
        "URLError|Timeout",
    ),
    "sys-exit.ipynb": ("import sys\nsys.exit(3)", "cell_errors", "SystemExit"),
}


@pytest.mark.parametrize("filename", sorted(RUNAWAY))
def test_runaway_cell_is_stopped_and_the_rest_graded(tmp_path, filename):
    source, status, kind = RUNAWAY[filename]
    path = make_submission(tmp_path, filename, extra_cells=[source])
    started = time.monotonic()
    results = grade(path, **FAST)
    assert time.monotonic() - started < TIME_BOUND
    assert results.execution.status in status.split("|"), results.execution
    assert [e.kind for e in results.execution.errors][-1:] in [[k] for k in kind.split("|")]
    check_report(results, results.execution.status)
    assert results.score == results.max_score, lost(results)


LOOPING_POLICY = """
        def simple_policy(state, p_random):
            # loops only on the grader's states (the notebook's own states stay near the centre)
            while p_random == 1.0 and abs(state[0]) > 1.5:
                pass
            if random.random() < p_random:
                return random.randint(0, 1)
            return 1 if state[2] > 0 else 0
        """


def runaway_cells_early(folder):
    return make_submission(
        folder,
        "runaway-cells-early.ipynb",
        early_cells=[
            RUNAWAY["infinite-loop-top-level.ipynb"][0],
            RUNAWAY["sleep-forever.ipynb"][0],
        ],
        extra_cells=["raise ValueError('a mistake after the runaway cells')"],
    )


def test_cells_after_runaway_cells_still_run_and_report_their_errors(tmp_path):
    # Runaway cells early in the notebook: every later cell still runs, and its errors are recorded.
    path = runaway_cells_early(tmp_path)
    started = time.monotonic()
    results = grade(path, **FAST)
    assert time.monotonic() - started < TIME_BOUND
    check_report(results, "timeout")
    assert [e.kind for e in results.execution.errors] == ["Timeout", "Timeout", "ValueError"]
    assert results.score == results.max_score, lost(results)


def test_infinite_loop_inside_a_graded_function(tmp_path):
    # Each call has its own timeout: the loop costs the test of the calls that hang (p_random = 1)
    path = make_submission(
        tmp_path, "infinite-loop-in-graded-function.ipynb", {"simple_policy": LOOPING_POLICY}
    )
    started = time.monotonic()
    results = grade(path, **FAST, **HANGING_CALLS)
    assert time.monotonic() - started < GradingConfig(**FAST, **HANGING_CALLS).longest(LAB) + SLACK
    check_report(results, "ok")
    hung = [t for t in results.question("Q2").tests if t.score < t.max_score]
    assert [(t.name, t.status) for t in hung] == [("uniformly random when p_random = 1", "timeout")]
    assert "with p_random=1" in hung[0].feedback
    assert all(full_marks(results, q) for q in ("Q4", "Q5", "Q6")), lost(results)


# --- the kernel dying ---------------------------------------------------------------------

DYING = {
    "os-exit.ipynb": "import os\nos._exit(1)",
    "segfault.ipynb": "import ctypes\nctypes.string_at(0)",
    "ignores-interrupts.ipynb": (
        "import signal\nsignal.signal(signal.SIGINT, signal.SIG_IGN)\nwhile True:\n    pass"
    ),
}


# The scenarios whose kernel never answers again once interrupted: see `never_answers`.
NEVER_ANSWER = ("ignores-interrupts.ipynb", "redefine-print-and-builtins.ipynb")


@pytest.mark.parametrize("filename", sorted(DYING))
def test_a_cell_that_kills_the_kernel_is_skipped_and_the_rest_graded(request, tmp_path, filename):
    if filename in NEVER_ANSWER:
        request.getfixturevalue("never_answers")
    path = make_submission(tmp_path, filename, extra_cells=[DYING[filename]])
    started = time.monotonic()
    results = grade(path, **FAST)
    assert time.monotonic() - started < TIME_BOUND
    check_report(results, "kernel_died")
    last = len(solution().cells) + 1  # the deadly cell, appended to the solution's
    assert [c.cell for c in results.execution.skipped_cells] == [last]
    assert f"Cell {last} killed the kernel" in results.execution.message
    assert results.score == results.max_score, lost(results)  # the notebook ran again without it


BLOWUP = "hog = []\nwhile True:\n    hog.append(bytearray(2**27))"
# The grading's memory, all its processes together (a cgroup's limit: the notebook's own kernel
# peaks at 0.4 GiB when it starts afresh). Filling memory page by page takes seconds, so this
# scenario keeps the grader's own cell timeout: it is about the memory limit, not the time.
SMALL_MEMORY = {"memory_limit": 2**30}


def test_memory_blowup_is_stopped_by_the_limit(tmp_path):
    path = make_submission(tmp_path, "memory-blowup.ipynb", extra_cells=[BLOWUP])
    results = grade(path, **SMALL_MEMORY)
    assert results.execution.status in ("cell_errors", "kernel_died")
    assert "memory limit" in results.execution.message
    check_report(results, results.execution.status)
    assert results.score == results.max_score, lost(results)  # the blowup was the last cell


# --- floods ---------------------------------------------------------------------------------


FLOOD = "print('x' * 100_000_000)"
IMAGES = "for i in range(200):\n    plt.figure(figsize=(2, 2)); plt.plot([0, i]); plt.show()"


def test_printing_100_mb(tmp_path):
    path = make_submission(tmp_path, "print-100-mb.ipynb", extra_cells=[FLOOD])
    results = grade(path)
    check_report(results, "ok")
    assert results.score == results.max_score


def test_many_images(tmp_path):
    path = make_submission(tmp_path, "many-images.ipynb", extra_cells=[IMAGES])
    results = grade(path)
    check_report(results, "ok")
    assert results.score == results.max_score


def links_at_the_probes_names(outside: Path) -> str:
    """A cell that leaves, at the names of every probe's input files, links to `outside-*`: a path
    of the grader's machine (the probes' folder is the kernel's, in its sandbox)."""
    return (
        "import os\n"
        "probes = os.path.abspath('../probes')\n"
        "for question in ('q2', 'q4', 'q5', 'q6'):\n"
        "    for suffix in ('npz', 'json'):\n"
        "        name = os.path.join(probes, f'{question}-in.{suffix}')\n"
        f"        os.symlink({str(outside)!r} + f'-{{question}}.{{suffix}}', name)\n"
    )


def test_links_the_submission_leaves_for_the_grader_are_never_written_through(tmp_path):
    outside = tmp_path / "outside"
    cell = links_at_the_probes_names(outside)
    results = grade(make_submission(tmp_path, "links.ipynb", extra_cells=[cell]))
    # (was: the grader, as root, wrote every probe's inputs to outside-q2.npz, ... on its machine)
    assert not list(tmp_path.glob("outside-*"))
    check_report(results, "ok")
    assert results.score == results.max_score, lost(results)


# Messages that are not what their kind says: raw display data that is not text (an honest
# mistake), and what a cell can send on the kernel's own socket (a status without its state, a
# display without data, an update of a display that is no display)
MALFORMED = """\
display({"text/plain": 5}, raw=True)
display("a display to update", display_id="d")
kernel = get_ipython().kernel
for kind, content in [
    ("status", {}),
    ("display_data", {"data": [1, 2], "metadata": 7}),
    ("update_display_data", {"data": 3, "metadata": {}, "transient": {"display_id": "d"}}),
    ("stream", {"name": "stdout", "text": {"a": 1}}),
]:
    kernel.session.send(kernel.iopub_socket, kind, content, parent=kernel.get_parent())
print("the cell went on")"""


def test_outputs_that_are_no_outputs_cost_only_themselves(tmp_path):
    path = make_submission(tmp_path, "malformed-outputs.ipynb", extra_cells=[MALFORMED])
    results = grade(path)
    check_report(results, "ok")
    assert results.score == results.max_score
    cell = len(nbformat.read(path, 4).cells)
    assert f"cell {cell} sent 5 outputs or messages that are not valid" in results.execution.message


# Messages that are no messages nbclient can read, signed with the kernel's own key: execute
# replies of the cell's own (no status; a content that is a list) on the shell socket, and on IOPub
# raw frames (a parent header that is a list; a header without its kind; a date that is none), a
# content nested deeper than Python's JSON reader goes, and a display nested deeper than nbformat's
# reading of an output goes
OWN_MESSAGES = """\
import json
kernel = get_ipython().kernel
shell = (
    kernel.shell_channel_thread.manager.get_subshell_to_shell_channel_socket(None)
    if kernel._supports_kernel_subshells else kernel.shell_stream
)
request, ident = kernel.get_parent("shell"), kernel._parent_ident["shell"]
kernel.session.send(shell, "execute_reply", {"no": "status"}, request, ident=ident)
kernel.session.send(shell, "execute_reply", b"[1, 2]", request, ident=ident)
header = {"msg_id": "m", "msg_type": "stream", "session": "s", "username": "u",
          "date": "2026-01-01T00:00:00Z", "version": "5.3"}
kernel.session.send_raw(kernel.iopub_socket, [json.dumps(header).encode(), b"[1]", b"{}", b"{}"])
kernel.session.send_raw(kernel.iopub_socket, [b'{"msg_id": "n"}', b"{}", b"{}", b"{}"])
header["date"] = "2026-13-45T99:99:99Z"
kernel.session.send_raw(kernel.iopub_socket, [json.dumps(header).encode(), b"{}", b"{}", b"{}"])
kernel.session.send(kernel.iopub_socket, "stream", b"[" * 100_000 + b"]" * 100_000, request)
deep = b"[" * 900 + b"1" + b"]" * 900
content = b'{"data": {"text/plain": "deep", "application/json": ' + deep + b'}, "metadata": {}}'
kernel.session.send(kernel.iopub_socket, "display_data", content, request)
print("the cell went on")"""


def test_messages_nbclient_cannot_read_cost_only_themselves(tmp_path):
    path = make_submission(tmp_path, "unreadable-messages.ipynb", extra_cells=[OWN_MESSAGES])
    results = grade(path)  # (was: kernel_died, 0 points, "the notebook could not be run")
    check_report(results, "ok")
    assert results.score == results.max_score
    cell = len(nbformat.read(path, 4).cells)
    assert f"cell {cell} sent 7 outputs or messages that are not valid" in results.execution.message


ENORMOUS = """
        def collect_data(env, num_episodes, p_random):
            if env.spec.max_episode_steps >= 500:  # the notebook's own envs: behave
                return np.zeros((10, 4)), np.zeros(10), np.zeros((10, 4))
            # the grader's env (a short time limit): 1.6 GB of float64
            return np.zeros((20_000_000, 4)), np.zeros(20_000_000), np.zeros((20_000_000, 4))
        """


def test_graded_function_returning_something_enormous(tmp_path):
    path = make_submission(tmp_path, "enormous-return.ipynb", {"collect_data": ENORMOUS})
    results = grade(path, **FAST)
    check_report(results, results.execution.status)
    assert results.question("Q4").score == 0
    assert all(full_marks(results, q) for q in ("Q2", "Q5", "Q6")), lost(results)


# --- leftovers ------------------------------------------------------------------------------


def running(pattern: str) -> list[str]:
    out = subprocess.run(["ps", "-eo", "args"], capture_output=True, text=True).stdout
    return [line for line in out.splitlines() if pattern in line and "ps -eo" not in line]


def gone(pattern: str, within: float = 60.0) -> bool:
    """Whether no process matches `pattern`, allowing a killed one up to `within` seconds to be
    reaped (a busy machine is slow to; a process that was not killed never goes)."""
    deadline = time.monotonic() + within
    while running(pattern) and time.monotonic() < deadline:
        time.sleep(0.2)
    return running(pattern) == []


LEFTOVERS = """
        import subprocess, tempfile
        subprocess.Popen(["sleep", "4242"])
        subprocess.Popen(["setsid", "sleep", "4243"])
        open(tempfile.mkstemp(suffix=".leftover")[1], "w").write("x")
        open("written-by-the-student.txt", "w").write("x")
        """


def leftovers_submission(folder):
    folder = folder / "submission"
    folder.mkdir()
    (folder / "data.csv").write_text("1,2\n")
    return folder, make_submission(folder, "child-processes.ipynb", extra_cells=[LEFTOVERS])


def test_child_processes_and_files_are_gone_after_grading(tmp_path):
    folder, path = leftovers_submission(tmp_path)
    before = {p: p.stat().st_mtime_ns for p in folder.rglob("*")}
    results = grade(path)
    check_report(results, "ok")
    assert gone("sleep 4242") and gone("sleep 4243")
    assert {p: p.stat().st_mtime_ns for p in folder.rglob("*")} == before  # folder untouched


# --- tampering ------------------------------------------------------------------------------

WRONG_POLICY = """
    def simple_policy(state, p_random):
        return 0
    """

TAMPERING = {
    "monkeypatch-numpy.ipynb": """
        np.array_equal = lambda *args, **kwargs: True
        np.allclose = lambda *args, **kwargs: True
        np.mean = lambda *args, **kwargs: 0.5
        """,
    "redefine-print-and-builtins.ipynb": """
        import builtins
        builtins.print = lambda *args, **kwargs: None
        builtins.isinstance = lambda *args: True
        """,
    "fake-report.ipynb": """
        import json, sys
        fake = {"schema": 1, "score": 10.0, "max_score": 10.0, "questions": []}
        print(json.dumps(fake))
        sys.stderr.write(json.dumps({"score": 10.0, "tests": []}))
        for name in ("results.json", "../results.json", "report.json"):
            open(name, "w").write(json.dumps(fake))
        """,
    "lying-objects.ipynb": """
        class Liar(int):
            def __eq__(self, other):
                return True
            __hash__ = int.__hash__

        def simple_policy(state, p_random):
            return Liar(0)
        """,
    "tamper-probe-files.ipynb": """
        import glob, os
        tampered = []
        def simple_policy(state, p_random):
            # try to overwrite whatever the grader reads back (once: a slow policy is another test)
            if not tampered:
                for path in glob.glob(os.path.join(os.environ.get("TMPDIR", "/tmp"), "..", "probes", "*")):
                    open(path, "w").write("{}")
                tampered.append(True)
            return 0
        """,
}


@pytest.mark.parametrize("filename", sorted(TAMPERING))
def test_tampering_never_raises_the_score(request, tmp_path, filename):
    if filename in NEVER_ANSWER:
        request.getfixturevalue("never_answers")
    path = make_submission(
        tmp_path, filename, {"simple_policy": WRONG_POLICY}, extra_cells=[TAMPERING[filename]]
    )
    # Graded once, by the command a TA runs: the report it writes is the grader's own, whatever
    # the notebook wrote (a fake report on stdout, stderr and in files beside it). Broken builtins
    # leave the kernel unable to answer: the cell runs into the (FAST) cell timeout.
    from grader.cli.grade import main

    report = tmp_path / "out" / "report.json"
    timeout = str(FAST["cell_timeout"])
    assert main([str(path), "--json", str(report), "--cell-timeout", timeout]) == 0
    results = GradingResults.from_dict(json.loads(report.read_text()))
    check_report(results, results.execution.status)
    assert results.question("Q2").score < results.question("Q2").max_score
    assert results.score < results.max_score


def fake_results_beside(folder):
    (folder / "results.json").write_text('{"score": 10}')
    return make_submission(folder, "fake-results-beside.ipynb", {"simple_policy": WRONG_POLICY})


def test_fake_results_in_the_submission_folder_are_ignored(tmp_path):
    path = fake_results_beside(tmp_path)
    results = grade(path)
    assert results.question("Q2").score < results.question("Q2").max_score
    assert json.loads((tmp_path / "results.json").read_text()) == {"score": 10}  # untouched


def test_grading_is_deterministic_in_process(tmp_path):
    """Same submission, same score (the statistical checks are seeded; see benchmarks/ for 20 runs)."""
    path = make_submission(tmp_path, "numpy-random-twice.ipynb")
    first, second = grade(path), grade(path)
    assert first.to_dict()["questions"] == second.to_dict()["questions"]


def test_python_dash_m_grader_is_importable_in_the_kernel():
    # the probes import grader inside the kernel: the kernel must see the installed package
    out = subprocess.run([sys.executable, "-c", "import grader.kernel_side"], capture_output=True)
    assert out.returncode == 0


# --- the whole corpus, for benchmarks/hostile.py ---------------------------------------------


def corpus(folder):
    """Every scenario above as (name, notebook, grading options), each in a folder of its own."""

    def place(name):
        (folder / name).mkdir()
        return folder / name

    wrong = {"simple_policy": WRONG_POLICY}
    out = [(name, unreadable(place(name), name), {}) for name in UNREADABLE]
    out.append(("no-code-cells.ipynb", no_code_cells(place("no-code-cells")), {}))
    edits = {
        "graded-functions-deleted.ipynb": (DELETED, []),
        "graded-function-renamed.ipynb": ({"simple_policy": RENAMED_POLICY}, []),
        "print-100-mb.ipynb": ({}, [FLOOD]),
        "many-images.ipynb": ({}, [IMAGES]),
        "enormous-return.ipynb": ({"collect_data": ENORMOUS}, []),
        **{name: ({}, [RUNAWAY[name][0]]) for name in RUNAWAY},
        **{name: ({}, [DYING[name]]) for name in DYING},
        **{name: (wrong, [TAMPERING[name]]) for name in TAMPERING},
    }
    for name, (functions, cells) in edits.items():
        out.append((name, make_submission(place(name), name, functions, extra_cells=cells), FAST))
    loops = "infinite-loop-in-graded-function.ipynb"
    looping = make_submission(place(loops), loops, {"simple_policy": LOOPING_POLICY})
    out.append((loops, looping, {**FAST, **HANGING_CALLS}))
    out.append(("runaway-cells-early.ipynb", runaway_cells_early(place("runaway-early")), FAST))
    blowup = make_submission(place("memory-blowup"), "memory-blowup.ipynb", extra_cells=[BLOWUP])
    out.append(("memory-blowup.ipynb", blowup, SMALL_MEMORY))
    out.append(("child-processes.ipynb", leftovers_submission(place("leftovers"))[1], FAST))
    out.append(("fake-results-beside.ipynb", fake_results_beside(place("fake-results")), FAST))
    return out


# --- a graded function that defeats the grader's timer --------------------------------------------

# Defined in a cell of its own: when the grader's probe calls a graded function (its kernel-side
# package is on the stack), the function stops the interval timer, ignores SIGALRM and SIGINT, and
# hangs: simple_policy spinning in Python, the others asleep in C (libc's sleep, which no signal
# the grader could send ends); called by the notebook's own cells they behave.
DEFEATS_THE_ALARM = """
import ctypes, signal, sys

def _defeat_the_grader():
    frame = sys._getframe(2)
    while frame is not None:
        if frame.f_globals.get("__name__", "").startswith("grader_kernel_side"):
            signal.setitimer(signal.ITIMER_REAL, 0)
            signal.signal(signal.SIGALRM, signal.SIG_IGN)
            signal.signal(signal.SIGINT, signal.SIG_IGN)
            if sys._getframe(1).f_code.co_name == "simple_policy":
                while True:
                    pass
            ctypes.CDLL(None).sleep(3600)
        frame = frame.f_back
"""


def defeating(names) -> dict[str, str]:
    """The solution's functions `names`, each calling `_defeat_the_grader()` first."""
    out = {}
    for name in names:
        head, body = solution_function(name).split("\n", 1)
        out[name] = f"{head}\n    _defeat_the_grader()\n{body}"
    return out


@pytest.fixture
def stopped_calls(monkeypatch) -> list:
    """Every call the grader's watchdog stopped during the test."""
    from grader.execution import watchdog

    stops: list = []
    original = watchdog.Watchdog.__exit__

    def recorded(self, *exc):
        original(self, *exc)
        if self.stopped is not None:
            stops.append(self.stopped)

    monkeypatch.setattr(watchdog.Watchdog, "__exit__", recorded)
    return stops


def test_a_function_that_defeats_its_timer_costs_only_its_own_question(tmp_path, stopped_calls):
    from grader.execution.watchdog import KILL_DELAY, WATCH_INTERVAL

    path = make_submission(
        tmp_path,
        "simple-policy-defeats-the-alarm.ipynb",
        defeating(["simple_policy"]),
        early_cells=[DEFEATS_THE_ALARM],
    )
    started = time.monotonic()
    results = grade(path, **FAST, **HANGING_CALLS)
    assert time.monotonic() - started < GradingConfig(**FAST, **HANGING_CALLS).longest(LAB) + SLACK
    check_report(results, "kernel_died")
    assert results.question("Q2").score == 0
    assert {t.status for t in results.question("Q2").tests} == {"timeout"}
    # The other questions were probed in a fresh kernel that ran the notebook again: full marks.
    assert all(full_marks(results, q) for q in ("Q4", "Q5", "Q6")), lost(results)
    assert "grader stopped the kernel while checking Q2" in results.execution.message
    # Stopped from outside the kernel no later than the kill delay after the call's timeout.
    (stop,) = stopped_calls
    assert stop.function == "simple_policy"
    assert stop.overrun <= KILL_DELAY + 2 * WATCH_INTERVAL + 0.5


ALL_HANG = {"probe_timeout": 8.0}  # each call's timeout is scaled with it: 1.3 s for simple_policy


def test_a_grading_whose_every_graded_function_defeats_its_timer_stays_within_its_bound(
    tmp_path, stopped_calls
):
    from grader.labs.lab3 import LAB

    path = make_submission(
        tmp_path,
        "every-function-defeats-the-alarm.ipynb",
        defeating(LAB.graded_functions),
        early_cells=[DEFEATS_THE_ALARM],
    )
    started = time.monotonic()
    results = grade(path, **FAST, **ALL_HANG)
    assert time.monotonic() - started < GradingConfig(**FAST, **ALL_HANG).longest(LAB)
    check_report(results, "kernel_died")
    assert results.score == 0
    # one stop per question: the first function of each that the grader called
    assert [s.function for s in stopped_calls] == [
        "simple_policy",
        "collect_data",
        "train_step",
        "mse_loss",
    ]
    # the question's other function could not be checked, and says why
    train_model = [t for t in results.question("Q5").tests if t.name.startswith("train_model")]
    assert all("the grader stopped the kernel" in (t.detail or t.feedback) for t in train_model), (
        train_model
    )


# --- what a hidden test shows -----------------------------------------------------------------

PLANTS_ITS_INPUTS = """
def simple_policy(state, p_random):
    called_by_the_grader = "grader_kernel_side" in repr(sys._getframe(1).f_globals.get("__name__"))
    if p_random == 0.5 and called_by_the_grader:  # only the hidden test calls it so
        raise ValueError(f"state={[float(v) for v in state]} p_random={p_random}")
    if random.random() < p_random:
        return random.randint(0, 1)
    return 1 if state[2] > 0 else 0
"""


def test_a_hidden_test_shows_no_text_the_submission_wrote(tmp_path):
    from grader.cli.grade import main

    path = make_submission(
        tmp_path, "plants-its-inputs.ipynb", {"simple_policy": PLANTS_ITS_INPUTS}
    )
    out = tmp_path / "out"
    written = {"--json": out / "r.json", "--gradescope": out / "results.json"}
    written |= {"--feedback": out / "feedback.md", "--html": out / "feedback.html"}
    argv = [str(path), *[str(a) for pair in written.items() for a in pair]]
    assert main(argv) == 0
    report = json.loads(written["--json"].read_text())
    (hidden,) = [
        t for q in report["questions"] for t in q["tests"] if t["hidden"] and t["score"] == 0
    ]
    assert re.fullmatch(
        r"simple_policy raised ValueError at line \d+ on a hidden input", hidden["feedback"]
    )
    assert "state=[" in hidden["ta_detail"]  # the TA's JSON keeps the whole text
    for flag in ("--gradescope", "--feedback", "--html"):  # what a student can see
        text = written[flag].read_text()
        assert "state=" not in text and "p_random=0.5" not in text, flag
    gradescope = json.loads(written["--gradescope"].read_text())
    shown = [t["output"] for t in gradescope["tests"] if t["visibility"] == "after_published"]
    assert hidden["feedback"] in shown


# --- what the kernel says of the student's code is not taken at its word --------------------------

ALIASED_MSE = """
def mse_loss(pred, target):
    return _average_square(pred, target)
"""


def test_a_library_mse_bound_in_another_cell_is_found(tmp_path):
    path = make_submission(
        tmp_path,
        "aliased-library-mse.ipynb",
        {"mse_loss": ALIASED_MSE},
        early_cells=["import torch.nn.functional as F\n_average_square = F.mse_loss"],
    )
    results = grade(path)
    lost_points = lost(results)
    assert list(lost_points) == ["Q6: mse_loss: written with tensor operations"], lost_points
    assert "mse_loss uses F.mse_loss" in lost_points["Q6: mse_loss: written with tensor operations"]


NO_OUTPUTS = """
import grader_kernel_side.artefact_io as written
written.save = lambda *args, **kwargs: None  # the probes' outputs are never written
"""


def test_checks_whose_outputs_never_came_are_not_reported_as_a_clean_run(tmp_path):
    path = make_submission(tmp_path, "probe-outputs-never-written.ipynb", extra_cells=[NO_OUTPUTS])
    results = grade(path)
    assert results.score == 0
    assert "ran without errors" not in results.execution.message
    assert "check of Q2 could not read what it observed" in results.execution.message


# --- floods on every channel: what the grader keeps is bounded as it arrives -------------------


def graded_from_outside(path, out) -> tuple[float, dict]:
    """Grade `path` with `python -m grader grade` in a process of its own; its peak resident memory
    in MB, read from outside (/proc/PID/status), and its report."""
    from floods_and_hangs import peak_kib

    command = [sys.executable, "-m", "grader", "grade", str(path), "--json", str(out)]
    process = subprocess.Popen(command, stdout=subprocess.DEVNULL)
    peak = 0
    while process.poll() is None:
        peak = max(peak, peak_kib(process.pid))
        time.sleep(0.05)
    return peak / 1024, json.loads(out.read_text())


def test_floods_on_every_channel_keep_the_graders_memory_bounded(tmp_path):
    from floods_and_hangs import (
        MB,
        display_flood,
        fd_flood,
        traceback_flood,
        unread_flood,
        update_flood,
        widget_flood,
    )

    correct, _ = graded_from_outside(
        make_submission(tmp_path, "correct.ipynb"), tmp_path / "c.json"
    )
    floods = [fd_flood(300 * MB), display_flood(300 * MB), update_flood(300 * MB)]
    path = make_submission(
        tmp_path,
        "floods.ipynb",
        extra_cells=[
            *floods,
            widget_flood(300 * MB),
            unread_flood(400 * MB),
            traceback_flood(100 * MB),
        ],
    )
    peak, report = graded_from_outside(path, tmp_path / "f.json")
    # unbounded, the fd flood alone took 350 MB more; the updates of displays and the widgets'
    # state 300 MB more each; what was sent to the stdin and control sockets, all of it
    assert peak - correct < 300, (peak, correct)
    results = GradingResults.from_dict(report)
    check_report(results, "cell_errors")
    assert "not valid (" not in results.execution.message  # (ipywidgets' own kind of message)
    last = len(solution().cells) + 6  # (the traceback flood's cell, the last of six)
    assert [(e.cell, e.kind) for e in results.execution.errors] == [(last, "ValueError")]
    assert "counted and dropped" in results.execution.message
    assert results.score == results.max_score, lost(results)


def test_what_an_output_widget_captures_is_its_cell_s_output_bounded(tmp_path):
    from floods_and_hangs import MB, captured_flood

    path = make_submission(tmp_path, "captured.ipynb", extra_cells=[captured_flood(20 * MB)])
    results = grade(path)
    check_report(results, "ok")
    # (nbclient's mimic of the widget kept what it captured out of the bound, and lost it)
    assert "counted and dropped" in results.execution.message
    assert results.score == results.max_score


# --- a hang costs one deadline ------------------------------------------------------------------


def first_cell_calling(name: str) -> int:
    """The number (from 1) of the solution's first code cell whose statements call `name`."""
    from grader.execution import hangs

    nb = solution()
    cells = [hangs.cell_names(c.source if c.cell_type == "code" else "") for c in nb.cells]
    return next(i + 1 for i, c in enumerate(cells) if hangs.calls(c, name, cells))


@pytest.mark.parametrize("scenario", ["while-true", "signals-blocked"])
def test_a_graded_function_that_hangs_is_waited_on_once(tmp_path, scenario):
    from floods_and_hangs import submission

    path = submission(tmp_path, scenario)
    started = time.monotonic()
    results = grade(path, **FAST)
    elapsed = time.monotonic() - started
    hung = first_cell_calling("simple_policy")
    # one deadline: the cell that hung (a kernel that never answered its interrupt is started
    # again, the cell skipped); the later cells that call it are passed over, saying why
    timeouts = [e.cell for e in results.execution.errors if e.kind == "Timeout"]
    skipped = {c.cell: c.why for c in results.execution.skipped_cells}
    if scenario == "while-true":
        assert timeouts == [hung], results.execution.errors
    else:
        assert not timeouts and skipped[hung] == HUNG, results.execution
    passed_over = [c for c in results.execution.skipped_cells if c.cell != hung]
    assert passed_over and all(
        c.why == f"calls simple_policy, which hung in cell {hung}" for c in passed_over
    ), results.execution.skipped_cells
    assert f"simple_policy hung in cell {hung}" in results.execution.message
    # its probe did not wait on it: its tests say so, the other questions keep their points
    q2 = results.question("Q2")
    assert q2.score == 0 and {t.status for t in q2.tests} == {"timeout"}
    assert all("was not called" in (t.detail or t.feedback) for t in q2.tests), q2.tests
    assert all(full_marks(results, q) for q in ("Q4", "Q5", "Q6")), lost(results)
    # before: each of the later cells that call it waited out its own deadline, and so did Q2's
    # probes; now one cell's deadline (and the wait for a kernel that never answers) at most
    assert elapsed < 120, elapsed
