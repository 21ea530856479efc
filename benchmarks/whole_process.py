"""Issues 11 and 31: `python -m grader grade` of the solution against a bare nbclient run, as whole
processes; where one grading's time goes, phase by phase, beside the bare run's; and what a batch
costs a submission.

1. Interleaved pairs (bare, grade, bare, grade, ...; `--lean` adds the bare run without
   rfc3987_syntax): each run is a fresh process in a cgroup of its own (cpuacct, v1 or v2), so its
   CPU counts every process it started, the sandboxed kernel too, although the kernel is killed with
   its sandbox and never reaches the grader's RUSAGE_CHILDREN. Without a writable cgroup the CPU is
   the machine's, from /proc/stat deltas: measure on an idle machine then. The grade's CPU is split
   into the kernel's (sampled from /proc while it runs) and the rest, the grader's.
2. One grading and one bare run, each instrumented in a child process of this one: python's start,
   the imports, the isolation and the cgroup, the kernel's start, each cell, each question's probe,
   the wait for the reference and the inputs (prepared in a thread meanwhile), the judging, the
   reports, the kernel's end and the process's exit; each phase with its wall time, the grader's
   CPU in it (its main thread's) and the kernel's; then both side by side by kind of phase.
3. A batch of `--batch` copies of the solution at `-j --jobs`: its CPU a submission, every process
   of it (the batch, its forkserver and workers, the zygote, the kernels), split into the kernels'
   (and the zygote's) and the grader's own. Then a class of as many real, varied submissions
   (tests/varied_class.py: the solution, single mistakes, a stub, errors, blank answers, repeated
   to `--batch`), measured alike: its CPU a submission and that over the copies'.

The LAST line holds the figures of issue 31: grade/bare (median wall of the pairs), the batch's
CPU seconds a submission, and the varied class's with its ratio to it. `--quick` (what CI runs):
one pair and a batch of QUICK_BATCH, no phases, no varied class (`--varied` adds it); it exits 1
only on a gross regression, when a figure is over twice its RECORDED value (this machine's, in the
closing note of issue 31), never on noise.

Run: .venv/bin/python benchmarks/whole_process.py [--pairs 5] [--batch 40] [--jobs 2] [--no-phases]
     [--quick [--varied]]          (make bench: the whole of it)
"""

from __future__ import annotations

import time

STARTED = time.time()  # first, for the child's start-up figure

import argparse  # noqa: E402
import contextlib  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import os  # noqa: E402
import re  # noqa: E402
import shutil  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import threading  # noqa: E402
import uuid  # noqa: E402
from collections.abc import Iterator  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SOLUTION = ROOT / "solutions" / "lab3_solution.ipynb"
BARE = (
    "import sys, tempfile, nbformat\n"
    "from nbclient import NotebookClient\n"
    "SOURCE = \"import torch\\nimport gymnasium as gym\\nenv = gym.make('CartPole-v1')\\n"
    'env.reset(seed=0)"\n'
    "nb = nbformat.v4.new_notebook(cells=[nbformat.v4.new_code_cell(SOURCE)])\n"
    'nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", '
    '"language": "python"}\n'
    "with tempfile.TemporaryDirectory() as d:\n"
    '    NotebookClient(nb, kernel_name="python3", resources={"metadata": {"path": d}}).execute()\n'
)
TICK = os.sysconf("SC_CLK_TCK")
SAMPLE_EVERY = 0.02  # seconds between samples of the kernel's CPU
KERNELS = "kernels and zygote"  # the kind of process that runs the students' code


# ---- CPU accounting ------------------------------------------------------------------------------


def machine_cpu() -> float:
    """CPU seconds the whole machine has spent busy since it started (every core and process)."""
    fields = [int(v) for v in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]]
    return (sum(fields) - fields[3] - fields[4]) / TICK  # all but idle and iowait


class Cgroup:
    """A fresh cgroup for one run: what it and every process it starts spend, however they end."""

    def __init__(self, folder: Path, usage: str) -> None:
        self.folder, self._usage = folder, usage

    @staticmethod
    def make() -> Cgroup | None:
        name = f"lab3-bench-{uuid.uuid4().hex[:8]}"
        for parent, usage in (
            (Path("/sys/fs/cgroup/cpuacct"), "cpuacct.usage"),  # v1: nanoseconds
            (Path("/sys/fs/cgroup"), "cpu.stat"),  # v2: usage_usec
            (Path("/sys/fs/cgroup/unified"), "cpu.stat"),
        ):
            if not (parent / usage).exists() and not (parent / "cgroup.procs").exists():
                continue
            try:
                (parent / name).mkdir()
            except OSError:
                continue
            if (parent / name / usage).exists():
                return Cgroup(parent / name, usage)
            (parent / name).rmdir()
        return None

    @staticmethod
    def available() -> bool:
        cgroup = Cgroup.make()
        if cgroup is not None:
            cgroup.remove()
        return cgroup is not None

    def enter(self) -> None:  # a Popen preexec_fn: the child joins before it runs anything
        (self.folder / "cgroup.procs").write_text(str(os.getpid()))

    def pids(self) -> list[int]:
        """Every process in it, those of the cgroups below it too (a grading's own, v2)."""
        found = []
        for folder, _, _ in os.walk(self.folder):  # (a grading's cgroup may go meanwhile)
            with contextlib.suppress(OSError, ValueError):
                found += [int(p) for p in Path(folder, "cgroup.procs").read_text().split()]
        return list(dict.fromkeys(found))

    def cpu(self) -> float:
        text = (self.folder / self._usage).read_text()
        if self._usage == "cpuacct.usage":
            return int(text) / 1e9
        return int(dict(line.split() for line in text.splitlines())["usage_usec"]) / 1e6

    def remove(self) -> None:
        with contextlib.suppress(OSError):
            self.folder.rmdir()


