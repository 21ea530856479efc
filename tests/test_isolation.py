"""grader.execution.isolation and .bwrap without a kernel: which isolation a grading gets, what
bubblewrap is told to show the kernel, and the warning every report carries when there was none.

The real sandbox, with kernels in it, is tests/test_sandbox.py.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from lab3 import DEFAULT_SOLUTION, LAB

from grader.execution import bwrap, isolation
from grader.execution.bwrap import bwrap_arguments
from grader.execution.isolation import IsolationUnavailable, resolve_isolation
from grader.gradescope.results import gradescope_results
from grader.model.results import ExecutionResult, GradingResults
from grader.pipeline import not_graded
from grader.reports.html import feedback_html
from grader.reports.render import NO_ISOLATION, feedback_markdown, score_table

KERNEL_SIDE = Path(bwrap.GRADER_PACKAGE) / "kernel_side"


@pytest.fixture
def machine(monkeypatch):
    """Pretend to be a machine with or without bubblewrap, as root or not."""

    def pretend(bwrap: bool, root: bool, user_runs: bool = True) -> None:
        problem = None if bwrap else "bubblewrap is not installed"
        monkeypatch.setattr(isolation, "bwrap_problem", lambda run_as=None: problem)
        monkeypatch.setattr(isolation.os, "geteuid", lambda: 0 if root else 1000)
        trouble = None if user_runs else "nobody cannot run this Python environment (/root/venv)"
        monkeypatch.setattr(isolation, "user_problem", lambda run_as: trouble)

    return pretend


def test_auto_takes_bubblewrap_where_it_runs(machine):
    machine(bwrap=True, root=False)
    assert resolve_isolation("auto", None) == ("bwrap", None, "")


def test_auto_falls_back_to_another_user_when_root(machine):
    machine(bwrap=False, root=True)
    assert resolve_isolation("auto", None)[:2] == ("user", "nobody")
    assert resolve_isolation("auto", "nobody")[:2] == ("user", "nobody")


def test_auto_does_not_fall_back_to_a_user_who_cannot_run_the_python(machine):
    machine(bwrap=False, root=True, user_runs=False)
    isolation, _, note = resolve_isolation("auto", None)
    assert isolation == "none" and "cannot run this Python environment" in note
    with pytest.raises(IsolationUnavailable, match="cannot run this Python"):
        resolve_isolation("user", None)


def test_auto_falls_back_to_none_with_a_note_otherwise(machine):
    machine(bwrap=False, root=False)
    isolation, run_as, note = resolve_isolation("auto", None)
    assert (isolation, run_as) == ("none", None)
    assert "bubblewrap is not installed" in note


def test_an_isolation_that_cannot_be_had_is_refused(machine):
    machine(bwrap=False, root=False)
    with pytest.raises(IsolationUnavailable, match="bubblewrap is not installed"):
        resolve_isolation("bwrap", None)
    with pytest.raises(IsolationUnavailable, match="root"):
        resolve_isolation("user", None)
    with pytest.raises(IsolationUnavailable, match="root"):
        resolve_isolation("auto", "nobody")


def test_an_unknown_user_is_named(machine):
    machine(bwrap=True, root=True)
    with pytest.raises(KeyError, match="no-such-user-here"):
        resolve_isolation("auto", "no-such-user-here")


def test_grade_refuses_bwrap_without_bubblewrap(machine, capsys):
    from grader.cli.grade import main

    machine(bwrap=False, root=False)
    assert main([str(DEFAULT_SOLUTION), "--isolation", "bwrap"]) == 2
    assert "bubblewrap is not installed" in capsys.readouterr().err


# ---- what bubblewrap is told -----------------------------------------------------------------------


def _mounts(args: list[str]) -> list[tuple[str, str]]:
    """(option, destination) of every mount, in order (a sized tmpfs as "--tmpfs SIZE")."""
    out = []
    for i, arg in enumerate(args):
        if arg in ("--bind", "--ro-bind", "--ro-bind-try"):
            out.append((arg, args[i + 2]))
        elif arg in ("--proc", "--dev", "--dir", "--remount-ro"):
            out.append((arg, args[i + 1]))
        elif arg == "--tmpfs":
            size = args[i - 1] if args[i - 2] == "--size" else None
            out.append((f"--tmpfs {size}" if size else arg, args[i + 1]))
    return out


DISK = 2**20


def test_the_kernel_writes_only_to_sized_folders_of_its_own(tmp_path):
    private = [tmp_path / "work", tmp_path / "home"]
    args = bwrap_arguments(
        tmp_path, tmp_path / "work", private, [tmp_path / "pkg"], [], {"A": "1"}, DISK
    )
    mounts = _mounts(args)
    for folder in bwrap.python_dirs():
        assert ("--ro-bind", str(folder)) in mounts
    sized = f"--tmpfs {DISK}"
    for folder in ("/tmp", "/dev/shm", str(tmp_path.resolve())):
        assert (sized, folder) in mounts  # each of the kernel's own folders holds DISK at most
    scratch = mounts.index((sized, str(tmp_path.resolve())))
    assert mounts.index((sized, "/tmp")) < scratch  # the scratch folder is made inside /tmp
    assert mounts.index(("--ro-bind", str((tmp_path / "pkg").resolve()))) > scratch
    assert all(mounts.index(("--dir", str(p.resolve()))) > scratch for p in private)
    # the sandbox's own root and /dev cannot be written, once everything is mounted
    assert mounts[-2:] == [("--remount-ro", "/dev"), ("--remount-ro", "/")]
    assert not any(option == "--bind" for option, _ in mounts)  # nothing of the host is writable
    for flag in ("--unshare-all", "--die-with-parent", "--clearenv", "--new-session"):
        assert flag in args
    assert args[args.index("--setenv") + 1 : args.index("--setenv") + 3] == ["A", "1"]
    assert args[-1] == "--" and args[-2] == str((tmp_path / "work").resolve())


def test_secrets_of_etc_are_covered():
    args = bwrap_arguments(Path("/tmp"), Path("/tmp"), [], [], [], {})
    if Path("/etc/shadow").exists():
        i = args.index("/etc/shadow")
        assert args[i - 2 : i] == ["--ro-bind", "/dev/null"]
    if Path("/etc/ssh").is_dir():  # covered by an empty tmpfs, which cannot be written either
        assert ("--remount-ro", "/etc/ssh") in _mounts(args)


def test_a_grader_inside_site_packages_is_covered_after_site_packages_is_bound(
    tmp_path, monkeypatch
):
    site = tmp_path / "venv" / "lib" / "site-packages"
    (site / "grader").mkdir(parents=True)
    monkeypatch.setattr(bwrap, "python_dirs", lambda: [tmp_path / "venv", site])
    args = bwrap_arguments(
        tmp_path / "scratch", tmp_path / "scratch", [], [], [site / "grader"], {}
    )
    mounts = _mounts(args)
    cover = mounts.index(("--tmpfs", str(site / "grader")))
    assert cover > mounts.index(("--ro-bind", str(site)))
    assert ("--remount-ro", str(site / "grader")) in mounts


def test_an_environment_inside_a_hidden_checkout_is_bound_but_the_checkout_is_not(
    tmp_path, monkeypatch
):
    checkout = tmp_path / "kit"
    venv = checkout / ".venv"
    venv.mkdir(parents=True)
    monkeypatch.setattr(bwrap, "python_dirs", lambda: [venv])
    args = bwrap_arguments(tmp_path / "scratch", tmp_path / "scratch", [], [], [checkout], {})
    mounts = _mounts(args)
    assert ("--ro-bind", str(venv)) in mounts
    visible = ("--tmpfs", "--remount-ro")
    assert not any(dest == str(checkout) for option, dest in mounts if option not in visible)


@pytest.mark.kernel
def test_the_kernel_side_package_imports_nothing_else_of_the_grader(tmp_path):
    # Copied under the name the kernel imports it by, with the lab's probes in it as the sandbox
    # copies them, and the grader nowhere on the path.
    shutil.copytree(KERNEL_SIDE, tmp_path / "grader_kernel_side")
    shutil.copytree(LAB.probes_path, tmp_path / "grader_kernel_side" / "probes", dirs_exist_ok=True)
    code = (
        "import sys, grader_kernel_side\n"
        "for q in ('q2', 'q4', 'q5', 'q6'):\n"
        "    __import__('grader_kernel_side.probes.' + q)\n"
        "print(sorted(m for m in sys.modules if m == 'grader' or m.startswith('grader.')))"
    )
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    done = subprocess.run(
        [sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, env=env
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "[]"


# ---- the warning -----------------------------------------------------------------------------------


def _unisolated() -> GradingResults:
    graded = not_graded(LAB, "nb.ipynb", "ok", "The notebook ran without errors.", 1.0)
    execution = ExecutionResult("ok", 1.0, (), "The notebook ran without errors.", "none")
    return GradingResults(graded.submission, graded.questions, execution, graded.grader_version)


def test_every_report_warns_when_there_was_no_isolation():
    results = _unisolated()
    assert NO_ISOLATION in score_table(results)
    assert NO_ISOLATION in feedback_markdown(results)
    assert "graded without isolation" in feedback_html(results)
    assert "without isolation" in gradescope_results(results)["output"]
    assert results.to_dict()["execution"]["isolation"] == "none"
    assert GradingResults.from_dict(json.loads(json.dumps(results.to_dict()))) == results


def test_an_isolated_report_carries_no_warning():
    results = _unisolated()
    execution = ExecutionResult("ok", 1.0, (), "fine", "bwrap")
    isolated = GradingResults(results.submission, results.questions, execution)
    assert NO_ISOLATION not in score_table(isolated)
    assert "without isolation" not in feedback_markdown(isolated)
    assert "without isolation" not in gradescope_results(isolated)["output"]
