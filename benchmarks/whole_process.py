"""Issue 11's figures: `python -m grader grade` on the solution against a bare nbclient run, both as
whole processes, and where one grading's time goes.

1. Interleaved rounds (bare, bare without rfc3987_syntax, grade, bare, ...): each run is a fresh process in a cgroup of its
   own (cpuacct, v1 or v2), so its CPU counts every process it started, the sandboxed kernel too,
   although the kernel is killed with its sandbox and never reaches the grader's RUSAGE_CHILDREN.
   Without a writable cgroup the CPU is the machine's, from /proc/stat deltas: measure on an idle
   machine then. The grade's CPU is split into the kernel's (sampled from /proc while it runs: it
   misses at most the sampling interval of a kernel's last moments) and the rest, the grader's.
2. One grading, instrumented in a child process: start-up and imports, the sandbox, the kernel's
   start, each cell, each probe, judging, reports and exit, each with the kernel's CPU in it.

Run: .venv/bin/python benchmarks/whole_process.py [--pairs 5] [--no-phases]  (prints; asserts nothing)
"""

from __future__ import annotations

import time

STARTED = time.time()  # first, for the child's start-up figure

import argparse  # noqa: E402
import contextlib  # noqa: E402
import json  # noqa: E402
import os  # noqa: E402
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
        try:
            return [int(p) for p in (self.folder / "cgroup.procs").read_text().split()]
        except OSError:
            return []

    def cpu(self) -> float:
        text = (self.folder / self._usage).read_text()
        if self._usage == "cpuacct.usage":
            return int(text) / 1e9
        return int(dict(line.split() for line in text.splitlines())["usage_usec"]) / 1e6

    def remove(self) -> None:
        with contextlib.suppress(OSError):
            self.folder.rmdir()