def _stat(pid: int) -> list[str] | None:
    """/proc/PID/stat's fields after the command's name (pid, command: fields 1 and 2; these from
    3, state), None once the process is gone."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None


def _cmdline(pid: int) -> bytes | None:
    """The process's command line (NUL-separated; empty for a zombie), None once it is gone."""
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return None


def _cpu_of(pid: int) -> float | None:
    """The CPU one process has used so far (its threads included), None once it is gone: the
    larger of utime + stime (whole clock ticks, rounded down: 10 ms lost a process on average,
    dead threads included) and its live threads' run times in nanoseconds (schedstat)."""
    fields = _stat(pid)
    if fields is None:
        return None
    ticks = (int(fields[11]) + int(fields[12])) / TICK
    nanoseconds = 0
    with contextlib.suppress(OSError, ValueError, IndexError):
        for task in os.scandir(f"/proc/{pid}/task"):
            with contextlib.suppress(OSError):
                nanoseconds += int(Path(task.path, "schedstat").read_text().split()[0])
    return max(ticks, nanoseconds / 1e9)


def _reaped_cpu(pid: int) -> float:
    """The CPU of the children a process has reaped, theirs in turn included (cutime + cstime:
    whole clock ticks, of the sum, not of each child); 0 once it is gone."""
    fields = _stat(pid)
    return 0.0 if fields is None else (int(fields[13]) + int(fields[14])) / TICK


def _parent(pid: int) -> int | None:
    fields = _stat(pid)
    return None if fields is None else int(fields[1])


def _forked_from_zygote(cmdline: bytes | None) -> bool:
    """The zygote, or a process forked from it (its kernels, and the child that puts each into
    its sandbox): they keep the zygote's command line."""
    return cmdline is not None and b"zygote_server.py" in cmdline


def _runs_a_kernel(cmdline: bytes | None) -> bool:
    """A kernel, or the zygote that forks them (its kernels keep its command line; its own
    imports, made once, are the kernels' too)."""
    return cmdline is not None and (
        b"ipykernel_launcher" in cmdline or b"zygote_server.py" in cmdline
    )


def _is_kernel(pid: int) -> bool:
    return _runs_a_kernel(_cmdline(pid))


def _kind(pid: int, cmdline: bytes | None) -> str:
    """What a process of a grading or a batch is, by its command line (a forked worker keeps its
    forkserver's, told apart by its parent's; a zygote's kernel keeps its zygote's)."""
    if not cmdline:  # it is gone, or has ended (a zombie): it was what it was last seen as
        return "gone"
    if _runs_a_kernel(cmdline):
        return KERNELS
    if b"multiprocessing.forkserver" in cmdline:
        parent = _parent(pid)
        above = None if parent is None else _cmdline(parent)
        if above is None:
            return "gone"
        return "workers" if b"multiprocessing.forkserver" in above else "forkserver"
    if cmdline.split(b"\0", 1)[0].endswith(b"bwrap"):
        return "bubblewrap"
    if b"\0-I\0-S\0-c\0" in cmdline or cmdline.startswith((b"tail\0--pid=", b"/bin/sh\0-c\0read")):
        return "sandbox placeholders"  # (Python's before 4f2dab1, then a shell that becomes tail)
    if b"\0grader\0" in cmdline:
        return "grader command"
    return "other: " + cmdline.replace(b"\0", b" ").decode(errors="replace")[:60]


class KernelSampler(threading.Thread):
    """Samples the CPU of every process in a cgroup until stopped: the kernels' CPU, and every
    process's by its kind (the cgroup's total counts all of it).

    A kernel a zygote forked is its zygote's child once it runs (the zygote is their subreaper)
    and is reaped by it when it ends: the zygote's own CPU and its reaped children's (cutime,
    cstime) then hold the kernel's whole CPU, to its last instruction, and that of the child that
    put it into its sandbox. Each round reads the zygotes first, then the live processes forked
    from them (a kernel reaped in between is missed in that round, never counted twice); the
    zygotes' side is the largest round's sum. A kernel started without a zygote (bubblewrap
    exec'ing `ipykernel_launcher`) counts to its last sample (up to SAMPLE_EVERY of it missed)."""

    def __init__(self, cgroup: Cgroup) -> None:
        super().__init__(daemon=True)
        self.cgroup, self.done = cgroup, threading.Event()
        self.seen: dict[int, float] = {}  # kernels without a zygote: each one's last sample
        self.zygotes_side = 0.0  # the zygotes, their live forks and all they have reaped
        self.every: dict[int, tuple[str, float]] = {}

    def run(self) -> None:
        while not self.done.wait(SAMPLE_EVERY):
            # (each command line read again each round: a kernel is bwrap's fork until it has
            # exec'd python)
            cmdlines = {pid: _cmdline(pid) for pid in self.cgroup.pids()}
            side = {pid for pid, cmdline in cmdlines.items() if _forked_from_zygote(cmdline)}
            zygotes = [pid for pid in side if _parent(pid) not in side]
            round_total = sum(_reaped_cpu(pid) for pid in zygotes)  # first: see above
            for pid, cmdline in cmdlines.items():
                cpu = _cpu_of(pid)
                if cpu is None:
                    continue
                kind = _kind(pid, cmdline)
                if kind != "gone":
                    self.every[pid] = (kind, max(cpu, self.every.get(pid, ("", 0.0))[1]))
                if pid in side:
                    round_total += cpu
                elif pid in self.seen or _runs_a_kernel(cmdline):
                    self.seen[pid] = max(cpu, self.seen.get(pid, 0.0))
            self.zygotes_side = max(self.zygotes_side, round_total)

    def total(self) -> float:
        self.done.set()
        self.join()
        return self.zygotes_side + sum(self.seen.values())

    def kinds(self) -> dict[str, float]:
        """CPU seconds by kind of process, as last sampled; the kernels' as `total` has them."""
        found: dict[str, float] = {}
        for kind, cpu in self.every.values():
            found[kind] = found.get(kind, 0.0) + cpu
        if KERNELS in found:
            found[KERNELS] = self.zygotes_side + sum(self.seen.values())
        return found


