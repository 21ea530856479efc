"""A kernel's home starts warm (grader/execution/home.py): the lab's `home_caches` modules are
imported once by the grader into a template home, and each later kernel's home starts as a copy of
it, so no kernel makes matplotlib's font list again; what a kernel writes in its home stays in its
own copy."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import nbformat
import pytest

from grader.execution import home

MINI = Path(__file__).resolve().parent / "labs" / "mini_lab"
FONT_LIST = ".cache/matplotlib/fontlist-*.json"
# The submission's first cell: fails when the kernel's home has no font list yet, and plants a
# file in the home (which must never reach the template, nor the next kernel).
CHECK_HOME = f"""\
import pathlib
planted = pathlib.Path.home() / "planted-by-a-kernel"
assert not planted.exists(), "a file planted by an earlier kernel is here"
planted.write_text("x")
assert list(pathlib.Path.home().glob({FONT_LIST!r})), "the kernel's home started cold"
"""


def test_the_template_is_named_by_its_modules_and_only_found_once_made(tmp_path):
    one = home.template_path(("matplotlib.font_manager",), tmp_path)
    assert one != home.template_path(("matplotlib.font_manager", "json"), tmp_path)
    assert home.ready_template(("matplotlib.font_manager",), tmp_path) is None
    assert home.ready_template((), tmp_path) is None  # nothing to warm
    assert home.ready_template(("json",), None) is None  # no cache folder given
    one.mkdir(parents=True)
    assert home.ready_template(("matplotlib.font_manager",), tmp_path) == one


def test_the_cache_folder_is_the_users_and_a_relative_xdg_setting_is_ignored():
    assert home.cache_root({"XDG_CACHE_HOME": "/var/cache/x"}) == Path("/var/cache/x")
    assert home.cache_root({"XDG_CACHE_HOME": "rel"}) == Path.home() / ".cache"
    assert home.cache_root({}) == Path.home() / ".cache"


def test_warming_copies_the_template_into_an_empty_home_and_nothing_without_one(tmp_path):
    template = tmp_path / "template"
    (template / ".cache" / "lib").mkdir(parents=True)
    (template / ".cache" / "lib" / "list.json").write_text("{}")
    kernel_home = tmp_path / "home"
    kernel_home.mkdir()
    home.warm_home(None, kernel_home)
    assert list(kernel_home.iterdir()) == []
    home.warm_home(template, kernel_home)
    assert (kernel_home / ".cache" / "lib" / "list.json").read_text() == "{}"
    (kernel_home / ".cache" / "lib" / "list.json").write_text("changed")  # the copy's own
    assert (template / ".cache" / "lib" / "list.json").read_text() == "{}"


@pytest.mark.kernel
def test_a_failing_import_leaves_no_template_and_the_kernels_start_cold(tmp_path):
    assert home.make_template(("no_such_module_here",), tmp_path, os.environ) is None
    assert not list((tmp_path / home.FOLDER).iterdir())  # nor a half-made one


def test_a_cache_folder_that_cannot_be_written_is_no_error(tmp_path):
    blocked = tmp_path / "file"
    blocked.write_text("not a folder")
    assert home.make_template(("json",), blocked, os.environ) is None


def _warm_lab(folder: Path) -> Path:
    """A copy of the mini lab (its package keeps its name) declaring matplotlib's font list as
    its kernels' home cache."""
    lab = folder / "warm" / "mini_lab"
    shutil.copytree(MINI, lab, ignore=shutil.ignore_patterns("__pycache__"))
    init = lab / "__init__.py"
    text = init.read_text()
    declared = '    docs=(Path("README.md"),),\n'
    assert declared in text
    init.write_text(
        text.replace(declared, declared + '    home_caches=("matplotlib.font_manager",),\n')
    )
    return lab


def _grade(lab: Path, notebook: Path, cache: Path) -> dict:
    report = notebook.with_suffix(".json")
    environ = {k: v for k, v in os.environ.items() if k != "GRADER_LAB"}
    done = subprocess.run(
        [sys.executable, "-m", "grader", "--lab", str(lab), "grade", str(notebook)]
        + ["--json", str(report)],
        capture_output=True,
        text=True,
        timeout=300,
        env={**environ, "XDG_CACHE_HOME": str(cache)},
    )
    assert done.returncode == 0, done.stderr
    return json.loads(report.read_text())


def _errors(report: dict) -> list[str]:
    return [error["message"] for error in report["execution"]["errors"]]


@pytest.mark.kernel
def test_the_first_grading_makes_the_warm_home_and_later_kernels_start_with_a_copy(tmp_path):
    lab, cache = _warm_lab(tmp_path), tmp_path / "cache"
    nb = nbformat.read(lab / "mini_solution.ipynb", as_version=4)
    nb.cells.insert(0, nbformat.v4.new_code_cell(CHECK_HOME))
    notebook = tmp_path / "student" / "mini.ipynb"
    notebook.parent.mkdir()
    nbformat.write(nb, notebook)

    first = _grade(lab, notebook, cache)
    assert any("started cold" in m for m in _errors(first)), first["execution"]
    [template] = (cache / home.FOLDER).iterdir()  # made by the first grading, for the next
    assert list(template.glob(FONT_LIST))

    second = _grade(lab, notebook, cache)
    assert _errors(second) == [], second["execution"]  # warm, and nothing planted reached it
    assert not (template / "planted-by-a-kernel").exists()
    assert second["score"] == first["score"] == 4.0
