"""The environment a grading ran in, as one line's worth of versions: settles "passes on my
machine, fails in the grader" by comparing two of them (the self-check prints the student's)."""

from __future__ import annotations

import platform
from importlib import metadata
from typing import Any

PACKAGES = ("torch", "gymnasium", "numpy", "nbclient", "ipykernel")


def _version(package: str) -> str:
    try:
        return metadata.version(package)
    except metadata.PackageNotFoundError:
        return "not installed"


def fingerprint(**extra: Any) -> dict[str, Any]:
    """Python's and the lab's packages' versions (the kernel runs this same interpreter), plus
    `extra` (the grader's version, the seed, the isolation)."""
    return {"python": platform.python_version(), **{p: _version(p) for p in PACKAGES}, **extra}