def run_measured(
    argv: list[str], cwd: Path, extra_env: dict[str, str] | None = None
) -> dict[str, float]:
    """Wall, CPU (all of it) and kernel CPU of one whole process."""
    env = {**os.environ, "SDL_VIDEODRIVER": "dummy", "MPLBACKEND": "Agg", **(extra_env or {})}
    cgroup = Cgroup.make()
    sampler = KernelSampler(cgroup) if cgroup else None
    machine = machine_cpu()
    started = time.perf_counter()
    if sampler:
        sampler.start()
    done = subprocess.run(
        argv, cwd=cwd, env=env, capture_output=True, text=True, preexec_fn=cgroup and cgroup.enter
    )
    wall = time.perf_counter() - started
    kernel = sampler.total() if sampler else float("nan")
    kinds = sampler.kinds() if sampler else {}
    cpu = cgroup.cpu() if cgroup else machine_cpu() - machine
    if cgroup:
        cgroup.remove()
    if done.returncode != 0:
        raise SystemExit(f"{argv} exited {done.returncode}:\n{done.stderr[-2000:]}")
    return {"wall": wall, "cpu": cpu, "kernel": kernel, "kinds": kinds}  # type: ignore[dict-item]


# ---- the pairs -----------------------------------------------------------------------------------


def pairs(count: int, checkout: Path, lean: bool = False) -> dict[str, float]:
    """`count` rounds of: the bare script (with `lean`, the bare script without rfc3987_syntax
    too: the import the grader skips) and the grade of the solution with `checkout`'s grader.
    The medians: bare and grade wall, their CPU, the grade's kernel CPU."""
    with tempfile.TemporaryDirectory(prefix="whole-process-") as tmp:
        bare_script, lean_script = Path(tmp) / "bare.py", Path(tmp) / "lean.py"
        bare_script.write_text(BARE)
        lean_script.write_text('import sys\nsys.modules["rfc3987_syntax"] = None\n' + BARE)
        report = Path(tmp) / "r.json"
        grade = [sys.executable, "-m", "grader", "grade", str(SOLUTION), "--json", str(report)]
        env = {}  # another checkout grades this notebook, with it as the reference too
        if checkout != ROOT:
            env = {"PYTHONPATH": str(checkout), "LAB_SOLUTION_NOTEBOOK": str(SOLUTION)}
        runs: dict[str, list[dict[str, float]]] = {"bare": [], "lean": [], "grade": []}
        accounting = "cgroup" if Cgroup.available() else "/proc/stat (the whole machine's)"
        print(f"grading with {checkout}; CPU by {accounting}; load {os.getloadavg()[0]:.2f}")
        for i in range(count):
            runs["bare"].append(run_measured([sys.executable, str(bare_script)], Path(tmp)))
            if lean:
                runs["lean"].append(run_measured([sys.executable, str(lean_script)], Path(tmp)))
            runs["grade"].append(run_measured(grade, checkout, env))
            score = json.loads(report.read_text())["score"]
            b, g = runs["bare"][-1], runs["grade"][-1]
            extra = ""
            if lean:
                n = runs["lean"][-1]
                extra = f" | bare without rfc3987 {n['wall']:5.2f} s {n['cpu']:5.2f} CPU-s"
            print(
                f"pair {i + 1}: bare {b['wall']:5.2f} s {b['cpu']:5.2f} CPU-s{extra} | grade "
                f"{g['wall']:5.2f} s {g['cpu']:5.2f} CPU-s (kernel {g['kernel']:4.2f}, grader "
                f"{g['cpu'] - g['kernel']:4.2f}) score {score:g} | ratio {g['wall'] / b['wall']:.2f}x"
                f" | load {os.getloadavg()[0]:.2f}"
            )

    def median(name: str, key: str) -> float:
        return statistics.median(r[key] for r in runs[name])

    gw, gc, gk = median("grade", "wall"), median("grade", "cpu"), median("grade", "kernel")
    print(
        f"median of {count}: grade {gw:.2f} s wall, {gc:.2f} CPU-s (kernel {gk:.2f}, grader "
        f"{gc - gk:.2f})"
    )
    for name, label in (("bare", "bare"), ("lean", "bare without rfc3987")):
        if not runs[name]:
            continue
        w, c = median(name, "wall"), median(name, "cpu")
        print(
            f"  {label}: {w:.2f} s wall, {c:.2f} CPU-s; grade/{label}: wall {gw / w:.2f}x "
            f"(target <= {TARGET_RATIO}x), CPU {gc / c:.2f}x"
        )
    return {
        "bare": median("bare", "wall"),
        "grade": gw,
        "bare_cpu": median("bare", "cpu"),
        "grade_cpu": gc,
        "grade_kernel": gk,
    }


