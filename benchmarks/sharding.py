"""Issue 22's figures: what splitting a class across tasks costs.

1. A class of 120 (copies and variants of the solution: 60 per shard) graded by one `batch -j 2`,
   then by a 2-task Slurm array (`-j 1` each) on the same machine and `merge`: wall time and the machine's
   CPU for each, and the sharding's overhead (each task's zygote and start, the merge) as a share
   of the whole. Needs root and Slurm (`apt-get install slurm-wlm munge`); `--no-slurm` runs
   the two shards one after the other instead.
2. The merge of 10,000 reports (copies of real ones, in 50 shards).
3. On paper, from the measured CPU per submission: 10,000 submissions on 50 nodes of 8 cores.

    .venv/bin/python benchmarks/sharding.py [--class-size 120] [--no-slurm]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import nbformat  # noqa: E402
from slurm_cluster import SlurmCluster, slurm_problem  # noqa: E402
from whole_process import machine_cpu  # noqa: E402

from grader.batch import Submission, output_stem  # noqa: E402
from grader.batch.shards import Shard, part_of, write_record  # noqa: E402

SOLUTION = ROOT / "solutions" / "lab3_solution.ipynb"
SCRIPT = ROOT / "docs" / "cluster" / "grade-class.sbatch"
WRONG_POLICY = "def simple_policy(state, p_random):\n    return 0 if state[2] > 0 else 1"


def make_class(folder: Path, size: int) -> None:
    """Copies of the solution, every fourth with a wrong policy."""
    for i in range(size):
        nb = nbformat.read(SOLUTION, as_version=4)
        if i % 4 == 3:
            for cell in nb.cells:
                if cell.cell_type == "code" and cell.source.startswith("def simple_policy("):
                    cell.source = WRONG_POLICY
        (folder / f"student-{i:03d}").mkdir(parents=True)
        nbformat.write(nb, folder / f"student-{i:03d}" / "lab3.ipynb")


def environment() -> dict[str, str]:
    return {k: v for k, v in os.environ.items() if not k.startswith("GRADER_")}


def measured(run) -> tuple[float, float]:
    """Wall and machine CPU seconds of `run()`."""
    cpu, wall = machine_cpu(), time.monotonic()
    run()
    return time.monotonic() - wall, machine_cpu() - cpu


def grader(*argv: str) -> None:
    done = subprocess.run(
        [sys.executable, "-m", "grader", *argv], cwd=ROOT, env=environment(), capture_output=True
    )
    if done.returncode != 0:
        raise SystemExit(f"grader {' '.join(argv)}: {done.stderr.decode()[-2000:]}")


def gradebook(out: Path) -> list[str]:
    lines = (out / "gradebook.csv").read_text().splitlines()
    return sorted(",".join(line.split(",")[:7]) for line in lines[1:])  # file .. max


def sharded_with_slurm(folder: Path, out: Path, tmp: Path) -> None:
    cluster = SlurmCluster(tmp / "slurm", cpus=os.cpu_count() or 2, memory_mib=16000)
    cluster.start()
    try:
        env = {**environment(), "KIT": str(ROOT), "PYTHON": sys.executable}
        done = cluster.sbatch(
            "--array=0-1",
            "--wait",
            "--cpus-per-task=1",
            "--mem=6000",
            f"--output={tmp}/task-%a.log",
            str(SCRIPT),
            str(folder),
            str(out),
            env=env,
        )
        if done.returncode != 0:
            raise SystemExit(f"sbatch: {done.stderr}\n{cluster.logs()}")
    finally:
        cluster.stop()
    grader("merge", str(out))


def sharded_in_turn(folder: Path, out: Path, tmp: Path) -> None:
    for k in range(2):
        grader("batch", str(folder), "--out", str(out), "--shard", f"{k}/2", "-j", "1")
    grader("merge", str(out))


def merge_of_many(report: Path, meta: Path, count: int, shards: int, tmp: Path) -> float:
    """Seconds `merge` takes for `count` copies of one report in `shards` shards."""
    out = tmp / "many"
    text, meta_text = report.read_text(), json.loads(meta.read_text())
    owned: dict[int, list[Submission]] = {k: [] for k in range(shards)}
    for i in range(count):
        relative = f"student-{i:05d}/lab3.ipynb"
        owned[part_of(relative, shards)].append(
            Submission(Path(relative), relative, output_stem(relative))
        )
    for k, subs in owned.items():
        folder = Shard(k, shards).folder(out)
        folder.mkdir(parents=True)
        for sub in subs:
            (folder / f"{sub.stem}.json").write_text(text)
            (folder / f"{sub.stem}.meta.json").write_text(
                json.dumps({**meta_text, "source": sub.relative})
            )
        write_record(Shard(k, shards), out, subs, finished=True)
    started = time.monotonic()
    grader("merge", str(out))
    return time.monotonic() - started


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--class-size", type=int, default=120)
    parser.add_argument("--no-slurm", action="store_true", help="shards one after the other")
    args = parser.parse_args()
    use_slurm = not args.no_slurm and slurm_problem() is None
    with tempfile.TemporaryDirectory(prefix="sharding-") as name:
        tmp = Path(name)
        folder = tmp / "class"
        make_class(folder, args.class_size)
        single, sharded = tmp / "single", tmp / "sharded"
        wall1, cpu1 = measured(
            lambda: grader("batch", str(folder), "--out", str(single), "-j", "2")
        )
        run = sharded_with_slurm if use_slurm else sharded_in_turn
        wall2, cpu2 = measured(lambda: run(folder, sharded, tmp))
        if gradebook(single) != gradebook(sharded):
            raise SystemExit("the merged gradebook differs from the single batch's")
        wall3, cpu3 = measured(lambda: grader("merge", str(sharded)))
        report = next(p for p in single.glob("*.json") if not p.name.endswith(".meta.json"))
        meta = report.with_name(report.name[: -len(".json")] + ".meta.json")
        merge_seconds = merge_of_many(report, meta, 10_000, 50, tmp)
    how = "a 2-task Slurm array, -j 1 each" if use_slurm else "2 shards in turn, -j 1 each"
    print(f"class of {args.class_size} on {os.cpu_count()} cores (machine CPU from /proc/stat):")
    print(f"  one batch -j 2         {wall1:7.1f} s wall {cpu1:7.1f} CPU-s")
    print(f"  {how:22s} {wall2:7.1f} s wall {cpu2:7.1f} CPU-s (merge included)")
    print(f"  the merge alone        {wall3:7.1f} s wall {cpu3:7.1f} CPU-s")
    overhead = (cpu2 - cpu1) / cpu2
    print(
        f"  sharding's overhead: {cpu2 - cpu1:.1f} CPU-s, {100 * overhead:.1f}% of the sharded whole"
    )
    print("  (the merged gradebook equals the single batch's, row by row)")
    print(f"merge of 10,000 reports in 50 shards: {merge_seconds:.1f} s")
    per_submission = cpu1 / args.class_size
    per_node = 10_000 / 50
    minutes = per_submission * per_node / 8 / 60
    print(
        f"on paper: {per_submission:.1f} CPU-s a submission; 10,000 on 50 nodes of 8 cores (-j 8): "
        f"{per_node:.0f} each, about {minutes:.1f} minutes of grading a node, plus a zygote's start "
        "(seconds) and the slowest submission of the node (a hang: up to its worst case, "
        "about 15 minutes)"
    )


if __name__ == "__main__":
    main()
