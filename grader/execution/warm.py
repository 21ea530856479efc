"""Imported by the batch's forkserver: fills the caches that every grading fills alike, once, so
that each grader forked from the server starts with them.

Only pure-Python, read-only state: nbformat's compiled schema validators, and the outputs' own
(`bounded.output_validator`). The lab's question modules, and what they import, are the
forkserver's preload list too (`batch.workers.judging_modules`). Nothing here runs torch (whose
thread pools must not be started before a fork) or any submission's code. (The kernel's spec is
no longer looked up: a grading's kernel manager has its own, `execution.manager.KERNEL_ARGV`.)
"""

from __future__ import annotations

import nbformat

from grader.execution.bounded import OUTPUT_FIELDS, output_validator


def warm() -> None:
    """Fill the caches; what fails is left for the grading itself to report."""
    for minor in (4, nbformat.v4.nbformat_minor):  # each minor has its own; 4.4 and 4.5 are usual
        nbformat.validator.get_validator(version=4, version_minor=minor)
    for kind in OUTPUT_FIELDS:
        output_validator(kind)


warm()
