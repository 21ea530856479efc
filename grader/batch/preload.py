"""Imported last by a batch's forkserver (after `workers.PRELOAD` and the lab's question modules):
what every grading of the batch makes alike is made here once, and each worker forked from the
server starts with it (`pipeline.warm`: the lab's questions, the reference, every question's inputs
for the batch's seed, ...). Each submission is still graded in a process of its own.

The batch names its lab to the server by `GRADER_LAB` (`workers.Workers`), the one way across into
that process; without it, nothing is made here.
"""

from __future__ import annotations

import gc
import os

from grader.execution.isolation import bwrap_problem
from grader.model.lab import LAB_VARIABLE, lab_of_environment
from grader.pipeline import warm


def preload() -> None:
    """Warm the batch's lab (what fails is left for each grading to report, as it would), then
    freeze what the server holds: a worker's collections of garbage no longer visit (and so
    copy, page by page) the objects it inherited, a third of a worker's CPU."""
    if os.environ.get(LAB_VARIABLE):
        try:
            warm(lab_of_environment(os.environ))
        except Exception:  # noqa: BLE001 - each grading says what is wrong, as it would without
            pass
        # What a worker's isolation asks (resolve_isolation: bwrap_problem(run_as), run_as None:
        # a key of its own in the check's cache, which `warm` fills as bwrap_problem()): else
        # every worker runs bubblewrap once more to learn what the server knows
        bwrap_problem(None)
    gc.freeze()


preload()
