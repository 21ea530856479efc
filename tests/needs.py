"""What a test file needs from the machine (bubblewrap, a browser): skipped without it, saying how
to install it, except in CI, which installs everything (.ci/run) and so must fail instead."""

from __future__ import annotations

import os

import pytest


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
