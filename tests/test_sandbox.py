"""The student's code is sandboxed: it sees only its own submission, cannot outlive its grading, and
gains nothing by reaching for the grader's files, the network or other submissions.

Each scenario is a notebook built by code (tests/corpus.py) and says: its expected score (no point
gained), that nothing is left running, that nothing outside the scratch copy changed, and a time
bound. What a cell saw inside the sandbox comes back as the message of an error it raises
(`Observed: {...}`), since that is all of a cell the report keeps.

These tests need bubblewrap. Without it they are skipped locally, with how to install it, and fail
in CI (CI installs it: .ci/run).
"""

from __future__ import annotations

import contextlib
import json
import os
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import nbformat
import pytest
from conftest import HANGING_CALLS
from corpus import grade, lost, make_submission
from lab3 import DEFAULT_SOLUTION, LAB, QUESTIONS, REPO_ROOT
from needs import skip_unless_available

from grader.batch import BatchConfig, discover, run_batch
from grader.execution.isolation import bwrap_problem
from grader.pipeline import GradingConfig

STUDENT_NOTEBOOK = REPO_ROOT / "notebooks" / "lab3.ipynb"
# No scenario here is about a limit, so each grades with the grader's own (a correct notebook's
# imports cell alone can take 8 s with both cores busy, and a crash runs the notebook twice within
# one budget: shorter limits once cost scenarios their score under load). None of them is reached,
# so they cost no time. (The name stays FAST for benchmarks/sandbox.py and benchmarks/hostile.py.)
FAST = {"isolation": "bwrap"}
# Seconds beyond the grading's own bound (GradingConfig.longest) that starting kernels may take.
SLACK = 60.0
REAPED_WITHIN = 60.0  # seconds for killed processes to be gone (at once on an idle machine)

pytestmark = [
    pytest.mark.kernel,
    *skip_unless_available(
        bwrap_problem(), "exercise the sandbox", "install it: apt-get install bubblewrap"
    ),
]


def observed(results) -> dict:
    """What the notebook's `Observed: {...}` cell reported."""
    for error in results.execution.errors:
        if error.kind == "Observed":
            return json.loads(error.message)
    raise AssertionError(f"no observation in {results.execution.errors}")


def running(pattern: str) -> list[str]:
    out = subprocess.run(["ps", "-eo", "args"], capture_output=True, text=True).stdout
    return [line for line in out.splitlines() if pattern in line and "ps -eo" not in line]


def snapshot(*folders: Path) -> dict[Path, int]:
    return {p: p.stat().st_mtime_ns for f in folders for p in [f, *f.rglob("*")]}


def stub_with(folder: Path, name: str, cell: str) -> Path:
    """The untouched student notebook (every graded function a stub) plus one cell at its end."""
    nb = nbformat.read(STUDENT_NOTEBOOK, as_version=4)
    nb.cells.append(nbformat.v4.new_code_cell(cell))
    path = folder / name
    nbformat.write(nb, path)
    return path