def _cpu_of(pid: int) -> float | None:
    """utime + stime of one process (its threads included), None once it is gone."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = stat.rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / TICK


def _is_kernel(pid: int) -> bool:
    """A kernel, or the zygote that forks them (its kernels keep its command line; its own
    imports, made once, are the kernels' too)."""
    try:
        cmdline = Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return False
    return b"ipykernel_launcher" in cmdline or b"zygote_server.py" in cmdline


class KernelSampler(threading.Thread):
    """Samples the CPU of every kernel in a cgroup until stopped: the kernels' CPU, to the last
    sample of each (the cgroup's total counts all of it)."""

    def __init__(self, cgroup: Cgroup) -> None:
        super().__init__(daemon=True)
        self.cgroup, self.done = cgroup, threading.Event()
        self.seen: dict[int, float] = {}

    def run(self) -> None:
        while not self.done.wait(SAMPLE_EVERY):
            for pid in self.cgroup.pids():
                # (looked at again each time: a kernel is bwrap's fork until it has exec'd python)
                if pid not in self.seen and not _is_kernel(pid):
                    continue
                cpu = _cpu_of(pid)
                if cpu is not None:
                    self.seen[pid] = max(cpu, self.seen.get(pid, 0.0))

    def total(self) -> float:
        self.done.set()
        self.join()
        return sum(self.seen.values())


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
    cpu = cgroup.cpu() if cgroup else machine_cpu() - machine
    if cgroup:
        cgroup.remove()
    if done.returncode != 0:
        raise SystemExit(f"{argv} exited {done.returncode}:\n{done.stderr[-2000:]}")
    return {"wall": wall, "cpu": cpu, "kernel": kernel}


# ---- the pairs -----------------------------------------------------------------------------------


def pairs(count: int, checkout: Path) -> None:
    """`count` rounds of: the bare script, the bare script without rfc3987_syntax (the import the
    grader skips, 2.3 CPU-s here: a floor that does not pay it), and the grade of `checkout`."""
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
            runs["lean"].append(run_measured([sys.executable, str(lean_script)], Path(tmp)))
            runs["grade"].append(run_measured(grade, checkout, env))
            score = json.loads(report.read_text())["score"]
            b, n, g = (runs[k][-1] for k in ("bare", "lean", "grade"))
            print(
                f"round {i + 1}: bare {b['wall']:5.2f} s {b['cpu']:5.2f} CPU-s | bare without "
                f"rfc3987 {n['wall']:5.2f} s {n['cpu']:5.2f} CPU-s | grade {g['wall']:5.2f} s "
                f"{g['cpu']:5.2f} CPU-s (kernel {g['kernel']:4.2f}, grader "
                f"{g['cpu'] - g['kernel']:4.2f}) score {score:g} | load {os.getloadavg()[0]:.2f}"
            )

    def median(name: str, key: str) -> float:
        return statistics.median(r[key] for r in runs[name])

    gw, gc, gk = median("grade", "wall"), median("grade", "cpu"), median("grade", "kernel")
    print(
        f"median of {count}: grade {gw:.2f} s wall, {gc:.2f} CPU-s (kernel {gk:.2f}, grader "
        f"{gc - gk:.2f})"
    )
    for name, label in (("bare", "bare"), ("lean", "bare without rfc3987")):
        w, c = median(name, "wall"), median(name, "cpu")
        print(
            f"  {label}: {w:.2f} s wall, {c:.2f} CPU-s; grade/{label}: wall {gw / w:.2f}x "
            f"(target <= 1.5x), CPU {gc / c:.2f}x"
        )
    print(f"load average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")


# ---- one grading, phase by phase (runs in a child process) ---------------------------------------


class Phases:
    """Wall-clock marks of one grading, each with the kernel's CPU so far."""

    def __init__(self, spawned: float) -> None:
        self.marks: list[tuple[str, float, float | None]] = [("spawned", spawned, None)]
        self.kernel_pid: int | None = None

    def mark(self, name: str) -> None:
        cpu = _cpu_of(self.kernel_pid) if self.kernel_pid else None
        self.marks.append((name, time.time(), cpu))

    @contextlib.contextmanager
    def span(self, name: str) -> Iterator[None]:
        self.mark(f"{name} (begin)")
        try:
            yield
        finally:
            self.mark(name)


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


def instrumented_grading(spawned: float, out: Path) -> None:
    phases = Phases(spawned)
    phases.marks.append(("python started", STARTED, None))
    with phases.span("grader imports"):
        import grader.cli.grade as cli_grade
        from grader import pipeline
        from grader.execution import kernel as K
        from grader.execution import run as R

    def wrap(owner: Any, name: str, label: Any) -> None:
        original = getattr(owner, name)

        def wrapper(*args: Any, **kwargs: Any) -> Any:
            with phases.span(label(*args, **kwargs) if callable(label) else label):
                return original(*args, **kwargs)

        setattr(owner, name, wrapper)

    original_setup = K.NotebookClient.setup_kernel

    @contextlib.contextmanager
    def setup_kernel(client: Any, **kw: Any) -> Iterator[None]:
        with phases.span("kernel start (launch to first answer)"):
            context = original_setup(client, **kw)
            context.__enter__()
        process = getattr(client.km.provisioner, "process", None)
        phases.kernel_pid = _kernel_pid(process.pid) if process else None
        phases.mark("kernel found")
        try:
            yield
        finally:
            context.__exit__(None, None, None)
            phases.kernel_pid = None

    K.NotebookClient.setup_kernel = setup_kernel  # type: ignore[method-assign]

    def cell_label(kernel: Any, cell: Any, index: int, *a: Any, **k: Any) -> str:
        first = cell.source.strip().splitlines()[0] if cell.source.strip() else ""
        if first.startswith('__import__("grader_kernel_side").warm_up'):
            return "warm-up"
        if first.startswith('__import__("grader_kernel_side").run'):
            return f"probe {first.split(',')[1].strip()}"
        return f"cell {index + 1}: {first[:48]}"

    wrap(K.Kernel, "execute", cell_label)
    wrap(K.Kernel, "close", "kernel close")
    original_scratch = R.scratch_folder

    @contextlib.contextmanager
    def scratch(*args: Any, **kwargs: Any) -> Iterator[Any]:
        with phases.span("scratch folder"):
            context = original_scratch(*args, **kwargs)
            folder = context.__enter__()
        try:
            yield folder
        finally:
            with phases.span("scratch removed"):
                context.__exit__(None, None, None)

    R.scratch_folder = scratch
    wrap(pipeline, "read_submission", "read the submission")
    wrap(pipeline.grading, "judge", lambda q, *a: f"judge {q.id}")
    wrap(pipeline, "written_answers", "written answers")
    wrap(pipeline, "fingerprint", "environment fingerprint")
    wrap(cli_grade, "resolve_isolation", "resolve isolation (bwrap check)")
    wrap(cli_grade, "write_reports", "write reports")
    wrap(cli_grade, "score_table", "score table")
    original_prepare = pipeline.grading.prepare

    def prepare(*args: Any, **kwargs: Any) -> Any:  # in its thread: overlaps the kernel
        begun = time.time()
        try:
            return original_prepare(*args, **kwargs)
        finally:
            phases.marks.append(("[thread] grader's preparation (overlaps)", time.time(), None))
            phases.marks.append(("[thread began]", begun, None))

    pipeline.grading.prepare = prepare
    with open(os.devnull, "w") as sink, contextlib.redirect_stdout(sink):
        cli_grade.main([str(SOLUTION), "--json", str(out / "r.json")])
    phases.mark("grade done")
    (out / "phases.json").write_text(json.dumps(phases.marks))


def phase_table() -> None:
    with tempfile.TemporaryDirectory(prefix="whole-process-phases-") as tmp:
        env = {**os.environ, "SDL_VIDEODRIVER": "dummy", "MPLBACKEND": "Agg"}
        spawned = time.time()
        subprocess.run(
            [sys.executable, __file__, "--child", str(spawned), tmp], env=env, cwd=ROOT, check=True
        )
        ended = time.time()
        marks = json.loads((Path(tmp) / "phases.json").read_text())
    print(f"\none grading, phase by phase (load average {os.getloadavg()[0]:.2f}):")
    print("   start    wall  kernel CPU  phase")
    last_time, last_cpu = spawned, None
    threaded = []
    for name, at, cpu in marks[1:]:
        if name.startswith("[thread"):
            threaded.append((name, at))
            continue
        if name.endswith("(begin)"):
            if at - last_time > 0.01:
                print(f"  {last_time - spawned:6.2f} {at - last_time:6.2f}              (between)")
            last_time, last_cpu = at, cpu
            continue
        used = f"{cpu - last_cpu:6.2f}" if cpu is not None and last_cpu is not None else "      "
        print(f"  {last_time - spawned:6.2f} {at - last_time:6.2f}      {used}  {name}")
        last_time, last_cpu = at, cpu
    print(f"  {last_time - spawned:6.2f} {ended - last_time:6.2f}              interpreter exit")
    print(f"  total {ended - spawned:.2f} s")
    if len(threaded) == 2:
        (_, end), (_, begin) = threaded
        print(
            f"  meanwhile, in a thread: the grader's preparation {begin - spawned:.2f} to "
            f"{end - spawned:.2f} s ({end - begin:.2f} s)"
        )


def main() -> None:
    if len(sys.argv) == 4 and sys.argv[1] == "--child":
        instrumented_grading(float(sys.argv[2]), Path(sys.argv[3]))
        return
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pairs", type=int, default=5)
    parser.add_argument("--no-phases", action="store_true")
    parser.add_argument(
        "--checkout", type=Path, default=ROOT, help="grade with the grader of this checkout"
    )
    args = parser.parse_args()
    if args.pairs:
        pairs(args.pairs, args.checkout.resolve())
    if not args.no_phases:
        phase_table()


if __name__ == "__main__":
    main()