# ---- one run, phase by phase (each in a child process) -------------------------------------------


def _process_cpu() -> float:
    return time.process_time()


class Phases:
    """Spans of one run: (label, thread, begin, end, its thread's CPU in it, the kernel's CPU at
    its begin and end, or None while no kernel is known)."""

    def __init__(self) -> None:
        self.spans: list[dict[str, Any]] = []
        self.kernel_pid: int | None = None
        self.kernel_cpu_before = 0.0  # a finished kernel's CPU (a grading may run several)

    def kernel_cpu(self) -> float | None:
        if self.kernel_pid is None:
            return None
        cpu = _cpu_of(self.kernel_pid)
        return None if cpu is None else self.kernel_cpu_before + cpu

    @contextlib.contextmanager
    def span(self, label: str) -> Iterator[None]:
        begin, cpu, kernel = time.time(), time.thread_time(), self.kernel_cpu()
        try:
            yield
        finally:
            self.spans.append(
                {
                    "label": label,
                    "thread": threading.current_thread().name,
                    "begin": begin,
                    "end": time.time(),
                    "cpu": time.thread_time() - cpu,
                    "kernel": (kernel, self.kernel_cpu()),
                }
            )

    def wrap(self, owner: Any, name: str, label: Any) -> None:
        """Time every call of `owner.name` (a function or a coroutine function) as a span labelled
        `label` (or `label(*args)`)."""
        original = getattr(owner, name, None)
        if original is None:  # (another checkout's grader, without it)
            return
        phases = self

        def text(args: tuple, kwargs: dict) -> str:
            return label(*args, **kwargs) if callable(label) else label

        if asyncio_iscoroutinefunction(original):

            async def wrapper(*args: Any, **kwargs: Any) -> Any:
                with phases.span(text(args, kwargs)):
                    return await original(*args, **kwargs)

        else:

            def wrapper(*args: Any, **kwargs: Any) -> Any:
                with phases.span(text(args, kwargs)):
                    return original(*args, **kwargs)

        setattr(owner, name, wrapper)

    def wrap_context(self, owner: Any, name: str, enter: str, leave: str) -> None:
        """Time the entry and the exit of the context manager `owner.name(...)` returns."""
        original = getattr(owner, name)
        phases = self

        @contextlib.contextmanager
        def wrapper(*args: Any, **kwargs: Any) -> Iterator[Any]:
            with phases.span(enter):
                context = original(*args, **kwargs)
                value = context.__enter__()
            try:
                yield value
            except BaseException as error:
                with phases.span(leave):
                    if not context.__exit__(type(error), error, error.__traceback__):
                        raise
            else:
                with phases.span(leave):
                    context.__exit__(None, None, None)

        setattr(owner, name, wrapper)

    def found_kernel(self, client: Any) -> None:
        process = getattr(getattr(client.km, "provisioner", None), "process", None)
        self.kernel_pid = _kernel_pid(process.pid) if process else None
        if self.spans and self.kernel_pid is not None:  # the launch's span: the kernel's start
            self.spans[-1]["kernel"] = (0.0, self.kernel_cpu())

    def lost_kernel(self) -> None:
        self.kernel_cpu_before = self.kernel_cpu() or self.kernel_cpu_before
        self.kernel_pid = None


def asyncio_iscoroutinefunction(function: Any) -> bool:
    import inspect

    return inspect.iscoroutinefunction(function)


def _kernel_pid(root: int) -> int | None:
    """The kernel's python process below the process jupyter_client launched (bwrap's)."""
    children: dict[int, list[int]] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                ppid = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
            children.setdefault(ppid, []).append(int(entry.name))
    todo = [root]
    while todo:
        pid = todo.pop()
        if _is_kernel(pid) and not any(_is_kernel(c) for c in children.get(pid, [])):
            return pid
        todo += children.get(pid, [])
    return None


def _write_phases(phases: Phases, out: Path, started_cpu: float) -> None:
    (out / "phases.json").write_text(
        json.dumps(
            {
                "started": STARTED,
                "cpu_at_start": started_cpu,
                "cpu": _process_cpu(),
                "kernel": phases.kernel_cpu_before,
                "spans": phases.spans,
            }
        )
    )


