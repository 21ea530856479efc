"""`python -m grader gradescope-zip OUT.zip`: the Gradescope autograder, `setup.sh` and
`run_autograder` at the zip's root, beside the kit's source that setup.sh installs."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Iterator
from pathlib import Path

import grader
from grader.authoring import archive
from grader.gradescope import SCRIPTS, TEMPLATES

KIT_ROOT = Path(grader.__file__).resolve().parent.parent
KIT_FILES = ("pyproject.toml", "solutions/lab3_solution.ipynb")  # required beside the package
OPTIONAL_FILES = ("README.md",)
SKIPPED = {"__pycache__", ".ipynb_checkpoints"}


def entries(kit: Path) -> Iterator[tuple[str, Path]]:
    """(name in the zip, file on disk), in a stable order."""
    for script in SCRIPTS:
        yield script, TEMPLATES / script
    package = kit / "grader"
    for path in sorted(package.rglob("*")):
        parts = path.relative_to(kit).parts
        if path.is_file() and not SKIPPED & set(parts) and path.suffix not in {".pyc", ".tmp"}:
            yield "/".join(parts), path
    for name in KIT_FILES:
        yield name, kit / name
    for name in OPTIONAL_FILES:
        if (kit / name).is_file():
            yield name, kit / name


def write_zip(out: Path, kit: Path = KIT_ROOT) -> list[str]:
    """Write the autograder zip; the names it holds."""
    missing = [name for name in KIT_FILES if not (kit / name).is_file()]
    if missing:
        raise FileNotFoundError(f"not a checkout of the kit ({kit}): no {', '.join(missing)}")
    return archive.write_zip(
        out,
        (
            (name, path.read_bytes(), 0o755 if name in SCRIPTS else 0o644)
            for name, path in entries(kit)
        ),
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m grader gradescope-zip", description=__doc__)
    parser.add_argument("out", type=Path, metavar="OUT.zip", help="where to write the zip")
    args = parser.parse_args(argv)
    try:
        names = write_zip(args.out)
    except OSError as error:
        print(f"gradescope-zip: {error}", file=sys.stderr)
        return 1
    print(f"wrote {args.out} ({len(names)} files): upload it as the assignment's autograder")
    return 0
