"""`python -m grader gradescope-zip OUT.zip`: the Gradescope autograder, `setup.sh` and
`run_autograder` at the zip's root, beside the kit's source that setup.sh installs: the grader, the
lab's package and its solution notebook. `grader-lab` at the root names the lab for both scripts:
a module, or a folder of the zip. `tested-versions.txt` pins the versions of the environment that
built the zip, for setup.sh to install."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Iterator
from pathlib import Path

from grader.authoring import archive
from grader.gradescope import SCRIPTS, TEMPLATES
from grader.model.lab import Lab, load_lab
from grader.reports.environment import TESTED_FILE, tested_requirements

KIT_ROOT = archive.KIT_ROOT
KIT_FILES = ("pyproject.toml",)  # required beside the package
OPTIONAL_FILES = ("README.md",)
LAB_FILE = "grader-lab"  # names the lab for setup.sh and run_autograder
LABS_FOLDER = "labs"  # where a lab from outside the grader package goes in the zip
SKIPPED = {"__pycache__", ".ipynb_checkpoints"}


def _tree(folder: Path, under: str) -> Iterator[tuple[str, Path]]:
    for path in sorted(folder.rglob("*")):
        parts = path.relative_to(folder).parts
        if path.is_file() and not SKIPPED & set(parts) and path.suffix not in {".pyc", ".tmp"}:
            yield "/".join((under, *parts)), path


def _lab_place(lab: Lab, kit: Path) -> str:
    """The lab's folder in the zip: where it is in the kit, or under labs/ when outside it."""
    package = kit / "grader"
    if lab.root.is_relative_to(package):
        return ""  # shipped with the grader package
    return f"{LABS_FOLDER}/{lab.root.name}"


def entries(kit: Path, lab: Lab) -> Iterator[tuple[str, Path]]:
    """(name in the zip, file on disk), in a stable order."""
    for script in SCRIPTS:
        yield script, TEMPLATES / script
    yield from _tree(kit / "grader", "grader")
    place = _lab_place(lab, kit)
    if place:
        yield from _tree(lab.root, place)
    for name in KIT_FILES:
        yield name, kit / name
    # The solution, unless it is already in a folder shipped above, at its place in the kit.
    solution = lab.solution_path.resolve()
    shipped = solution.is_relative_to(kit / "grader") or (
        bool(place) and solution.is_relative_to(lab.root)
    )
    if not shipped:
        if not solution.is_relative_to(kit):
            raise FileNotFoundError(
                f"the lab's solution {solution} is neither in the kit nor in the lab"
            )
        yield solution.relative_to(kit).as_posix(), solution
    for name in OPTIONAL_FILES:
        if (kit / name).is_file():
            yield name, kit / name


def lab_spec(lab: Lab, kit: Path) -> str:
    """What `grader-lab` holds: the lab's module, or its folder in the zip."""
    return _lab_place(lab, kit) or lab.package


def write_zip(out: Path, lab: Lab, kit: Path = KIT_ROOT) -> list[str]:
    """Write the autograder zip for `lab`; the names it holds."""
    missing = [name for name in KIT_FILES if not (kit / name).is_file()]
    if missing or not lab.solution_path.is_file():
        missing = missing or [str(lab.solution_path)]
        raise FileNotFoundError(f"not a checkout of the kit ({kit}): no {', '.join(missing)}")
    files = [
        (name, path.read_bytes(), 0o755 if name in SCRIPTS else 0o644)
        for name, path in entries(kit, lab)
    ]
    files.append((LAB_FILE, (lab_spec(lab, kit) + "\n").encode(), 0o644))
    # The versions this environment grades with: setup.sh installs exactly these (torch's CPU
    # build among them), and a report names any that differ.
    files.append((TESTED_FILE, tested_requirements(lab.packages).encode(), 0o644))
    return archive.write_zip(out, files)


def main(argv: list[str] | None = None, lab: Lab | None = None) -> int:
    lab = lab or load_lab()
    parser = argparse.ArgumentParser(prog="python -m grader gradescope-zip", description=__doc__)
    parser.add_argument("out", type=Path, metavar="OUT.zip", help="where to write the zip")
    args = parser.parse_args(argv)
    try:
        names = write_zip(args.out, lab)
    except OSError as error:
        print(f"gradescope-zip: {error}", file=sys.stderr)
        return 1
    print(f"wrote {args.out} ({len(names)} files): upload it as the assignment's autograder")
    return 0