def instrumented_bare(out: Path) -> None:
    """The bare script's run (BARE), phase by phase; ends as the script does."""
    started_cpu = _process_cpu()
    phases = Phases()
    with phases.span("imports (nbformat, nbclient)"):
        import nbformat
        from nbclient import NotebookClient

    phases.wrap(NotebookClient, "async_start_new_kernel", "kernel launch")
    original_client = NotebookClient.async_start_new_kernel_client

    async def start_client(client: Any) -> Any:
        with phases.span("kernel start: to its first answer"):
            kc = await original_client(client)
        phases.found_kernel(client)
        return kc

    NotebookClient.async_start_new_kernel_client = start_client  # type: ignore[method-assign]
    phases.wrap(NotebookClient, "async_execute_cell", "cell 1: import torch, gymnasium; make env")
    original_cleanup = NotebookClient._async_cleanup_kernel

    async def cleanup(client: Any) -> None:
        phases.lost_kernel()
        with phases.span("kernel shutdown"):
            await original_cleanup(client)

    NotebookClient._async_cleanup_kernel = cleanup  # type: ignore[method-assign]
    source = (
        "import torch\nimport gymnasium as gym\nenv = gym.make('CartPole-v1')\nenv.reset(seed=0)"
    )
    with phases.span("notebook made"):
        nb = nbformat.v4.new_notebook(cells=[nbformat.v4.new_code_cell(source)])
        nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3"}
    with tempfile.TemporaryDirectory() as d:
        NotebookClient(nb, kernel_name="python3", resources={"metadata": {"path": d}}).execute()
    _write_phases(phases, out, started_cpu)  # then Python's own exit, as the script's


def _as_the_forkserver() -> None:
    """What a batch's forkserver imports and makes before it forks a worker (workers.PRELOAD)."""
    import importlib

    from grader.batch import workers
    from grader.model.lab import LAB_VARIABLE, load_lab

    for module in workers.PRELOAD:
        importlib.import_module(module)
    lab = load_lab()
    for module in workers.judging_modules(lab):
        importlib.import_module(module)
    os.environ[LAB_VARIABLE] = lab.spec
    importlib.import_module(getattr(workers, "PREPARE", "grader.execution.warm"))
    del os.environ[LAB_VARIABLE]


def _wrap_checks(phases: Phases, pipeline: Any) -> None:
    """Time grader.checks.grading's preparation of the inputs and each question's judging. The
    pipeline imports that module when first needed (`pipeline._grading()`, so that its numpy
    waits for the preparation thread): it is wrapped then, not imported here sooner. (Another
    checkout's pipeline may import it at the top: `pipeline.grading`.)"""

    def wrap(module: Any) -> None:
        phases.wrap(module, "prepare", "the inputs made")
        phases.wrap(module, "judge", lambda q, *a, **k: f"judge {q.id}")

    if hasattr(pipeline, "grading"):
        wrap(pipeline.grading)
        return
    original, wrapped, lock = pipeline._grading, [], threading.Lock()

    def checks() -> Any:
        module = original()
        with lock:  # (the preparation thread and the main thread may ask at once)
            if not wrapped:
                wrapped.append(module)
                wrap(module)
        return module

    pipeline._grading = checks


def instrumented_grading(out: Path, worker: bool = False) -> None:
    """`python -m grader grade SOLUTION --json R` as the real process runs it, phase by phase;
    ends as it does (exit_now). As a batch's `worker`: preloaded first as the forkserver is
    (not counted), and writing the reports a batch asks for."""
    if worker:
        _as_the_forkserver()
    started_cpu = _process_cpu()
    phases = Phases()
    with phases.span("grader imports"):
        import grader.cli as cli
        import grader.cli.grade as cli_grade
        from grader import pipeline
        from grader.execution import kernel as K
        from grader.execution import run as R
        from grader.model import lab as lab_model

    phases.wrap(pipeline.GradingConfig, "resolved", "isolation resolved (bwrap tried)")
    phases.wrap(pipeline, "read_submission", "submission read and validated")
    phases.wrap(pipeline.GradingConfig, "execution", "execution settings")
    phases.wrap_context(R, "bounded", "cgroup set up", "cgroup removed")
    phases.wrap_context(R, "scratch_folder", "scratch folder made", "scratch folder removed")
    phases.wrap(K.NotebookClient, "start_new_kernel", "kernel launch")
    original_client = K.NotebookClient.start_new_kernel_client

    def start_client(client: Any) -> Any:
        with phases.span("kernel start: to its first answer"):
            kc = original_client(client)
        phases.found_kernel(client)
        return kc

    K.NotebookClient.start_new_kernel_client = start_client  # type: ignore[method-assign]
    original_cleanup = K.NotebookClient._cleanup_kernel

    def cleanup(client: Any) -> None:
        phases.lost_kernel()
        with phases.span("kernel shutdown"):
            original_cleanup(client)

    K.NotebookClient._cleanup_kernel = cleanup  # type: ignore[method-assign]

    def cell_label(kernel: Any, cell: Any, index: int, *a: Any, **k: Any) -> str:
        first = cell.source.strip().splitlines()[0] if cell.source.strip() else ""
        if first.startswith('__import__("grader_kernel_side").warm_up'):
            return "kernel start: warm-up"
        if first.startswith('__import__("grader_kernel_side").run'):
            return f"probe {first.split(',')[1].strip()}"
        return f"cell {index + 1}: {first[:40]}"

    phases.wrap(K.Kernel, "execute", cell_label)
    phases.wrap(lab_model, "discovered_questions", "the lab's questions imported")
    phases.wrap(lab_model, "check_questions", "the lab's questions checked")
    phases.wrap(pipeline, "load_reference", "the reference read")
    _wrap_checks(phases, pipeline)
    phases.wrap(pipeline, "_optional_stubs", "the student notebook's stubs read")
    import concurrent.futures

    original_result = concurrent.futures.Future.result

    def result(future: Any, timeout: float | None = None) -> Any:
        if future.done():
            return original_result(future, timeout)
        with phases.span("wait for the inputs"):
            return original_result(future, timeout)

    concurrent.futures.Future.result = result  # type: ignore[method-assign]
    phases.wrap(pipeline, "written_answers", "written answers read")
    phases.wrap(pipeline, "fingerprint", "environment fingerprint")
    phases.wrap(cli_grade, "write_reports", "reports written")
    phases.wrap(cli_grade, "score_table", "score table")
    argv = ["grade", str(SOLUTION), "--json", str(out / "r.json")]
    if worker:
        argv += ["--feedback", str(out / "r.md"), "--html", str(out / "r.html")]
    with open(os.devnull, "w") as sink, contextlib.redirect_stdout(sink):
        status = cli.main(argv)  # (with arguments it returns: the exit is below)
    _write_phases(phases, out, started_cpu)
    cli.exit_now(status)


