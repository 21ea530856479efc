"""What a test file needs from the machine (bubblewrap, a browser): skipped without it, saying how
to install it, except in CI, which installs everything (.ci/run) and so must fail instead."""

from __future__ import annotations

import os

import pytest

from grader.execution import resources
from grader.model.results import HeldLimits


def skip_unless_available(
    problem: str | None, purpose: str, hint: str
) -> list[pytest.MarkDecorator]:
    """Marks for a test file's `pytestmark`: none when `problem` is None; else a skip with `hint`,
    or, in CI, a failure at collection ("CI must <purpose>: ...")."""
    if problem is None:
        return []
    if os.environ.get("CI"):
        pytest.fail(f"CI must {purpose}: {problem}; {hint}", pytrace=False)
    return [pytest.mark.skip(reason=f"{problem}; {hint}")]


def cgroup_problem(environ: dict[str, str]) -> str | None:
    """Why a grading here gets no cgroup, and so only rlimits (None when it gets one): a cgroup
    made for the question and closed at once."""
    try:
        groups = resources._cgroup_groups("grader-check-", environ.get(resources.PARENT_VARIABLE))
    except resources.NoCgroup as error:
        return str(error)
    held = HeldLimits(None, None, None, None, "rlimit")
    resources.Boundary(resources.ResourceLimits(), held, groups).close()
    return None
