"""Imported last by the batch's forkserver: fills the caches that every grading fills alike, once,
so that each grader forked from the server starts with them (a quarter of a CPU second each).

Only pure-Python, read-only state: nbformat's compiled schema validator, jupyter's kernel spec, the
lab's questions (their modules imported), the reference functions' sources parsed from the solution
notebook, and its declared written answers. Nothing here runs torch (whose thread pools must not be
started before a fork) or any submission's code.
"""

from __future__ import annotations

import nbformat
from jupyter_client.kernelspec import KernelSpecManager

from grader.answers import solution_answers
from grader.execution.kernel import KERNEL_NAME
from grader.model.lab import load_lab
from grader.reference import load_reference
from grader.reference.solution import solution_path


def warm() -> None:
    """Fill the caches; a missing or broken solution is left for the grading itself to report."""
    for minor in (4, nbformat.v4.nbformat_minor):  # each minor has its own; 4.4 and 4.5 are usual
        nbformat.validator.get_validator(version=4, version_minor=minor)
    try:  # jupyter's paths and the kernel's spec, which every kernel's start looks up
        KernelSpecManager().get_kernel_spec(KERNEL_NAME)
    except Exception:  # noqa: BLE001 - the kernel's start says what is wrong
        pass
    try:
        load_lab().questions  # noqa: B018 - imports the lab's question modules, once
        load_reference()
        solution_answers(solution_path())
    except Exception:  # noqa: BLE001 - the grading reads it again and says what is wrong
        pass


warm()