CATEGORIES = (  # (a phase's label starts so, its kind)
    ("python start", "python's start"),
    ("imports", "imports"),
    ("grader imports", "imports"),
    ("command line", "command line, the lab"),
    ("notebook made", "command line, the lab"),
    ("isolation", "isolation and cgroup set-up"),
    ("submission read", "reading the submission"),
    ("execution settings", "isolation and cgroup set-up"),
    ("the student notebook", "isolation and cgroup set-up"),
    ("cgroup set up", "isolation and cgroup set-up"),
    ("scratch folder made", "isolation and cgroup set-up"),
    ("kernel launch", "kernel start"),
    ("kernel start", "kernel start"),
    ("cell ", "the notebook's cells"),
    ("probe ", "the probes"),
    ("the lab's questions", "the lab's questions, the reference, the inputs"),
    ("the reference read", "the lab's questions, the reference, the inputs"),
    ("the inputs made", "the lab's questions, the reference, the inputs"),
    ("wait for the inputs", "the lab's questions, the reference, the inputs"),
    ("judge ", "judging"),
    ("written answers", "reports"),
    ("environment fingerprint", "reports"),
    ("reports written", "reports"),
    ("score table", "reports"),
    ("kernel shutdown", "kernel shutdown, clean-up"),
    ("scratch folder removed", "kernel shutdown, clean-up"),
    ("cgroup removed", "kernel shutdown, clean-up"),
    ("exit", "process exit"),
)


def _category(label: str) -> str:
    for start, kind in CATEGORIES:
        if label.startswith(start):
            return kind
    return "other (between phases)"


def _instrumented(kind: str, checkout: Path = ROOT) -> tuple[dict[str, Any], dict[str, float]]:
    """One instrumented child run (with `checkout`'s grader): its phases, and its whole process's
    wall and CPU."""
    env = {"PYTHONPATH": str(checkout)} if checkout != ROOT else {}
    with tempfile.TemporaryDirectory(prefix=f"whole-process-{kind}-") as tmp:
        spawned = time.time()
        argv = [sys.executable, __file__, f"--{kind}-child", tmp]
        measured = run_measured(argv, checkout, env)
        ended = spawned + measured["wall"]
        data = json.loads((Path(tmp) / "phases.json").read_text())
    data.update(spawned=spawned, ended=ended, measured=measured)
    return data, measured


def _rows(data: dict[str, Any]) -> list[tuple[str, float, float, float | None, float | None]]:
    """The main thread's phases in order, gaps included: (label, start, wall, CPU, kernel CPU)."""
    spawned = data["spawned"]
    spans = sorted(
        (s for s in data["spans"] if s["thread"] == "MainThread"), key=lambda s: s["begin"]
    )
    leaves = [  # the innermost spans only (a probe's execute is within nothing else here)
        s
        for s in spans
        if not any(o is not s and o["begin"] >= s["begin"] and o["end"] <= s["end"] for o in spans)
    ]
    rows: list[tuple[str, float, float, float | None, float | None]] = [
        ("python start", 0.0, data["started"] - spawned, None, None)
    ]
    last = data["started"]
    for s in leaves:
        if s["begin"] - last > 0.005:
            rows.append(("(between)", last - spawned, s["begin"] - last, None, None))
        k0, k1 = s["kernel"]
        kernel = k1 - k0 if k0 is not None and k1 is not None else None
        rows.append((s["label"], s["begin"] - spawned, s["end"] - s["begin"], s["cpu"], kernel))
        last = max(last, s["end"])
    rows.append(("exit", last - spawned, data["ended"] - last, None, None))
    return rows


def _print_run(title: str, data: dict[str, Any]) -> dict[str, list[float]]:
    """Prints one run's phases; its wall, CPU and kernel CPU by kind of phase."""
    measured = data["measured"]
    print(
        f"\n{title}: {measured['wall']:.2f} s wall, {measured['cpu']:.2f} CPU-s (kernel "
        f"{measured['kernel']:.2f}, the rest {measured['cpu'] - measured['kernel']:.2f}); "
        f"load {os.getloadavg()[0]:.2f}"
    )
    print("   start    wall  main CPU  kernel CPU  phase")
    kinds: dict[str, list[float]] = {}
    for label, start, wall, cpu, kernel in _rows(data):
        c = f"{cpu:8.2f}" if cpu is not None else " " * 8
        k = f"{kernel:10.2f}" if kernel is not None else " " * 10
        print(f"  {start:6.2f} {wall:7.2f}  {c}  {k}  {label}")
        kind = kinds.setdefault(_category(label), [0.0, 0.0, 0.0])
        kind[0] += wall
        kind[1] += cpu or 0.0
        kind[2] += kernel or 0.0
    threaded = [s for s in data["spans"] if s["thread"] != "MainThread"]
    for s in sorted(threaded, key=lambda s: s["begin"]):
        print(
            f"  {s['begin'] - data['spawned']:6.2f} {s['end'] - s['begin']:7.2f}  "
            f"{s['cpu']:8.2f}              {s['label']} (in a thread, overlaps)"
        )
    return kinds


