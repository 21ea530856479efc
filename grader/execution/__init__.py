"""Talking to the kernel: run a submission headlessly, then run the grader's probes in the same kernel.

This package knows nothing of grading: it returns plain artefacts (what ran, what failed, what the
probes wrote), and the checks judge them in the grader's own process.
"""

from grader.execution.kernel import ExecutionConfig, ProbeRun, run_submission
from grader.execution.notebook import InvalidNotebook, read_submission

__all__ = ["ExecutionConfig", "InvalidNotebook", "ProbeRun", "read_submission", "run_submission"]
