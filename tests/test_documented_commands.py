"""The commands the README and the TA guide show, and every `run:` step of the course workflow, run
as a TA or CI runs them: in a fresh copy of the repository (its files as git knows them), in a
shell with the project's environment activated (`.venv/bin` first on PATH), so that neither can
drift from the code unnoticed.

Every command the docs show is either run here or listed in NOT_RUN with the reason. The
workflow's steps run as written, with four stand-ins: the package installs (apt-get, pip: there is
no network here, and the environment is installed already) are recorded and checked instead, and
the test step collects the tests instead of running them (it is this suite).
"""

from __future__ import annotations

import importlib.metadata
import json
import os
import re
import shutil
import stat
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
import yaml

pytestmark = pytest.mark.kernel  # grader processes, in a copy of the repository

REPO = Path(__file__).resolve().parents[1]
DOCS = ("README.md", "docs/ta-guide.md")
WORKFLOWS = sorted((REPO / ".github" / "workflows").glob("*.yml"))
PREFIXES = ("python -m grader", ".venv/bin/python -m grader", "make ", "source .venv")
# What the docs show that is not run here, and why.
NOT_RUN = {
    "make test": "it runs this suite",
    "make check": "it runs this suite's fast part (and tests/test_layers.py checks its marker)",
    "make setup": "the environment is set up already; `make grade` below runs it as a no-op",
    "make bench": "minutes of benchmark: tests/test_bench_guard.py runs its quick mode",
    "source .venv/bin/activate": "what every command here runs in: .venv/bin first on PATH",
    "python -m grader": "a name in a sentence, not a command",
    "python -m grader grade": "a name in a sentence, not a command",
    "python -m grader ...": "a placeholder",
    ".venv/bin/python -m grader ...": "a placeholder",
    "python -m grader --lab path/to/mylab VERB ...": "a placeholder (tests/test_second_lab.py)",
    # a class in parts: run by tests/test_unprivileged.py (batch --shard K/2, merge), the recipes'
    # command lines by tests/test_cluster_recipes.py and the Slurm script by tests/test_slurm.py
    "python -m grader batch submissions/ --out graded/ --shard 0/3": "tests/test_unprivileged.py",
    "python -m grader batch submissions/ --out graded/ --shard 1/3": "tests/test_unprivileged.py",
    "python -m grader batch submissions/ --out graded/ --shard 2/3": "tests/test_unprivileged.py",
    "python -m grader merge graded/ --status": "tests/test_shards.py",
    "python -m grader merge graded/": "tests/test_unprivileged.py",
    # a Gradescope export to a Canvas upload: its files (the export zip, the Canvas roster) are
    # built by those tests, which run these verbs' code on them
    "python -m grader batch gradescope-export.zip --out graded/ --course course.toml": (
        "tests/test_gradescope_export.py, tests/test_course_policy.py"
    ),
    "python -m grader gradebook graded/ --canvas canvas-gradebook.csv canvas-import.csv": (
        "tests/test_lms_formats.py"
    ),
    "python -m grader gradebook graded/ --moodle moodle-import.csv": "tests/test_lms_formats.py",
    # a server that runs until Ctrl-C: started, fetched from and stopped by tests/test_open_pages.py
    "python -m grader open graded/": "tests/test_open_pages.py",
    "python -m grader mutants": "tests/test_mutants.py (the mini lab, and Lab 3's Q2)",
    "python -m grader open graded/ --port 8765": "tests/test_open_pages.py",
}
VERBS = ("grade", "batch", "gradebook", "merge", "build", "gradescope-zip", "student-kit")


def documented_commands(text: str) -> list[str]:
    """The commands a doc shows: the lines of its shell blocks, and its inline code, that start
    like one of ours (comments cut off)."""
    found = []
    for block in re.findall(r"^\s*```(?:bash|sh|console)?\n(.*?)^\s*```", text, re.S | re.M):
        for line in block.splitlines():
            line = re.sub(r"\s+#.*$", "", line.strip())
            if line.startswith(PREFIXES):
                found.append(line)
    for span in re.findall(r"`([^`\n]+)`", text):
        if span.strip().startswith(PREFIXES):
            found.append(span.strip())
    return list(dict.fromkeys(found))


