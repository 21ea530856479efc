"""The environment a grading ran in, as one line's worth of versions (the report's `environment`,
`render.environment_text` its words): settles "passes on my machine, fails in the grader" by
comparing two of them (the self-check prints the student's). Nothing here talks to a kernel: the
kernel runs this same interpreter, so its versions are read here.

A Gradescope zip records the versions of the environment that built it (`tested-versions.txt`,
pip's requirement format: what setup.sh installs); where that record is present, the fingerprint
also says which versions differ from it (`untested`)."""

from __future__ import annotations

import functools
import platform
from importlib import metadata
from pathlib import Path
from typing import Any

ENGINE_PACKAGES = ("nbclient", "ipykernel")  # what runs every lab's notebooks
# What a grading's results depend on besides the lab's own libraries (`Lab.packages`), pinned by a
# Gradescope zip to the versions it was built with.
PINNED = (*ENGINE_PACKAGES, "jupyter_client", "nbformat")
TESTED_FILE = "tested-versions.txt"
KIT_ROOT = Path(__file__).resolve().parents[2]  # the checkout (or the unpacked zip) around grader/


@functools.cache  # (what this process runs: a package installed since is not what it imported)
def _version(package: str) -> str:
    try:
        return metadata.version(package)
    except metadata.PackageNotFoundError:
        return "not installed"


def _public(version: str) -> str:
    """A version without its local label (torch's `2.13.0+cpu` is `2.13.0`, as pip compares)."""
    return version.split("+", 1)[0]


def tested_requirements(packages: tuple[str, ...] = ()) -> str:
    """The versions here of the lab's `packages` and the engine's, as requirements
    (`torch==2.13.0`), one per line."""
    names = dict.fromkeys([*packages, *PINNED])
    return "".join(
        f"{name}=={_public(_version(name))}\n"
        for name in names
        if _version(name) != "not installed"
    )


def tested_versions(root: Path = KIT_ROOT) -> dict[str, str]:
    """The versions the kit at `root` was tested with ({} where it records none)."""
    try:
        lines = (root / TESTED_FILE).read_text(encoding="utf-8").splitlines()
    except OSError:
        return {}
    pinned = (line.split("==", 1) for line in lines if "==" in line)
    return {name.strip(): version.strip() for name, version in pinned}


def fingerprint(
    packages: tuple[str, ...] = (), root: Path = KIT_ROOT, **extra: Any
) -> dict[str, Any]:
    """Python's version, the lab's `packages`' and the engine's (the kernel runs this same
    interpreter), plus `extra` (the grader's version, the seed, the isolation) and, where the kit
    records the versions it was tested with, those that differ here."""
    names = dict.fromkeys([*packages, *ENGINE_PACKAGES])
    found = {"python": platform.python_version(), **{p: _version(p) for p in names}, **extra}
    differ = [
        f"{name} {_public(_version(name))} (tested with {version})"
        for name, version in tested_versions(root).items()
        if _public(_version(name)) != version
    ]
    if differ:
        found["untested"] = ", ".join(differ)
    return found
