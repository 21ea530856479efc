"""A grading's limits, written once: the execution's defaults, the grading's, and the command
line's help all read them from here."""

from __future__ import annotations

from grader.execution.isolation import IsolationChoice
from grader.execution.resources import ResourceLimits

CELL_TIMEOUT = 60.0  # seconds for one cell in grading mode
FULL_CELL_TIMEOUT = 300.0  # ... and in full mode (videos, long training)
BUDGET = 300.0  # seconds for all the notebook's cells in grading mode
FULL_BUDGET = 1200.0  # ... and in full mode
PROBE_TIMEOUT = 60.0  # seconds for the probes of one question, on top of the budget (the only
# declaration: GradingConfig's and ExecutionConfig's default; the checks shrink their calls'
# timeouts to fit a shorter one, see checks.grading.fit_call_timeouts)
ISOLATION: IsolationChoice = "auto"  # bubblewrap where it runs, else another user, else none
ISOLATION_HELP = (
    "how the student's kernel is kept apart: bubblewrap, another user, or none "
    "[auto: the first of these that works here]"
)
# What everything a grading starts may use together (its cgroup's limits; per process where the
# machine offers no cgroup: see execution/resources.py).
MEMORY_LIMIT = 4 * 2**30  # bytes, page cache and tmpfs included, no swap
MIN_MEMORY_LIMIT = 64 * 2**20  # bytes: no Python kernel starts in less (a smaller number
# given is a unit mistake, such as 4 meant as GiB)
MAX_PROCESSES = 512  # processes and threads at once
CPUS = 1.0  # CPUs' worth of time: -j N gradings side by side do not starve each other
DISK_LIMIT = 2**30  # bytes the notebook's own folders may hold (its copy of the submission's
# folder, its home and temporary folder; /tmp and /dev/shm as much each)
MIN_DISK_LIMIT = 16 * 2**20  # bytes: less is a unit mistake (the submission must fit)
# Seconds an interrupted kernel has to answer again, counted from the interrupt, before it counts
# as dead: room for a busy machine, where a live kernel counted dead would be restarted and its
# cell skipped. (A live kernel answers within milliseconds; the wait is a hung kernel's cost.)
RESPONSE_TIMEOUT = 10
TIMEOUT_MARGIN = 300.0  # seconds a grader process gets beyond its own longest before it is stopped
# The thread pools' sizes (OpenMP's, MKL's), one thread each unless the TA's environment says
# otherwise: for the grader's own judges (torch reads them as it is imported) and, kept by the
# kernel's environment, for the kernels; a batch's workers and a single `grade` alike.
THREAD_VARIABLES = ("OMP_NUM_THREADS", "MKL_NUM_THREADS")


def cell_timeout(full: bool) -> float:
    return FULL_CELL_TIMEOUT if full else CELL_TIMEOUT


def budget(full: bool) -> float:
    return FULL_BUDGET if full else BUDGET


def with_one_thread(env: dict[str, str]) -> dict[str, str]:
    """`env` with THREAD_VARIABLES set to one thread where it does not set them itself."""
    return {**{name: "1" for name in THREAD_VARIABLES}, **env}


def default_resources() -> ResourceLimits:
    return ResourceLimits(MEMORY_LIMIT, MAX_PROCESSES, CPUS, DISK_LIMIT)
