"""Issue 21's figures: what a grading's resource boundary costs, and what it holds.

1. The cgroup per grading: creating a grading's cgroup folders, writing its limits, a process
   joining it (a fork that joins in its preexec step, as the kernel's launch does), reading its
   counters and removing it, against the same fork without any of it (target: at most 0.05 s).
2. Per batch submission: grading copies of the solution notebook in one `batch -j 1` with the
   cgroup and without it (no cgroup can be had: the rlimits only), wall and CPU seconds per
   submission.
3. Every resource scenario of tests/test_resources.py and the hang scenarios of
   tests/test_hostile.py, each graded in a process of its own: the peak memory, processes and
   disk against their bounds (from the cgroup's counters and the disk's use while it ran), and
   the grading's time against its stated worst case (GradingConfig.longest).

Run as root: .venv/bin/python benchmarks/resources.py [--rounds N] [--class-size N]
(prints the figures; asserts nothing).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

TESTS = Path(__file__).resolve().parents[1] / "tests"
sys.path.insert(0, str(TESTS))
os.environ.setdefault("SDL_VIDEODRIVER", "dummy")

from needs import cgroup_problem  # noqa: E402

from grader.execution import resources  # noqa: E402
from grader.execution.limits import default_resources  # noqa: E402


def cgroup_cost(rounds: int) -> None:
    limits = default_resources()

    def fork(preexec) -> None:
        subprocess.run(["/bin/true"], preexec_fn=preexec, check=True)

    bare, bounded = [], []
    for _ in range(rounds):
        started = time.perf_counter()
        fork(None)
        bare.append(time.perf_counter() - started)
        started = time.perf_counter()
        boundary = resources.open_boundary(limits, "bench-")
        fork(boundary.preexec())
        boundary.events(), boundary.usage()
        boundary.close()
        bounded.append(time.perf_counter() - started)
    held = resources.open_boundary(limits, "bench-")
    held.close()
    extra = statistics.median(bounded) - statistics.median(bare)
    print(f"1. the cgroup per grading ({held.held.held_by}, {rounds} rounds)")
    print(f"   a process started bare:          {statistics.median(bare) * 1000:7.2f} ms (median)")
    print(f"   ... inside a grading's cgroup:   {statistics.median(bounded) * 1000:7.2f} ms")
    print(f"   the cgroup's own cost:           {extra * 1000:7.2f} ms (target: 50 ms)")


GRADE_WITHOUT_CGROUP = """
import sys
from grader.execution import resources
def none(*args, **kwargs):
    raise resources.NoCgroup("benchmark: without a cgroup")
