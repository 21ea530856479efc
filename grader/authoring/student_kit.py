"""The student kit: what a course hands students, and nothing more.

One zip with the student notebook, a README, and the part of the `grader` package that the
self-check (`check("Q2")`) runs: the public checks and their kernel-side probes, and the answer
finder and environment fingerprint of `check("answers")` and `check("env")`. It holds no
solution and no hidden test: the package's files are exactly the modules the self-check imports,
found by importing it in a fresh interpreter, and the build stops if that ever includes the
reference (the solution's code) or the hidden tests. Unzipped beside the notebook, `grader/` is
imported from the notebook's own folder, so students install nothing beyond what the lab needs.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

from grader.authoring import archive
from grader.authoring.build import DEFAULT_SOLUTION, student_notebook_text
from grader.rubric import QUESTIONS

PACKAGE_ROOT = Path(__file__).resolve().parents[2]  # the folder that holds `grader/`
README = Path(__file__).with_name("student-kit-README.md")
NOTEBOOK_NAME = "lab3.ipynb"
# What must never reach students: the solution's code, and the hidden tests.
NEVER_SHIPPED = ("grader.reference", "grader.checks.hidden")

# Prints the files of every `grader` module that importing the given modules loads.
_LIST_MODULES = """
import importlib, json, sys
for name in sys.argv[1:]:
    importlib.import_module(name)
print(json.dumps({n: m.__file__ for n, m in sys.modules.items()
                  if (n == "grader" or n.startswith("grader.")) and getattr(m, "__file__", None)}))
"""


class StudentKitError(RuntimeError):
    """The self-check would ship something students must not have, or could not be inspected."""


def self_check_modules() -> list[str]:
    """What the self-check runs: `grader.selfcheck`, the question modules it loads by name, and
    what `check("answers")` and `check("env")` import when called (`selfcheck.EXTRA_MODULES`)."""
    from grader.selfcheck import EXTRA_MODULES

    return [
        "grader.selfcheck",
        *(f"grader.checks.{q.lower()}" for q in QUESTIONS),
        *(f"grader.kernel_side.{q.lower()}" for q in QUESTIONS),
        *EXTRA_MODULES,
    ]


def imported_files(modules: list[str]) -> dict[str, Path]:
    """Module name -> file, for every `grader` module that importing `modules` loads (in a fresh
    interpreter, so that nothing this process has imported counts)."""
    env = dict(
        os.environ,
        PYTHONPATH=os.pathsep.join([str(PACKAGE_ROOT), os.environ.get("PYTHONPATH", "")]),
    )
    done = subprocess.run(
        [sys.executable, "-c", _LIST_MODULES, *modules],
        capture_output=True,
        text=True,
        cwd=PACKAGE_ROOT,
        env=env,
        timeout=300,
    )
    if done.returncode != 0:
        last = (done.stderr.strip().splitlines() or ["no output"])[-1]
        raise StudentKitError(f"could not import the self-check to list its modules: {last}")
    return {name: Path(file) for name, file in json.loads(done.stdout).items()}


def kit_entries(solution: Path = DEFAULT_SOLUTION) -> dict[str, bytes]:
    """Name in the zip -> contents: the notebook, the README, and the self-check's modules."""
    files = imported_files(self_check_modules())
    leaked = sorted(n for n in files if any(n == x or n.startswith(x + ".") for x in NEVER_SHIPPED))
    if leaked:
        raise StudentKitError(
            f"the self-check imports {', '.join(leaked)}, which holds answers or hidden tests: "
            "students must not get it"
        )
    entries = {
        NOTEBOOK_NAME: student_notebook_text(solution).encode("utf-8"),
        "README.md": README.read_bytes(),
    }
    for path in sorted(files.values()):
        name = path.resolve().relative_to(PACKAGE_ROOT).as_posix()
        entries[name] = path.read_bytes()
    return entries


def write_student_kit(out: Path, solution: Path = DEFAULT_SOLUTION) -> list[str]:
    """Write the student kit's zip (no folder at its root: it unzips beside the notebook)."""
    return archive.write_zip(out, ((n, data, 0o644) for n, data in kit_entries(solution).items()))