@pytest.fixture(scope="module")
def clone(tmp_path_factory) -> Path:
    """The repository's files as git has them (committed, staged, and new ones not ignored), and a
    `.venv` that is this suite's environment installed from the copy, marked installed for make:
    a TA's checkout after `make setup`."""
    listed = subprocess.run(
        ["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
        cwd=REPO,
        capture_output=True,
        check=True,
    ).stdout.split(b"\0")
    folder = tmp_path_factory.mktemp("clone") / "repo"
    for name in filter(None, (n.decode() for n in listed)):
        source = REPO / name
        if source.is_file():
            (folder / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(source, folder / name)
    # The environment, hard-linked (a second on one file system): the files it would write are
    # new ones, and the few that name the checkout are written anew, never through a link.
    venv = folder / ".venv"
    subprocess.run(["cp", "-al", sys.prefix, str(venv)], check=True)
    for own in [venv / ".installed", *venv.glob("lib/python*/site-packages/__editable__*")]:
        text = own.read_text(encoding="utf-8")
        own.unlink()
        own.write_text(text.replace(str(REPO), str(folder)), encoding="utf-8")
    solution = folder / "solutions" / "lab3_solution.ipynb"
    shutil.copy(solution, folder / "submission.ipynb")
    for student in ("ann", "ben"):
        for where in ("submissions", "export"):
            (folder / where / student).mkdir(parents=True)
            shutil.copy(solution, folder / where / student / "lab3.ipynb")
    return folder


def shell(
    clone: Path, script: str, env: dict[str, str] | None = None, path: str = ""
) -> subprocess.CompletedProcess:
    """`script` in bash (as CI runs a step: -e, pipefail) in the copy, `.venv` activated."""
    # A TA's shell: none of this suite's own settings (its zygote, its lab), no other venv.
    environ = {
        k: v for k, v in os.environ.items() if not k.startswith("GRADER_") and k != "VIRTUAL_ENV"
    }
    bin_path = f"{path}{os.pathsep if path else ''}{clone / '.venv' / 'bin'}"
    environ |= {"PATH": f"{bin_path}{os.pathsep}{environ.get('PATH', '/usr/bin:/bin')}"}
    environ |= env or {}
    return subprocess.run(
        ["bash", "--noprofile", "--norc", "-eo", "pipefail", "-c", script],
        cwd=clone,
        capture_output=True,
        text=True,
        timeout=900,
        env=environ,
    )


def workflow_lines() -> set[str]:
    """The lines of the course workflow's `run:` steps: a documented command that is one of them,
    as written, runs in test_every_workflow_step_runs_in_a_fresh_copy and is not run twice."""
    steps = [script for path in WORKFLOWS for _, _, script in workflow_steps(path)]
    return {line.strip() for script in steps for line in script.splitlines()}


def test_every_documented_command_is_run_here_or_said_why_not():
    shown = {c for doc in DOCS for c in documented_commands((REPO / doc).read_text())}
    run_here = set(RUN) | workflow_lines()
    assert shown - run_here - set(NOT_RUN) - {"python -m grader VERB --help"} == set()
    assert "source .venv/bin/activate" in shown  # the docs say how to get the commands


# The documented commands, in three groups that need nothing of each other (so that they run side
# by side), each in an order a TA could type them (each after the files the ones before it wrote),
# and what each must leave. Those the course workflow runs as written (`python -m grader build
# --check`, `python -m grader student-kit lab3-student-kit.zip`) run as its steps (see
# `workflow_lines`), not here again: each is a grader process of a few CPU-seconds.
RUN_GROUPS = {
    "one notebook": {
        "make grade": "videos/solution-report.json",
        "python -m grader --help": "",
        "python -m grader build": "notebooks/lab3.ipynb",
        "python -m grader grade notebooks/lab3.ipynb": "",
        "python -m grader grade submission.ipynb --json report.json --feedback feedback.md "
        "--html feedback.html": "feedback.html",
    },
    "a class": {
        "python -m grader batch submissions/ --out graded/ -j 2": "graded/gradebook.csv",
        "python -m grader batch submissions/ --out graded/": "graded/manual-scores.csv",
        "python -m grader batch submissions/ --out graded/ -j 4": "graded/gradebook.csv",
        "python -m grader batch 'export/*/lab3*.ipynb' --out graded/": "graded/gradebook.csv",
        "python -m grader gradebook graded/ --manual graded/manual-scores.csv": (
            "graded/gradebook.csv"
        ),
        "python -m grader gradebook graded/": "graded/gradebook.csv",
        "python -m grader batch submissions/ --out graded/ --similarity": "graded/similarity.html",
        "python -m grader similarity graded/": "graded/similarity.csv",
    },
    "the kits": {
        "python -m grader gradescope-zip autograder.zip": "autograder.zip",
    },
}
RUN = {command: leaves for group in RUN_GROUPS.values() for command, leaves in group.items()}


@pytest.mark.parametrize("group", RUN_GROUPS)
def test_the_documented_commands_run_in_a_fresh_copy(clone, group):
    for command, leaves in RUN_GROUPS[group].items():
        done = shell(clone, command)
        assert done.returncode == 0, f"{command}\n{done.stdout[-2000:]}\n{done.stderr[-2000:]}"
        assert not leaves or (clone / leaves).is_file(), f"{command} left no {leaves}"
    if group == "one notebook":
        report = json.loads((clone / "report.json").read_text())
        assert report["score"] == report["max_score"] == 10
    if group == "a class":
        with (clone / "graded" / "gradebook.csv").open() as gradebook:
            rows = gradebook.read().splitlines()[1:]
        # ann and ben (from submissions/, then regraded from export/ under the same names)
        assert [row.split(",")[:6] for row in rows] == [
            [f"{name}/lab3.ipynb", "2", "2", "4", "2", "10"] for name in ("ann", "ben")
        ]


def test_the_program_lists_its_verbs(clone):
    """Each verb's own options are read in-process by tests/test_cli_help.py."""
    done = shell(clone, "python -m grader --help")
    for verb in VERBS:
        assert re.search(rf"^\s+{verb}\s+\S", done.stdout, re.M), f"{verb} is not listed"
    assert "--lab LAB" in done.stdout


# ---- the course workflow -------------------------------------------------------------------

STAND_INS = {
    # package installs: recorded, not made (no network; the environment is installed already)
    "apt-get": 'echo "apt-get $*" >> "$INSTALLS"',
    "sysctl": 'echo "sysctl $*" >> "$INSTALLS"',
    "sudo": 'exec "$@"',
    "pip": 'echo "pip $*" >> "$INSTALLS"',
    # python: the environment's, but `-m pip` is recorded, and `-m pytest` collects only, in
    # one process (`-n 0`: the options are still read, no worker collects it all again)
    "python": (
        'if [[ "$1" == -m && "$2" == pip ]]; then echo "pip ${*:3}" >> "$INSTALLS"; exit 0; fi\n'
        'if [[ "$1" == -m && "$2" == pytest ]]; then\n'
        '    args=("$@"); for i in "${!args[@]}"; do [[ ${args[i]} == -n ]] && args[i+1]=0; done\n'
        '    exec "$PYTHON" "${args[@]}" --collect-only -q\n'
        "fi\n"
        'exec "$PYTHON" "$@"'
    ),
}


def stand_ins(folder: Path) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    for name, body in STAND_INS.items():
        script = folder / name
        script.write_text(f"#!/usr/bin/env bash\n{body}\n")
        script.chmod(script.stat().st_mode | stat.S_IXUSR)
    return folder


def workflow_steps(path: Path) -> list[tuple[dict[str, str], str, str]]:
    """(the job's environment, the step's name, its script) for every `run:` step."""
    workflow = yaml.safe_load(path.read_text())
    steps = []
    for job in workflow["jobs"].values():
        env = {k: str(v) for k, v in (job.get("env") or {}).items()}
        for step in job["steps"]:
            if "run" in step:
                steps.append((env, step.get("name", step["run"][:40]), step["run"]))
    return steps


@pytest.mark.parametrize("workflow", WORKFLOWS, ids=lambda p: p.name)
def test_every_workflow_step_runs_in_a_fresh_copy(clone, tmp_path, workflow):
    installs = tmp_path / "installs.txt"
    installs.touch()
    env = {
        "INSTALLS": str(installs),
        "PYTHON": str(clone / ".venv" / "bin" / "python"),
        "GITHUB_PATH": str(tmp_path / "github-path"),
    }
    path = str(stand_ins(tmp_path / "stand-ins"))
    steps = workflow_steps(workflow)
    assert steps
    for job_env, name, script in steps:
        done = shell(clone, script, {**job_env, **env}, path)
        assert done.returncode == 0, f"{name}\n{done.stdout[-2000:]}\n{done.stderr[-2000:]}"
    # What the install steps would have installed exists: the package manager's packages by
    # name, the project with its extras.
    recorded = installs.read_text()
    extras = importlib.metadata.metadata("cartpole-lab-kit").get_all("Provides-Extra") or []
    for asked in re.findall(r"-e '?\.\[([\w,]+)\]'?", recorded):
        assert set(asked.split(",")) <= set(extras), asked
    assert "apt-get install -y bubblewrap" in recorded
    report = json.loads((clone / "solution-report.json").read_text())
    assert report["score"] == report["max_score"]
    with zipfile.ZipFile(clone / "lab3-student-kit.zip") as kit:
        assert "lab3.ipynb" in kit.namelist()
