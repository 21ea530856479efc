"""A grading's time and memory limits, written once: the execution's defaults, the grading's, and
the command line's help all read them from here."""

CELL_TIMEOUT = 60.0  # seconds for one cell in grading mode
FULL_CELL_TIMEOUT = 300.0  # ... and in full mode (videos, long training)
BUDGET = 300.0  # seconds for all the notebook's cells in grading mode
FULL_BUDGET = 1200.0  # ... and in full mode
PROBE_TIMEOUT = 60.0  # seconds for the probes of one question, on top of the budget
MEMORY_LIMIT = 4 * 2**30  # bytes of address space for the kernel
MIN_MEMORY_LIMIT = 64 * 2**20  # bytes: no Python kernel starts in less (a smaller number
# given is a unit mistake, such as 4 meant as GiB)
TIMEOUT_MARGIN = 300.0  # seconds a grader process gets beyond its own longest before it is stopped


def cell_timeout(full: bool) -> float:
    return FULL_CELL_TIMEOUT if full else CELL_TIMEOUT


def budget(full: bool) -> float:
    return FULL_BUDGET if full else BUDGET
