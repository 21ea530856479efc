"""The execution's settings: what one grading's kernels and cells are given (GradingConfig, the
pipeline's, builds it for a lab)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from grader.execution import limits
from grader.execution.resources import ResourceLimits
from grader.model.results import Isolation

# Each question's id and its graded functions, in the lab's order
QuestionFunctions = tuple[tuple[str, tuple[str, ...]], ...]


@dataclass(frozen=True)
class ExecutionConfig:
    grading_mode: bool = True  # sets LAB_GRADING=1 in the kernel: no videos, short training
    cell_timeout: float = limits.CELL_TIMEOUT  # seconds for one cell of the submission
    probe_timeout: float = limits.PROBE_TIMEOUT  # seconds for the probes of one question
    budget: float = limits.BUDGET  # seconds for the notebook's cells, all runs of it together
    # (and as many again for the reruns after a probe's kernel died, all of them together)
    limits: ResourceLimits = field(default_factory=limits.default_resources)
    cgroup_parent: str | None = None  # a batch's cgroup parent (resources.prepare_parent)
    isolation: Isolation = "none"  # as chosen by isolation.resolve_isolation
    run_as: str | None = None  # run the kernel as this user (the grader must be root)
    unseen: tuple[Path, ...] = ()  # more folders no kernel may see (the solution's, a batch's)
    max_restarts: int = 3  # fresh kernels after cells that kill one
    probes: Path | None = None  # the lab's probes folder, copied into the kernel-side package
    scratch_prefix: str = "grading-"  # the scratch folder's name starts so (the lab's name)
    zygote: str | None = None  # a zygote's socket: bwrap kernels are forked from it (zygote.py)
    # The stubs of the optional parts (their NotImplementedError's messages): a cell that fails
    # only with one of them is an optional part not done yet, not an error.
    optional_stubs: frozenset[str] = frozenset()
    kernel_imports: tuple[str, ...] = ()  # imported in the background as the kernel starts
    home_template: Path | None = None  # what each kernel's home starts as a copy of (home.py)
    # Each question's graded functions, in the lab's order: a function that hung is not waited on
    # again, neither by a later cell nor by a question's probe (hangs.py). Or how to have them,
    # asked when first needed (a cell that hung, the probes): the grader's process then imports
    # the lab's questions while the kernel starts, not before (a second and more, torch's import).
    question_functions: QuestionFunctions | Callable[[], QuestionFunctions] = ()

    def functions_by_question(self) -> QuestionFunctions:
        given = self.question_functions
        return given() if callable(given) else given

    @property
    def graded_functions(self) -> tuple[str, ...]:
        return tuple(
            dict.fromkeys(f for _, functions in self.functions_by_question() for f in functions)
        )
