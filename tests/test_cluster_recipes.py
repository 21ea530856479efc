"""The recipes for grading on a cluster (docs/cluster/) name the kit's real commands: the
Kubernetes Jobs and the Actions matrix parse, their counts agree with their `--shard /N`, and
their command lines run here for one shard (the merge then names the shards still missing); the
container image installs the kit as the README does. Slurm's script runs for real in
tests/test_slurm.py."""

from __future__ import annotations

import json
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from grader.batch.shards import part_of

pytestmark = pytest.mark.kernel  # each recipe's grading runs here, for one shard

REPO = Path(__file__).resolve().parents[1]
CLUSTER = REPO / "docs" / "cluster"
SOLUTION = REPO / "solutions" / "lab3_solution.ipynb"


def run(argv: list[str], cwd: Path, **env: str) -> subprocess.CompletedProcess:
    environ = {k: v for k, v in os.environ.items() if not k.startswith(("GRADER_", "SLURM_"))}
    return subprocess.run(
        argv, cwd=cwd, capture_output=True, text=True, timeout=900, env={**environ, **env}
    )


def a_class(folder: Path, count: int, in_part_0: int = 1) -> list[str]:
    """Submissions of which `in_part_0` fall in part 0 of `count` (one other does not); the paths
    of those in part 0."""
    names = [f"s{i}/lab3.ipynb" for i in range(200)]
    mine = [n for n in names if part_of(n, count) == 0][:in_part_0]
    other = next(n for n in names if part_of(n, count) != 0)
    for name in (*mine, other):
        (folder / name).parent.mkdir(parents=True)
        (folder / name).write_bytes(SOLUTION.read_bytes())
    return mine


def owned(out: Path, shard: str) -> list[str]:
    record = json.loads((out / shard / "shard.json").read_text())
    assert record["finished"]
    return [o["file"] for o in record["owned"]]


def test_the_image_installs_the_kit_as_the_readme_does():
    text = (CLUSTER / "Containerfile").read_text()
    runs = " ".join(re.findall(r"^RUN (.*?)(?<!\\)$", text.replace("\\\n", " "), re.M | re.S))
    assert "make setup" in runs and "make setup" in (REPO / "README.md").read_text()
    assert "torch --index-url https://download.pytorch.org/whl/cpu" in runs
    assert "bubblewrap" in runs
    assert '"-m", "grader"' in text


def jobs() -> dict[str, dict]:
    docs = list(yaml.safe_load_all((CLUSTER / "grade-class-job.yaml").read_text()))
    return {d["metadata"]["name"]: d for d in docs}


def test_the_kubernetes_jobs_grade_one_part_each_and_merge(tmp_path):
    grade, merge = jobs()["grade-class"], jobs()["merge-class"]
    assert grade["spec"]["completionMode"] == "Indexed"
    (container,) = grade["spec"]["template"]["spec"]["containers"]
    args = container["args"]
    count = int(args[args.index("--shard") + 1].lstrip("/"))
    assert grade["spec"]["completions"] == count
    mine = a_class(tmp_path / "class", count)
    local = [
        a.replace("/class", str(tmp_path / "class")).replace("/graded", str(tmp_path / "out"))
        for a in args
    ]
    done = run([sys.executable, "-m", "grader", *local], REPO, JOB_COMPLETION_INDEX="0")
    assert done.returncode == 0, done.stderr[-2000:]
    assert owned(tmp_path / "out", f"shard-0-of-{count}") == mine
    (merger,) = merge["spec"]["template"]["spec"]["containers"]
    local = [a.replace("/graded", str(tmp_path / "out")) for a in merger["args"]]
    merged = run([sys.executable, "-m", "grader", *local], REPO)
    assert merged.returncode == 1 and f"shard-1-of-{count} is missing" in merged.stderr


def workflow_jobs() -> tuple[dict[str, list[dict]], dict]:
    """Each job's steps, and the workflow."""
    workflow = yaml.safe_load((CLUSTER / "grade-class-actions.yml").read_text())
    return {name: job["steps"] for name, job in workflow["jobs"].items()}, workflow


def grader_command(step_run: str, tmp_path: Path, shard: int) -> list[str]:
    """A step's `python -m grader` line, as it runs here: the kit's python this one, the
    matrix's shard filled in."""
    (line,) = [line for line in step_run.splitlines() if "-m grader" in line]
    line = line.replace("${{ matrix.shard }}", str(shard))
    argv = shlex.split(line)
    assert argv[0] == "kit/.venv/bin/python"  # the kit's environment, set up as the README says
    return [sys.executable, *argv[1:]]


def test_the_actions_matrix_grades_one_part_each_and_merges(tmp_path):
    jobs_steps, workflow = workflow_jobs()
    shards = workflow["jobs"]["grade"]["strategy"]["matrix"]["shard"]
    runs = [s["run"] for s in jobs_steps["grade"] if "run" in s]
    assert any("make -C kit setup" in r and "whl/cpu" in r for r in runs)
    (grading,) = [r for r in runs if "-m grader" in r]
    count = int(re.search(r"--shard \$\{\{ matrix.shard \}\}/(\d+)", grading)[1])
    assert shards == list(range(count))
    # (a part with nothing to grade: the command line is what is checked here; the Job's grades)
    mine = a_class(tmp_path / "submissions", count, in_part_0=0)
    done = run(grader_command(grading, tmp_path, 0), tmp_path)
    assert done.returncode == 0, done.stderr[-2000:]
    assert owned(tmp_path / "graded", f"shard-0-of-{count}") == mine == []
    (merging,) = [s["run"] for s in jobs_steps["merge"] if "run" in s and "-m grader" in s["run"]]
    merged = run(grader_command(merging, tmp_path, 0), tmp_path)
    assert merged.returncode == 1 and f"shard-1-of-{count} is missing" in merged.stderr
