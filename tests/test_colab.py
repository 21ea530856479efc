"""The student notebook as a Colab user meets it: `google.colab` is imported, so the first cell
installs what Colab lacks, the videos land in ./videos (Colab's /content/videos) and play inline,
and without the student kit's grader/ folder `check()` says how to get it."""

from __future__ import annotations

import sys
from pathlib import Path

import nbformat
import pytest
from lab3 import DEFAULT_STUDENT
from notebook_runner import errors_of, execute

pytestmark = pytest.mark.kernel  # every test here starts kernels or grader processes

# Before the notebook's own cells: a stub google.colab, pip recorded instead of run, and the grader
# package made unimportable, as in a fresh Colab runtime where the kit is not unzipped yet.
COLAB_RUNTIME = """
import subprocess, sys, types
sys.modules["google"] = types.ModuleType("google")
sys.modules["google.colab"] = types.ModuleType("google.colab")
RECORDED_COMMANDS = []
_real_run = subprocess.run
def _recorded_run(args, **kwargs):
    # Only pip is recorded instead of run: other programs (matplotlib's first-use font scan runs
    # fc-list, where fontconfig is installed and no font cache exists yet) run as they would.
    if "pip" not in list(args):
        return _real_run(args, **kwargs)
    RECORDED_COMMANDS.append(list(args))
    return subprocess.CompletedProcess(args, 0, stdout=b"", stderr=b"")
subprocess.run = _recorded_run

class _NoGrader:
    def find_spec(self, name, path=None, target=None):
        if name == "grader" or name.startswith("grader."):
            raise ModuleNotFoundError(f"No module named {name!r}")
        return None
sys.meta_path.insert(0, _NoGrader())
"""
SETUP_CELLS = ("5b769de0", "052a8aac", "bf820195", "82b99c6b")
Q1_CELL = "327437bd"
CHECK_Q2_CELL = "7371ce77"
REPORT = (
    "{'commands': RECORDED_COMMANDS, 'sdl': os.environ.get('SDL_VIDEODRIVER'), "
    "'in_colab': IN_COLAB, 'video_dir': str(VIDEO_DIR.resolve())}"
)


def test_the_student_notebook_in_colab(tmp_path, monkeypatch):
    monkeypatch.delenv("SDL_VIDEODRIVER", raising=False)  # Colab sets none: the notebook must
    nb = nbformat.read(DEFAULT_STUDENT, as_version=4)
    by_id = {cell.get("id"): cell for cell in nb.cells}
    runtime = nbformat.v4.new_code_cell(COLAB_RUNTIME)
    runtime["id"] = "colab-runtime"
    nb.cells = [runtime] + [by_id[i] for i in (*SETUP_CELLS, Q1_CELL, CHECK_Q2_CELL)]
    notebook = tmp_path / "lab3.ipynb"
    nbformat.write(nb, notebook)
    (tmp_path / "content").mkdir()
    ran, seen = execute(notebook, tmp_path / "content", grading=False, expression=REPORT)
    assert errors_of(ran) == []

    # The first cell installs gymnasium's renderer and moviepy with the kernel's own pip.
    install = [sys.executable, "-m", "pip", "install", "--quiet"]
    assert seen["in_colab"] is True
    assert [command[:5] for command in seen["commands"]] == [install]
    assert set(seen["commands"][0][5:]) == {"gymnasium[classic-control]", "moviepy"}
    assert seen["sdl"] == "dummy"  # no screen in Colab: pygame draws off-screen

    # The videos go to videos/ in the notebook's folder (Colab's /content/videos) ...
    assert Path(seen["video_dir"]) == (tmp_path / "content" / "videos").resolve()
    (video,) = (tmp_path / "content" / "videos" / "random_episode").glob("*.mp4")
    assert video.stat().st_size > 0
    # ... and are embedded in the page, so that they play without access to the file.
    q1 = next(cell for cell in ran.cells if cell.get("id") == Q1_CELL)
    html = "".join(o.get("data", {}).get("text/html", "") for o in q1.outputs)
    assert "<video" in html and "data:video/mp4;base64," in html

    # Without the kit, check() says what to do, in the words of a Colab user.
    check = next(cell for cell in ran.cells if cell.get("id") == CHECK_Q2_CELL)
    text = "".join(o.get("text", "") for o in check.outputs)
    assert "student kit beside this notebook" in text
    assert "upload lab3-student-kit.zip to the Files pane" in text
    assert "!unzip -o lab3-student-kit.zip" in text