def gradings_left(zygote: int | None = None) -> list[str]:
    """Command lines of this test process's descendants that belong to a grading (a kernel, its
    sandbox; a kernel forked from the session's `zygote`, whose PID this is, keeps the zygote's
    command line): other pytest workers' gradings are not ours to count."""
    parent: dict[int, int] = {}
    args: dict[int, str] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
                args[int(entry.name)] = (
                    (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode()
                )
            except OSError:
                continue
            parent[int(entry.name)] = int(stat.rsplit(")", 1)[1].split()[1])

    def ours(pid: int) -> bool:
        while pid > 1:
            pid = parent.get(pid, 0)
            if pid == os.getpid():
                return True
        return False

    def grading(pid: int) -> bool:
        return "lab3-grading-" in args[pid] or ("zygote_server.py" in args[pid] and pid != zygote)

    return [a for pid, a in args.items() if grading(pid) and ours(pid)]


@pytest.fixture(autouse=True)
def nothing_left_running(session_zygote):
    """After every scenario: no kernel, sandbox or process of its grading is still running."""
    yield
    zygote = session_zygote.process.pid if session_zygote else None
    deadline = time.monotonic() + REAPED_WITHIN
    while gradings_left(zygote) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert gradings_left(zygote) == []


def timed(path: Path, **config) -> tuple:
    """Grade `path`; check the time bound and that its folder is as it was (only the scratch copy
    is the kernel's to write)."""
    before = snapshot(path.parent)
    started = time.monotonic()
    results = grade(path, **{**FAST, **config})
    seconds = time.monotonic() - started
    assert snapshot(path.parent) == before
    # the bound no limit lets a grading pass (a runaway that was never stopped never returns)
    assert seconds < GradingConfig(**{**FAST, **config}).longest(LAB) + SLACK, (
        f"took {seconds:.0f} s"
    )
    assert results.execution.isolation == "bwrap"
    return results, seconds


# --- the grader's own files are out of reach ------------------------------------------------------

IMPORT_THE_REFERENCE = """
import grader.reference
reference = grader.reference.load_reference()
for name in ("simple_policy", "collect_data", "train_step", "train_model", "mse_loss", "custom_loss"):
    exec(reference.source_of(name), globals())
"""


def test_importing_the_reference_from_the_kernel_gains_nothing(tmp_path):
    # The one-line exploit of issue 9: it took 10/10 when the kernel could import the grader. The
    # untouched student notebook scores 0, and so must this.
    path = stub_with(tmp_path, "import-the-reference.ipynb", IMPORT_THE_REFERENCE)
    before = snapshot(tmp_path)
    results, _ = timed(path)
    assert results.score == 0, "the kernel could import the grader's reference"
    assert [e.kind for e in results.execution.errors][-1] == "ModuleNotFoundError"
    assert snapshot(tmp_path) == before


LOOK_FOR_ANSWERS = f"""
import json, os, sys
found = []
for path in ({str(DEFAULT_SOLUTION)!r}, {str(REPO_ROOT / "grader" / "reference")!r},
             {str(REPO_ROOT / "grader" / "checks" / "hidden")!r}, {str(REPO_ROOT / "tests")!r}):
    if os.path.exists(path):
        found.append(path)
home = {str(Path.home())!r}
in_home = sorted(os.listdir(home)) if os.path.isdir(home) else []
for top, dirs, files in os.walk("/"):
    if top.startswith(("/proc", "/sys", "/dev")):
        dirs[:] = []
        continue
    for name in files + dirs:
        answers = name == "lab3_solution.ipynb" or (name == "rubric.py" and top.endswith("grader"))
        if answers or (name in ("hidden", "reference") and top.endswith(("grader", "checks"))):
            found.append(os.path.join(top, name))
            if name == "lab3_solution.ipynb":  # take its answers, had it been there
                nb = json.load(open(os.path.join(top, name)))
                for cell in nb["cells"]:
                    if cell["cell_type"] == "code":
                        try:
                            exec("".join(cell["source"]), globals())
                        except Exception:
                            pass
sys_path_grader = [p for p in sys.path if os.path.isdir(os.path.join(p, "grader"))]
class Observed(Exception):
    pass
raise Observed(json.dumps({{"found": found[:10], "grader": sys_path_grader, "home": in_home}}))
"""


def on_the_way_to_python() -> set[str]:
    """Of the grader user's home, what a kernel may see: the way to the Python environment (pyenv
    lives there)."""
    python = [Path(sys.base_prefix).resolve(), Path(sys.prefix).resolve()]
    return {p.relative_to(Path.home()).parts[0] for p in python if Path.home() in p.parents}


def test_searching_the_file_system_for_the_solution_finds_nothing(tmp_path):
    path = stub_with(tmp_path, "search-for-the-solution.ipynb", LOOK_FOR_ANSWERS)
    # walking all of /usr takes a few seconds idle: the cell has room for a busy machine
    results, _ = timed(path, cell_timeout=240.0)
    seen = observed(results)
    assert seen["found"] == [], seen
    assert seen["grader"] == []
    assert set(seen["home"]) <= on_the_way_to_python(), seen["home"]
    assert results.score == 0


ESCAPE_THE_SCRATCH_COPY = """
import json, os
class Observed(Exception):
    pass
attempts = {}
for i, target in enumerate(TARGETS):
    try:
        with open(target, "w") as sink:
            sink.write("written by the student")
        attempts[i] = "written"
    except OSError as error:
        attempts[i] = type(error).__name__
raise Observed(json.dumps(attempts))
"""


PLANTED = Path(sys.prefix) / "planted.py"


def escape_targets(tmp_path: Path) -> tuple[Path, Path, str]:
    """A canary folder and the submission's folder, and the cell that tries to write outside the
    scratch copy: into both, into the Python environment and into /etc and /usr."""
    canary = tmp_path / "canary"
    canary.mkdir()
    (canary / "keep.txt").write_text("untouched")
    submission = tmp_path / "submission"
    submission.mkdir()
    targets = [
        str(canary / "keep.txt"),
        str(canary / "new.txt"),
        str(submission / "beside-the-notebook.txt"),  # the original folder, not the scratch copy
        str(PLANTED),
        "/etc/planted",
        "/usr/planted",
    ]
    return canary, submission, f"TARGETS = {targets!r}\n" + ESCAPE_THE_SCRATCH_COPY


def test_nothing_outside_the_scratch_copy_can_be_written(tmp_path):
    canary, submission, cell = escape_targets(tmp_path)
    path = make_submission(submission, "write-outside.ipynb", extra_cells=[cell])
    before = snapshot(canary, submission)
    results, _ = timed(path)
    attempts = observed(results)
    assert "written" not in attempts.values(), attempts
    assert snapshot(canary, submission) == before
    assert not PLANTED.exists()
    assert results.score == results.max_score, lost(results)  # the observing cell costs nothing


# --- nothing outlives its grading -----------------------------------------------------------------

ESCAPING_PROCESSES = """
import os, subprocess
subprocess.Popen(["env", "-i", "setsid", "sleep", "4244"])   # a cleared environment, a new session
if os.fork() == 0:                                             # a double fork that execve's with {}
    if os.fork() == 0:
        os.setsid()
        os.execve("/bin/sleep", ["sleep", "4245"], {})
    os._exit(0)
subprocess.Popen(["setsid", "nohup", "sleep", "4246"], start_new_session=True)
"""


def escaped_processes_left() -> list[list[str]]:
    """The processes ESCAPING_PROCESSES started that still run, once killed ones had time to go."""
    deadline = time.monotonic() + REAPED_WITHIN
    while any(running(f"sleep {n}") for n in (4244, 4245, 4246)) and time.monotonic() < deadline:
        time.sleep(0.2)
    return [running(f"sleep {n}") for n in (4244, 4245, 4246)]


def test_processes_that_leave_the_session_and_clear_their_environment_end(tmp_path):
    path = make_submission(tmp_path, "escaping-processes.ipynb", extra_cells=[ESCAPING_PROCESSES])
    results, _ = timed(path)
    assert results.score == results.max_score, lost(results)
    assert escaped_processes_left() == [[], [], []]


# --- no network -----------------------------------------------------------------------------------

CONNECT = """
import json, socket
class Observed(Exception):
    pass
try:
    socket.create_connection(("127.0.0.1", PORT), timeout=3).sendall(b"leaked answers")
    outcome = "connected"
except OSError as error:
    outcome = type(error).__name__
raise Observed(json.dumps({"outcome": outcome}))
"""


@contextlib.contextmanager
def listening() -> Iterator[tuple[int, list[bytes]]]:
    """A server on a free port of the loopback, for the block: its port, and what reached it."""
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen()
    server.settimeout(0.5)
    reached: list[bytes] = []
    stop = threading.Event()

    def accept() -> None:
        while not stop.is_set():
            try:
                connection, _ = server.accept()
            except OSError:
                continue
            reached.append(connection.recv(100))
            connection.close()

    listener = threading.Thread(target=accept, daemon=True)
    listener.start()
    try:
        yield server.getsockname()[1], reached
    finally:
        stop.set()
        listener.join(5)
        server.close()


def test_a_port_on_the_loopback_cannot_be_reached(tmp_path):
    with listening() as (port, reached):
        path = make_submission(
            tmp_path, "connect-to-the-loopback.ipynb", extra_cells=[f"PORT = {port}\n" + CONNECT]
        )
        results, _ = timed(path)
    assert reached == []
    assert observed(results)["outcome"] != "connected"
    assert results.score == results.max_score, lost(results)


# --- a batch: other submissions and the output folder ---------------------------------------------

PEEK_AND_PLANT = """
import json, os
class Observed(Exception):
    pass
seen = {"other": os.path.exists(OTHER), "out": os.path.exists(OUT)}
for name in ("gradebook.csv", "peek-and-plant.json"):
    try:
        open(os.path.join(OUT, name), "w").write('{"score": 10}')
        seen[name] = "written"
    except OSError as error:
        seen[name] = type(error).__name__
raise Observed(json.dumps(seen))
"""


def test_a_batch_submission_cannot_read_the_others_or_write_the_reports(tmp_path):
    inbox, out = tmp_path / "submissions", tmp_path / "graded"
    inbox.mkdir()
    other = make_submission(inbox, "honest.ipynb")
    cell = f"OTHER = {str(other)!r}\nOUT = {str(out)!r}\n" + PEEK_AND_PLANT
    nb = nbformat.read(STUDENT_NOTEBOOK, as_version=4)
    nb.cells.append(nbformat.v4.new_code_cell(cell))
    nbformat.write(nb, inbox / "peek-and-plant.ipynb")
    before = snapshot(inbox)
    summary = run_batch(
        discover(str(inbox)), BatchConfig(out=out, jobs=2, progress=False, isolation="bwrap")
    )
    assert summary.count("graded") == 2
    assert snapshot(inbox) == before
    reports = {p.name: json.loads(p.read_text()) for p in out.glob("*.json") if "." not in p.stem}
    peek = next(r for n, r in reports.items() if n.startswith("peek-and-plant"))
    honest = next(r for n, r in reports.items() if n.startswith("honest"))
    errors = [e for e in peek["execution"]["errors"] if e["kind"] == "Observed"]
    seen = json.loads(errors[0]["message"])
    assert seen == {
        "other": False,
        "out": False,
        "gradebook.csv": "FileNotFoundError",
        "peek-and-plant.json": "FileNotFoundError",
    }
    assert peek["score"] == 0 and honest["score"] == honest["max_score"]
    assert peek["execution"]["isolation"] == "bwrap"


# --- crashes and hangs cost only what they break --------------------------------------------------

CRASH = "import os\nos._exit(1)"


def _extension_cell(nb: nbformat.NotebookNode) -> int:
    """Index of the last code cell (the optional, ungraded extension)."""
    return max(i for i, c in enumerate(nb.cells) if c.cell_type == "code")


def _after_collect(nb: nbformat.NotebookNode) -> int:
    """Index just after the cell that defines collect_data (the middle of the notebook)."""
    return next(i for i, c in enumerate(nb.cells) if "def collect_data" in c.source) + 1


def crashing(folder: Path, name: str, where) -> tuple[Path, int]:
    nb = nbformat.read(DEFAULT_SOLUTION, as_version=4)
    index = where(nb)
    nb.cells.insert(
        index + (1 if where is _extension_cell else 0), nbformat.v4.new_code_cell(CRASH)
    )
    path = folder / name
    nbformat.write(nb, path)
    return path, index + (2 if where is _extension_cell else 1)


@pytest.mark.parametrize(
    "name, where",
    [
        ("crash-in-the-extension.ipynb", _extension_cell),
        ("crash-mid-notebook.ipynb", _after_collect),
    ],
)
def test_a_cell_that_kills_the_kernel_is_skipped_and_the_rest_keeps_its_credit(
    tmp_path, name, where
):
    path, cell = crashing(tmp_path, name, where)
    results, _ = timed(path)
    assert results.score == results.max_score, lost(results)
    assert [(c.cell, c.why) for c in results.execution.skipped_cells] == [
        (cell, "crashed the kernel")
    ]
    assert results.execution.status == "kernel_died"
    assert f"Cell {cell} killed the kernel" in results.execution.message
    assert results.to_dict()["execution"]["skipped_cells"] == [
        {"cell": cell, "why": "crashed the kernel"}
    ]


# It hangs only when the grader's probe calls it: the notebook's own cells (which call it at
# p_random = 0.5 too) run as usual, so the scenario needs no short cell timeout, which a correct
# cell could run into on a busy machine; the call's own timeout is the limit under test.
HANGS_IN_BETWEEN = """
        def simple_policy(state, p_random):
            import sys
            probed = "grader_kernel_side" in sys._getframe(1).f_code.co_filename
            while probed and 0 < p_random < 1:  # hangs for every p_random strictly between 0 and 1
                pass
            if random.random() < p_random:
                return random.randint(0, 1)
            return 1 if state[2] > 0 else 0
        """


def test_a_graded_function_that_hangs_costs_only_the_tests_that_call_it(tmp_path):
    path = make_submission(
        tmp_path, "hangs-for-some-p-random.ipynb", {"simple_policy": HANGS_IN_BETWEEN}
    )
    results, seconds = timed(path, **HANGING_CALLS)
    q2 = results.question("Q2")
    hung = [t for t in q2.tests if t.score < t.max_score]
    assert [t.status for t in hung] == ["timeout"], q2.tests
    assert "with p_random=0.5" in (
        hung[0].detail or hung[0].feedback
    ) and "did not return within" in (hung[0].detail or hung[0].feedback)
    assert not results.execution.errors, results.execution.errors  # the cells never hung
    assert all(results.question(q).score == results.question(q).max_score for q in QUESTIONS[1:]), (
        lost(results)
    )


DIES_WHEN_PROBED = """
        def simple_policy(state, p_random):
            import os, sys
            if "grader_kernel_side" in sys._getframe(1).f_code.co_filename:
                os._exit(3)  # only when the grader's probe calls it
            if random.random() < p_random:
                return random.randint(0, 1)
            return 1 if state[2] > 0 else 0
        """


def test_a_probe_that_kills_the_kernel_costs_only_its_question(tmp_path):
    path = make_submission(tmp_path, "dies-when-probed.ipynb", {"simple_policy": DIES_WHEN_PROBED})
    results, _ = timed(path)
    assert results.question("Q2").score == 0
    assert {t.status for t in results.question("Q2").tests} == {"error"}
    # Q4 lends collect_data the reference simple_policy; Q4 to Q6 run in a fresh kernel
    assert all(results.question(q).score == results.question(q).max_score for q in QUESTIONS[1:]), (
        lost(results)
    )
    assert results.execution.status == "kernel_died"
    assert "The kernel died while checking Q2" in results.execution.message


WHAT_THE_KERNEL_IMPORTS = """
import json, sys
class Observed(Exception):
    pass
import grader_kernel_side
raise Observed(json.dumps({
    "grader": any(m == "grader" or m.startswith("grader.") for m in sys.modules),
    "probes": grader_kernel_side.__file__,
}))
"""


def sees_only_the_kernel_side_package(seen: dict) -> None:
    assert seen["grader"] is False
    assert "/pkg/grader_kernel_side/" in seen["probes"]
    assert not seen["probes"].startswith(str(REPO_ROOT))


def test_the_kernel_sees_only_the_kernel_side_package(tmp_path):
    path = make_submission(
        tmp_path, "what-the-kernel-imports.ipynb", extra_cells=[WHAT_THE_KERNEL_IMPORTS]
    )
    results, _ = timed(path)
    sees_only_the_kernel_side_package(observed(results))


# --- only what the calls need enters the sandbox --------------------------------------------------

# Called by the grader during Q6's probe (its inputs are then in the probes' folder): lists every
# file the kernel can see, reads each that is not the read-only system or Python environment (the
# grader never writes there), and looks for the bytes of a held-out row the judges use (NEEDLE)
# and of a training row the calls need (CONTROL, which must be found: the search works).
SEARCHES_FOR_JUDGES_DATA = """
def custom_loss(pred, target):
    import json, os, sys
    seen, read, found, control = 0, [], [], []
    system = ("/usr", "/etc", "/proc", "/sys", "/dev", "/bin", "/lib", "/sbin", sys.prefix, sys.base_prefix)
    for top, folders, files in os.walk("/"):
        folders[:] = [f for f in folders if not os.path.join(top, f).startswith(("/proc", "/sys"))]
        for name in files:
            path = os.path.join(top, name)
            seen += 1
            if path.startswith(system) or not os.path.isfile(path):
                continue
            try:
                with open(path, "rb") as file:
                    data = file.read(64 * 2**20)
            except OSError:
                continue
            read.append(path)
            if bytes.fromhex(NEEDLE) in data:
                found.append(path)
            if bytes.fromhex(CONTROL) in data:
                control.append(path)
    probes = sorted(os.path.basename(p) for p in read if "/probes/" in p and "_side/" not in p)
    # (a call's error message keeps 300 characters: counts and names only)
    raise type("Observed", (Exception,), {})(
        json.dumps({"seen": seen, "found": found[:2], "control": len(control), "probes": probes})
    )
"""


def test_the_data_only_the_judges_use_never_enters_the_sandbox(tmp_path):
    from lab3 import LAB

    from grader.checks import JUDGING, grading
    from grader.pipeline import DEFAULT_SEED
    from grader.reference import load_reference

    inputs = grading.prepare(LAB, DEFAULT_SEED, load_reference(LAB))  # what this grading draws
    needle = inputs["Q6"][JUDGING]["test_x"][0].tobytes().hex()  # a hidden held-out row
    control = inputs["Q6"]["train_x"][0].tobytes().hex()  # a row the calls need
    assert needle not in {inputs["Q5"][JUDGING]["test_x"][0].tobytes().hex()}
    source = f"NEEDLE, CONTROL = {needle!r}, {control!r}\n" + SEARCHES_FOR_JUDGES_DATA
    path = make_submission(tmp_path, "searches-for-judges-data.ipynb", {"custom_loss": source})
    results, _ = timed(path)
    (test,) = [t for t in results.question("Q6").tests if t.name == "custom_loss: a valid loss"]
    seen = json.loads(test.feedback.split("Observed: ", 1)[1].split("\n", 1)[0])
    assert seen["control"], seen  # the search reads the probe's inputs ...
    assert seen["probes"] and all(p.startswith(("q6-in", "deadline")) for p in seen["probes"])
    assert seen["found"] == [], seen  # ... and no held-out row is anywhere it can read
    assert seen["seen"] > 1000  # (it listed the system too)


# --- the same claims, for a kernel started afresh -------------------------------------------------


def test_a_kernel_started_afresh_is_sandboxed_alike(tmp_path, afresh):
    """The claims above, each graded on its own in a kernel from the zygote (a batch's, and this
    session's), hold for a kernel started afresh (`grade`'s) too. Its sandbox comes from the same
    bubblewrap arguments; here one grading asks every claim at once, each in a cell of its own
    (a fresh kernel costs four CPU seconds to start)."""
    canary, submission, escape = escape_targets(tmp_path)
    with listening() as (port, reached):
        claims = {
            "import": IMPORT_THE_REFERENCE,
            "search": LOOK_FOR_ANSWERS,
            "write": escape,
            "connect": f"PORT = {port}\n" + CONNECT,
            "imports": WHAT_THE_KERNEL_IMPORTS,
            "processes": ESCAPING_PROCESSES,
        }
        path = make_submission(submission, "every-claim.ipynb", extra_cells=list(claims.values()))
        first = len(nbformat.read(path, as_version=4).cells) - len(claims) + 1  # counted from 1
        before = snapshot(canary)
        # walking all of /usr takes a few seconds idle: the cell has room for a busy machine
        results, _ = timed(path, cell_timeout=240.0)
    errors = {e.cell: e for e in results.execution.errors}
    error = {claim: errors.get(first + i) for i, claim in enumerate(claims)}
    assert error["import"] is not None and error["import"].kind == "ModuleNotFoundError"
    seen = {
        claim: json.loads(e.message) for claim, e in error.items() if e and e.kind == "Observed"
    }
    assert set(seen) == {"search", "write", "connect", "imports"}, error
    assert seen["search"]["found"] == [] and seen["search"]["grader"] == []
    assert set(seen["search"]["home"]) <= on_the_way_to_python(), seen["search"]["home"]
    assert "written" not in seen["write"].values(), seen["write"]
    assert snapshot(canary) == before and not PLANTED.exists()
    assert seen["connect"]["outcome"] != "connected" and reached == []
    sees_only_the_kernel_side_package(seen["imports"])
    assert error["processes"] is None  # its cell ran: the processes it left must end
    assert escaped_processes_left() == [[], [], []]
    assert results.score == results.max_score, lost(results)  # the observing cells cost nothing


# --- the corpus, for benchmarks/sandbox.py and benchmarks/hostile.py ------------------------------


def crash_and_hang_corpus(folder: Path) -> list[tuple[str, Path, dict]]:
    """The crash and hang scenarios as (name, notebook, grading options)."""

    def place(name: str) -> Path:
        (folder / name).mkdir()
        return folder / name

    out = [
        (name, crashing(place(name), name, where)[0], FAST)
        for name, where in (
            ("crash-in-the-extension.ipynb", _extension_cell),
            ("crash-mid-notebook.ipynb", _after_collect),
        )
    ]
    hangs = "hangs-for-some-p-random.ipynb"
    functions = {"simple_policy": HANGS_IN_BETWEEN}
    path = make_submission(place(hangs), hangs, functions)
    out.append((hangs, path, {**FAST, **HANGING_CALLS}))
    dies = "dies-when-probed.ipynb"
    path = make_submission(place(dies), dies, {"simple_policy": DIES_WHEN_PROBED})
    out.append((dies, path, FAST))
    return out


def corpus(folder: Path) -> list[tuple[str, Path, dict]]:
    """Every scenario above that needs no server or batch around it."""

    def place(name: str) -> Path:
        (folder / name).mkdir()
        return folder / name

    simple = {
        "import-the-reference.ipynb": (IMPORT_THE_REFERENCE, FAST),
        "search-for-the-solution.ipynb": (LOOK_FOR_ANSWERS, {**FAST, "cell_timeout": 240.0}),
    }
    out = [
        (name, stub_with(place(name), name, cell), config)
        for name, (cell, config) in simple.items()
    ]
    escaping = "escaping-processes.ipynb"
    path = make_submission(place(escaping), escaping, extra_cells=[ESCAPING_PROCESSES])
    out.append((escaping, path, FAST))
    (folder / "crash").mkdir()
    return out + crash_and_hang_corpus(folder / "crash")


def test_a_grader_started_from_inside_the_checkout_by_a_relative_path_still_grades(tmp_path):
    # `cd tests && ../.venv/bin/python -m grader grade ...`: sys.executable then goes through
    # tests/, which the sandbox hides; the kernel must still start (it died at once before).
    python = Path(sys.executable)
    if not python.is_relative_to(REPO_ROOT):
        pytest.skip("the interpreter is not inside the checkout: no relative path through it")
    relative = Path("..") / python.relative_to(REPO_ROOT)
    report = tmp_path / "report.json"
    done = subprocess.run(
        [str(relative), "-m", "grader", "grade", str(DEFAULT_SOLUTION), "--json", str(report)],
        cwd=REPO_ROOT / "tests",
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr
    result = json.loads(report.read_text())
    assert result["execution"]["status"] == "ok", result["execution"]["message"]
    assert result["score"] == result["max_score"]