resources._cgroup_groups = none
from grader.cli import main
sys.exit(main(sys.argv[1:]))
"""


def machine_cpu() -> float:
    """CPU seconds the whole machine has spent, from /proc/stat (kernels and zygotes included)."""
    fields = Path("/proc/stat").read_text().splitlines()[0].split()[1:]
    busy = sum(int(v) for i, v in enumerate(fields) if i not in (3, 4))  # not idle, not iowait
    return busy / os.sysconf("SC_CLK_TCK")


def per_submission(size: int) -> None:
    from corpus import make_submission

    print(f"\n2. per batch submission (a class of {size} copies of the solution, -j 1)")
    with tempfile.TemporaryDirectory() as name:
        folder = Path(name) / "class"
        for i in range(size):
            (folder / f"s{i:02d}").mkdir(parents=True)
            make_submission(folder / f"s{i:02d}", "lab3.ipynb")
        for label, argv in (
            ("with its cgroup", [sys.executable, "-m", "grader"]),
            ("without (rlimits)", [sys.executable, "-c", GRADE_WITHOUT_CGROUP]),
        ):
            out = Path(name) / label.split()[0]
            cpu, started = machine_cpu(), time.monotonic()
            done = subprocess.run(
                [*argv, "batch", str(folder), "--out", str(out), "-j", "1"],
                capture_output=True,
                text=True,
            )
            wall, cpu = time.monotonic() - started, machine_cpu() - cpu
            if done.returncode != 0:
                print(f"   {label}: the batch failed: {done.stderr[-300:]}")
                continue
            print(f"   {label:20s} {wall / size:6.2f} s and {cpu / size:5.2f} CPU-s a submission")
            # (a batch's workers are `grade` processes; without a cgroup they use rlimits)


MEASURE = """
import json, sys, time
from pathlib import Path
from grader.labs.lab3 import LAB
from grader.pipeline import GradingConfig, grade_notebook
config = GradingConfig(**json.loads(sys.argv[2]))
started = time.monotonic()
results = grade_notebook(Path(sys.argv[1]), config)
execution = results.execution
print(json.dumps({
    "seconds": time.monotonic() - started, "longest": config.longest(LAB),
    "score": results.score, "max": results.max_score, "status": execution.status,
    "limits": execution.limits.to_dict() if execution.limits else None,
    "used": execution.resources.to_dict() if execution.resources else None,
}))
"""


def scenarios() -> list[tuple[str, list[str], dict, dict]]:
    """(name, extra cells, graded functions swapped, grading options) of each scenario."""
    import test_hostile as hostile
    import test_resources as bounded

    from grader.labs.lab3 import LAB

    fills = [
        bounded.textwrap.dedent(bounded.FILL.format(path=p)) for p in ("/tmp/f", "/dev/shm/f", "f")
    ]
    return [
        ("children over memory", [bounded.CHILDREN_OVER_MEMORY], {}, {"memory_limit": 2**30}),
        ("memory blowup", [hostile.BLOWUP], {}, hostile.SMALL_MEMORY),
        (
            "fills /tmp, /dev/shm, its folder",
            [*fills, bounded.FALLOCATE],
            {},
            {"disk_limit": bounded.DISK},
        ),
        ("fork loop", [bounded.FORK_LOOP], {}, {"max_processes": 128}),
        ("cpu burner (16 threads)", [bounded.BURNER], {}, {}),
        (
            "simple_policy defeats its timer",
            [],
            hostile.defeating(["simple_policy"]),
            {"cell_timeout": 5.0, "probe_timeout": 15.0},
        ),
        (
            "every function defeats its timer",
            [],
            hostile.defeating(LAB.graded_functions),
            {"cell_timeout": 5.0, **hostile.ALL_HANG},
        ),
    ]


def disk_used(folder: Path, until: threading.Event, peak: list[int]) -> None:
    base = shutil.disk_usage(folder)
    while not until.wait(0.1):
        now = shutil.disk_usage(folder)
        peak[0] = max(peak[0], (now.total - now.free) - (base.total - base.free))


def scenario_figures() -> None:
    import test_hostile as hostile
    from corpus import make_submission

    print("\n3. each scenario, graded alone (bounds from the report's limits)")
    print(
        f"   {'scenario':34s} {'score':>7s} {'peak memory':>17s} {'processes':>10s} "
        f"{'disk rise':>9s} {'time / worst case':>18s}"
    )
    for name, cells, functions, options in scenarios():
        with tempfile.TemporaryDirectory() as folder:
            early = [hostile.DEFEATS_THE_ALARM] if functions else []
            path = make_submission(
                Path(folder), "scenario.ipynb", functions, extra_cells=cells, early_cells=early
            )
            done, peak = threading.Event(), [0]
            watcher = threading.Thread(target=disk_used, args=(Path(folder), done, peak))
            watcher.start()
            run = subprocess.run(
                [sys.executable, "-c", MEASURE, str(path), json.dumps(options)],
                capture_output=True,
                text=True,
            )
            done.set()
            watcher.join()
        if run.returncode != 0:
            print(f"   {name:34s} NO REPORT: {run.stderr[-300:]}")
            continue
        f = json.loads(run.stdout.strip().splitlines()[-1])
        limits, used = f["limits"] or {}, f["used"] or {}
        memory = f"{(used.get('peak_memory') or 0) / 2**20:.0f}/{(limits.get('memory') or 0) / 2**20:.0f} MiB"
        processes = f"{used.get('peak_processes')}/{limits.get('processes')}"
        print(
            f"   {name:34s} {f['score']:>3g}/{f['max']:<3g} {memory:>17s} {processes:>10s} "
            f"{peak[0] / 2**20:>6.0f} MiB {f['seconds']:>7.1f} / {f['longest']:.0f} s"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=50)
    parser.add_argument("--class-size", type=int, default=6)
    args = parser.parse_args()
    if cgroup_problem({}) is not None:
        print(f"no cgroup here: {cgroup_problem({})}")
    cgroup_cost(args.rounds)
    per_submission(args.class_size)
    scenario_figures()


if __name__ == "__main__":
    main()