def phase_table(checkout: Path = ROOT) -> None:
    bare, _ = _instrumented("bare")
    grade, _ = _instrumented("grade", checkout)
    worker, _ = _instrumented("worker", checkout)
    bare_kinds = _print_run("the bare run, phase by phase", bare)
    grade_kinds = _print_run("one grading, phase by phase", grade)
    worker_kinds = _print_run(
        "a batch's worker (preloaded as its forkserver is; its kernel starts afresh here), "
        "phase by phase",
        worker,
    )
    cpu = sum(kind[1] for kind in worker_kinds.values())
    print(f"  the worker's own CPU (main thread): {cpu:.2f} s")
    print("\nside by side (wall s / main-thread CPU-s / kernel CPU-s):")
    print(f"  {'phase':38s} {'bare':>20s}   {'grade':>20s}   grade - bare")
    order = list(dict.fromkeys([kind for _, kind in CATEGORIES] + ["other (between phases)"]))
    for kind in order:
        b = bare_kinds.get(kind, [0.0, 0.0, 0.0])
        g = grade_kinds.get(kind, [0.0, 0.0, 0.0])
        if not any(b) and not any(g):
            continue
        print(
            f"  {kind:38s} {b[0]:6.2f} {b[1]:6.2f} {b[2]:6.2f}   {g[0]:6.2f} {g[1]:6.2f} "
            f"{g[2]:6.2f}   {g[0] - b[0]:+6.2f} s"
        )
    total_b = bare["ended"] - bare["spawned"]
    total_g = grade["ended"] - grade["spawned"]
    print(
        f"  {'total':38s} {total_b:6.2f}{'':14s}   {total_g:6.2f}{'':14s}   {total_g - total_b:+6.2f} s"
    )


# ---- a batch -------------------------------------------------------------------------------------


def _graded_batch(
    write: Any, count: int, jobs: int, checkout: Path
) -> tuple[dict[str, Any], list[dict[str, str]]]:
    """`write(folder)` a class, grade it by a batch at -j `jobs` (with `checkout`'s grader): the
    whole batch's measures and its gradebook's rows."""
    import csv

    with tempfile.TemporaryDirectory(prefix="whole-process-batch-") as tmp:
        write(Path(tmp) / "class")
        out = Path(tmp) / "out"
        argv = [sys.executable, "-m", "grader", "batch", str(Path(tmp) / "class"), "--out"]
        env = {"PYTHONPATH": str(checkout)} if checkout != ROOT else {}
        measured = run_measured([*argv, str(out), "-j", str(jobs)], checkout, env)
        with (out / "gradebook.csv").open(encoding="utf-8", newline="") as source:
            rows = list(csv.DictReader(source))
    if len(rows) != count:
        raise SystemExit(f"the batch graded {len(rows)} submissions, not {count}: {rows}")
    return measured, rows


def batch(count: int, jobs: int, checkout: Path = ROOT) -> dict[str, float]:
    """A batch of `count` copies of the solution at -j `jobs` (with `checkout`'s grader): its wall
    and CPU a submission, every copy graded ok and alike (else it stops)."""
    from batch_speedup import make_class

    measured, rows = _graded_batch(lambda folder: make_class(folder, count), count, jobs, checkout)
    if [row["status"] for row in rows] != ["ok"] * count or len({r["total"] for r in rows}) != 1:
        raise SystemExit(f"the batch did not grade every copy ok and alike: {rows}")
    wall, cpu, kernels = measured["wall"], measured["cpu"], measured["kernel"]
    print(
        f"\nbatch of {count} copies at -j {jobs}: {wall:.1f} s ({count / wall * 60:.1f} a minute), "
        f"{cpu / count:.2f} CPU-s a submission (kernels and zygote {kernels / count:.2f}, the "
        f"grader's own {(cpu - kernels) / count:.2f}); load {os.getloadavg()[0]:.2f}"
    )
    _print_kinds(measured, count)
    return {"wall": wall, "cpu": cpu / count, "grader": (cpu - kernels) / count}


def _print_kinds(measured: dict[str, Any], count: int) -> None:
    kinds: dict[str, float] = measured["kinds"]
    counted = sum(kinds.values())
    print(
        "  CPU-s a submission by process, as sampled every 20 ms (what a process uses after its "
        "last sample, and short-lived ones, are missed):"
    )
    for kind, seconds in sorted(kinds.items(), key=lambda item: -item[1]):
        print(f"    {kind:24s} {seconds / count:5.3f}")
    print(f"    {'not sampled':24s} {(measured['cpu'] - counted) / count:5.3f}")


GRADED = ("ok", "cell_errors")  # the statuses of a varied class's submissions, every one graded


