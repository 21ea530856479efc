"""The student kit: what a course hands students, and nothing more.

One zip with the lab's student notebook, its README, and the part of the `grader` package and of
the lab's package that the self-check (`check("Q2")`) runs: the public checks and their kernel-side
probes, and the answer finder and environment fingerprint of `check("answers")` and
`check("env")`. It holds no solution and no hidden test: the files are exactly the modules the
self-check imports, found by importing it in a fresh interpreter, and the build stops if that ever
includes the reference (the solution's code) or a hidden test module. Unzipped beside the
notebook, `grader/` (and the lab's package) is imported from the notebook's own folder, so
students install nothing beyond what the lab needs.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

from grader.authoring import archive
from grader.authoring.build import student_notebook_text
from grader.authoring.lists import filled
from grader.execution.imports import SKIPPED
from grader.model.lab import Lab

PACKAGE_ROOT = archive.KIT_ROOT  # the folder that holds `grader/`
REFERENCE = "grader.reference"  # the solution's code: never shipped, like the hidden tests

# Prints the files of every `grader` module, and every module of the lab's package, that importing
# the given modules loads (the lab's probes mounted first, as the self-check mounts them). The
# first argument names the slow optional modules to skip (none of them is the grader's), the
# second the lab (`Lab.spec`).
_LIST_MODULES = """
import importlib, json, sys
sys.modules.update(dict.fromkeys(json.loads(sys.argv[1])))
from grader import kernel_side
from grader.model.lab import load_lab
lab = load_lab(sys.argv[2])
kernel_side.mount_probes(lab.probes_path)
for name in sys.argv[3:]:
    importlib.import_module(name)
top = lab.package.split(".")[0]
print(json.dumps({n: m.__file__ for n, m in sys.modules.items()
                  if n.split(".")[0] in ("grader", top) and getattr(m, "__file__", None)}))
"""


class StudentKitError(RuntimeError):
    """The self-check would ship something students must not have, or could not be inspected."""


def self_check_modules(lab: Lab) -> list[str]:
    """What the self-check runs: `grader.selfcheck`, the lab and its questions' modules, their
    probes, and what `check("answers")` and `check("env")` import when called
    (`selfcheck.EXTRA_MODULES`)."""
    from grader.selfcheck import EXTRA_MODULES

    return [
        "grader.selfcheck",
        "grader.model.declarations",  # the lab's questions are checked as they load
        lab.package,
        *(q.judges.__module__ for q in lab.questions),
        *(f"grader.kernel_side.probes.{q.probe}" for q in lab.questions),
        *EXTRA_MODULES,
    ]


def never_shipped(lab: Lab) -> tuple[str, ...]:
    """The modules students must not have: the reference and every hidden test module."""
    return (REFERENCE, *(q.hidden_checks for q in lab.questions if q.hidden_checks))


def imported_files(modules: list[str], lab: Lab) -> dict[str, Path]:
    """Module name -> file, for every `grader` module (and `lab` module) that importing `modules`
    loads (in a fresh interpreter, so that nothing this process has imported counts)."""
    env = dict(
        os.environ,
        PYTHONPATH=os.pathsep.join([str(PACKAGE_ROOT), os.environ.get("PYTHONPATH", "")]),
    )
    done = subprocess.run(
        [sys.executable, "-c", _LIST_MODULES, json.dumps(SKIPPED), lab.spec, *modules],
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


def kit_entries(lab: Lab, solution: Path | None = None) -> dict[str, bytes]:
    """Name in the zip -> contents: the notebook, the README, and the self-check's modules."""
    files = imported_files(self_check_modules(lab), lab)
    hidden = never_shipped(lab)
    leaked = sorted(n for n in files if any(n == x or n.startswith(x + ".") for x in hidden))
    if leaked:
        raise StudentKitError(
            f"the self-check imports {', '.join(leaked)}, which holds answers or hidden tests: "
            "students must not get it"
        )
    entries = {
        lab.notebook_name: student_notebook_text(solution or lab.solution_path).encode("utf-8"),
        "README.md": filled(lab.path(lab.kit_readme).read_text("utf-8"), lab).encode("utf-8"),
    }
    for path in sorted(set(files.values())):
        entries[kit_name(path, lab)] = path.read_bytes()
    return entries


def kit_name(path: Path, lab: Lab) -> str:
    """Where a module's file goes in the zip: the lab's under its package's folders (the probes
    too, which the self-check mounts from there), the engine's under `grader/`."""
    path = path.resolve()
    if path.is_relative_to(lab.root):
        package = Path(*lab.package.split("."))
        return (package / path.relative_to(lab.root)).as_posix()
    return path.relative_to(PACKAGE_ROOT).as_posix()


def write_student_kit(out: Path, lab: Lab, solution: Path | None = None) -> list[str]:
    """Write the student kit's zip (no folder at its root: it unzips beside the notebook)."""
    entries = kit_entries(lab, solution)
    return archive.write_zip(out, ((n, data, 0o644) for n, data in entries.items()))
