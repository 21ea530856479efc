import os
import subprocess
import sys
from pathlib import Path

# Headless everywhere: pygame draws off-screen, matplotlib needs no display.
os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("MPLBACKEND", "Agg")
sys.path.insert(0, str(Path(__file__).parent))

from grader.execution.imports import skip_slow_optional_imports  # noqa: E402

skip_slow_optional_imports()  # as the grader's command line does, before nbformat is imported

import pytest  # noqa: E402

from grader.execution import kernel  # noqa: E402
from grader.execution.zygote import OFF, ZYGOTE_VARIABLE, Zygote, zygote_problem  # noqa: E402
from grader.model.lab import load_lab  # noqa: E402

# Whether this test session's kernels come from a zygote (see `session_zygote`): the scenarios
# that run into a cell's time limit on purpose size it by what a correct cell then takes.
KERNELS_FROM_ZYGOTE = zygote_problem() is None
STARTED_ZYGOTE = pytest.StashKey["Zygote"]()
# For the scenarios whose graded function hangs on purpose: a quarter of the grader's probe time.
# The pipeline shrinks each call's timeout alike (simple_policy's 10 s a call become 2.5 s, where a
# correct call takes microseconds on any machine), so each hang holds a core 2.5 s, not 10.
HANGING_CALLS = {"probe_timeout": 15.0}
# Seconds a kernel that can never answer again is given after its interrupt: past nbclient's own
# 4 s wait for the interrupted cell's output, so the grader's wait is still the one under test.
NEVER_ANSWERS_WAIT = 5


def pytest_sessionstart(session: pytest.Session) -> None:
    """Start this test process's zygote before the tests are collected, so that its imports
    overlap the collection's (an xdist controller runs no test and starts none, nor does a
    --collect-only session: the course workflow's test step as tests/test_documented_commands.py
    runs it, 3.5 CPU-seconds of imports for nothing)."""
    config = session.config
    controller = getattr(config.option, "numprocesses", None) and not hasattr(config, "workerinput")
    if KERNELS_FROM_ZYGOTE and not controller and not config.option.collectonly:
        config.stash[STARTED_ZYGOTE] = Zygote(load_lab().preload, os.environ)


def pytest_sessionfinish(session: pytest.Session) -> None:
    """Close the zygote the session started, whether or not a test used it (a collection error):
    its folder goes with it."""
    zygote = session.config.stash.get(STARTED_ZYGOTE, None)
    if zygote is not None:
        zygote.close()


@pytest.fixture(scope="session", autouse=True)
def session_zygote(pytestconfig):
    """One zygote per test process, as a batch has one: every grading the tests start (in this
    process or in a `python -m grader` it runs) forks its kernels from it, without importing torch
    and gymnasium again each time. Where none can run (not root, no bubblewrap) kernels start
    afresh. Tests of the fresh start use the `afresh` fixture; GRADER_ZYGOTE=off turns it off.
    A zygote that fails to start where one can run fails the session: the grader would quietly
    lose it too."""
    zygote = pytestconfig.stash.get(STARTED_ZYGOTE, None)
    if zygote is None:
        yield None
        return
    zygote.wait_ready()
    os.environ[ZYGOTE_VARIABLE] = zygote.socket
    try:
        yield zygote
    finally:  # (pytest_sessionfinish closes it)
        os.environ.pop(ZYGOTE_VARIABLE, None)


@pytest.fixture
def afresh(monkeypatch):
    """Kernels start afresh in this test, as `grade` starts them (no zygote)."""
    monkeypatch.setenv(ZYGOTE_VARIABLE, OFF)


@pytest.fixture
def never_answers(monkeypatch):
    """This scenario's kernel cannot answer after its interrupt (it ignores it, or its replies are
    broken): it is restarted whatever the wait, so the wait is NEVER_ANSWERS_WAIT, not the grader's
    RESPONSE_TIMEOUT, which is there for live kernels on a busy machine."""
    monkeypatch.setattr(kernel, "RESPONSE_TIMEOUT", NEVER_ANSWERS_WAIT)


# ---- tests that start kernels are marked so -----------------------------------------------------

# What a started process's command line holds when it is a kernel, a grader or a notebook server.
KERNEL_PROCESSES = (
    "ipykernel",
    "-m grader",
    "grader.cli",
    "zygote_server",
    "run_autograder",
    "jupyter",
    "chromedriver",
)
KERNEL_MARKERS = ("kernel", "browser", "slow")


@pytest.fixture(autouse=True)
def kernels_only_where_marked(request, monkeypatch):
    """A test not marked `kernel` (or browser, or slow) that starts a kernel, a grader process or
    a notebook server fails at once, naming it: `make check` leaves the marked ones out, so an
    unmarked test that started one would slow the fast loop, or fail there."""
    if any(request.node.get_closest_marker(name) for name in KERNEL_MARKERS):
        yield
        return
    original = subprocess.Popen.__init__
    started: list[str] = []

    def guarded(self, args, *rest, **options):
        shown = args if isinstance(args, (str, bytes)) else " ".join(map(str, args))
        shown = shown.decode() if isinstance(shown, bytes) else shown
        if any(name in shown for name in KERNEL_PROCESSES):
            started.append(shown[:100])  # (the code under test may catch the error below)
            raise AssertionError(f"{request.node.nodeid} starts `{shown[:100]}`")
        original(self, args, *rest, **options)

    monkeypatch.setattr(subprocess.Popen, "__init__", guarded)
    yield
    if started:
        pytest.fail(f"this test starts `{started[0]}`: mark it @pytest.mark.kernel", False)