def varied_batch(
    count: int, jobs: int, copies_cpu: float, checkout: Path = ROOT
) -> dict[str, float]:
    """A batch of `count` real, varied submissions (tests/varied_class.py's class, repeated and cut
    to `count`) at -j `jobs`, measured as the copies' batch: its CPU a submission, and that over
    `copies_cpu` (the copies' batch's). Every submission must be graded (its notebook ran, with or
    without errors), and each case's copies alike."""
    sys.path.insert(0, str(ROOT / "tests"))
    from varied_class import cases, write_varied_class

    def write(folder: Path) -> None:
        written = write_varied_class(folder, copies=math.ceil(count / len(cases())))
        for extra in written[count:]:
            shutil.rmtree(extra.parent)

    measured, rows = _graded_batch(write, count, jobs, checkout)
    statuses = {row["status"] for row in rows}
    totals: dict[str, set[str]] = {}
    for row in rows:  # (`c01-s02-wrong-sign/lab3.ipynb` is a copy of `s02-wrong-sign/...`)
        totals.setdefault(re.sub(r"^c\d+-", "", row["file"]), set()).add(row["total"])
    if not statuses <= set(GRADED) or any(len(found) != 1 for found in totals.values()):
        raise SystemExit(f"the varied batch did not grade every submission, alike by case: {rows}")
    wall, cpu, kernels = measured["wall"], measured["cpu"], measured["kernel"]
    print(
        f"\nclass of {count} varied submissions at -j {jobs}: {cpu / count:.2f} CPU-s a submission "
        f"({cpu / count / copies_cpu:.2f}x the copies'); {wall:.1f} s ({count / wall * 60:.1f} a "
        f"minute), kernels and zygote {kernels / count:.2f}, the grader's own "
        f"{(cpu - kernels) / count:.2f}; load {os.getloadavg()[0]:.2f}"
    )
    _print_kinds(measured, count)
    return {"wall": wall, "cpu": cpu / count, "ratio": cpu / count / copies_cpu}


# ---- the figures, the guard ------------------------------------------------------------------------

TARGET_RATIO = 1.15  # issue 31: grade of the solution / the bare run, wall
TARGET_CPU = 1.6  # CPU-s a submission, a batch of 40 copies at -j 2, machine-wide
TARGET_GRADER_CPU = 0.3  # ... of it the grader's own
TARGET_VARIED = 1.2  # a class of as many real, varied submissions, over the copies' CPU-s
QUICK_BATCH = 4
# This machine's figures (2 cores), from the closing note of issue 31: the guard fails at twice
# these. (A batch of QUICK_BATCH pays the zygote's start over fewer submissions: its own figure.)
RECORDED = {"ratio": 1.13, "cpu": 1.18, "quick_cpu": 2.78}  # 2026-12-22, idle, issue 31 closed


def main() -> None:
    if len(sys.argv) == 3 and sys.argv[1] in ("--grade-child", "--bare-child", "--worker-child"):
        kind, out = sys.argv[1], Path(sys.argv[2])
        if kind == "--bare-child":
            instrumented_bare(out)
        else:
            instrumented_grading(out, worker=kind == "--worker-child")
        return
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pairs", type=int, default=5)
    parser.add_argument("--batch", type=int, default=40, help="copies graded by a batch (0: none)")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--no-phases", action="store_true")
    parser.add_argument("--lean", action="store_true", help="also the bare run without rfc3987")
    parser.add_argument("--quick", action="store_true", help="the guard: a pair, a small batch")
    parser.add_argument(
        "--varied",
        action="store_true",
        help="with --quick, grade the class of varied submissions too (without --quick it is)",
    )
    parser.add_argument(
        "--checkout", type=Path, default=ROOT, help="grade with the grader of this checkout"
    )
    args = parser.parse_args()
    if args.quick:
        args.pairs, args.batch, args.no_phases = 1, QUICK_BATCH, True
    checkout = args.checkout.resolve()
    figures = pairs(args.pairs, checkout, args.lean) if args.pairs else None
    if not args.no_phases:
        phase_table(checkout)
    batched = batch(args.batch, args.jobs, checkout) if args.batch else None
    varied = None
    if batched and (args.varied or not args.quick):
        varied = varied_batch(args.batch, args.jobs, batched["cpu"], checkout)
    ratio = figures["grade"] / figures["bare"] if figures else None
    line = (
        f"grade/bare {ratio:.2f}x (target {TARGET_RATIO}x)" if ratio else "grade/bare not measured"
    )
    if batched:
        line += (
            f" | batch of {args.batch} at -j {args.jobs}: {batched['cpu']:.2f} CPU-s a submission "
            f"(target {TARGET_CPU}), the grader's own {batched['grader']:.2f} "
            f"(target {TARGET_GRADER_CPU})"
        )
    if varied:
        line += (
            f" | varied class: {varied['cpu']:.2f} CPU-s a submission ({varied['ratio']:.2f}x, "
            f"target {TARGET_VARIED}x)"
        )
    if args.quick:
        gross = ratio is not None and ratio > 2 * RECORDED["ratio"]
        cpu_counted = Cgroup.available()  # else the machine's: anything else running counts
        if batched and cpu_counted and batched["cpu"] > 2 * RECORDED["quick_cpu"]:
            gross = True
        line += " | GROSS REGRESSION" if gross else " | no gross regression"
        print(line)
        raise SystemExit(1 if gross else 0)
    print(line)


if __name__ == "__main__":
    main()
