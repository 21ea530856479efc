"""The result of grading one submission, as plain values (the contract's report, section 3).

Failure is a value here, never an exception: a notebook that cannot be read still yields a
`GradingResults` with every question present and `execution.status` saying what happened.

Its JSON is derived from the fields (grader/model/codec.py: what each class declares beside
them is a key renamed or left out, a number's digits and the key order); Gradescope's format is
grader/gradescope/results.py, the texts for people grader/reports/render.py.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar, Literal

from grader.model.codec import decode, encode, json_field

if TYPE_CHECKING:  # (numpy itself is not imported before a grading's kernel starts)
    import numpy as np

SCHEMA_VERSION = 1

TestStatus = Literal["passed", "failed", "error", "timeout"]
# kernel_died: the student's kernel; grader_error: the grader's own failure (a bug, a killed or
# crashed grader process), never the submission's.
ExecutionStatus = Literal[
    "ok", "cell_errors", "timeout", "kernel_died", "invalid_notebook", "grader_error"
]
Isolation = Literal["bwrap", "user", "none"]  # the contract's execution.isolation
HeldBy = Literal["cgroup2", "cgroup1", "rlimit"]  # what held a grading's limits


@dataclass(frozen=True)
class TestResult:
    """One check of one question: points earned out of `max_score`, and what the student should read."""

    name: str
    score: float
    max_score: float
    status: TestStatus
    feedback: str = ""
    hidden: bool = False
    # A hidden test's full feedback, for the TA only (its `feedback` is what a student may see:
    # the kind of failure, never the inputs or any text the submission produced). Never rendered
    # for students: only the JSON report keeps it.
    detail: str = json_field("", name="ta_detail", omit="empty")

    def to_dict(self) -> dict[str, Any]:
        return encode(self)


@dataclass(frozen=True)
class Rollout:
    """A trajectory the student's model predicted open-loop beside the true one, for the feedback
    page (not part of the JSON report): arrays of shape (steps + 1, variables), in the state's
    units; `variables` names each (with its unit), as the lab calls it."""

    true_states: np.ndarray = field(compare=False)
    predicted_states: np.ndarray = field(compare=False)
    caption: str = ""
    variables: tuple[str, ...] = ()


@dataclass(frozen=True)
class QuestionResult:
    id: str
    tests: tuple[TestResult, ...]
    rollout: Rollout | None = field(default=None, compare=False)  # not in the JSON

    JSON_KEYS: ClassVar = ("id", "score", "max_score", "tests")

    @property
    def score(self) -> float:
        return round(sum(t.score for t in self.tests), 6)

    @property
    def max_score(self) -> float:
        return round(sum(t.max_score for t in self.tests), 6)

    def to_dict(self) -> dict[str, Any]:
        return encode(self)


@dataclass(frozen=True)
class ExecutionError:
    """An error raised by one cell of the submission (`cell` counts all cells from 1, as authoring errors do)."""

    cell: int
    kind: str
    message: str

    def to_dict(self) -> dict[str, Any]:
        return encode(self)


AnswerStatus = Literal["answered", "unanswered", "not_found"]


@dataclass(frozen=True)
class WrittenAnswer:
    """A written question and the student's answer to it, as found in the submission."""

    id: str  # e.g. "Q5.believable"
    question: str = json_field(missing="")
    text: str = json_field(
        missing=""
    )  # the student's words, placeholder removed ("" unless answered)
    status: AnswerStatus = json_field()

    def to_dict(self) -> dict[str, Any]:
        return encode(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> WrittenAnswer:
        return decode(cls, data)


@dataclass(frozen=True)
class SkippedCell:
    """A cell that killed the kernel, and that the notebook's next run left out (`cell` from 1)."""

    cell: int
    why: str

    def to_dict(self) -> dict[str, Any]:
        return encode(self)


@dataclass(frozen=True)
class HeldLimits:
    """A grading's limits as they held (the contract's `execution.limits`), for everything its
    submission started together: a limit that could not be set is None. `held_by` says what
    enforced memory, processes and CPU (a cgroup, or per-process rlimits); `disk_held_by` whether
    the working folder is bounded as a whole (a sized tmpfs) or per file (RLIMIT_FSIZE)."""

    memory: int | None
    processes: int | None
    cpus: float | None
    disk: int | None
    held_by: HeldBy = json_field(missing="rlimit")
    disk_held_by: Literal["tmpfs", "rlimit"] | None = None

    def to_dict(self) -> dict[str, Any]:
        return encode(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> HeldLimits:
        return decode(cls, data)


@dataclass(frozen=True)
class Usage:
    """What a grading used (the contract's `execution.resources`), from its cgroup's own counters:
    None where there is none to read."""

    peak_memory: int | None = None  # bytes
    peak_processes: int | None = None
    cpu_seconds: float | None = json_field(None, digits=3)

    def to_dict(self) -> dict[str, Any]:
        return encode(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Usage:
        return decode(cls, data)


@dataclass(frozen=True)
class ExecutionResult:
    status: ExecutionStatus
    seconds: float = json_field(digits=3)
    errors: tuple[ExecutionError, ...] = ()
    message: str = json_field("", omit="empty")
    isolation: Isolation = (
        "none"  # what kept the student's code in its place (execution/isolation.py)
    )
    skipped_cells: tuple[SkippedCell, ...] = ()
    # None: no kernel was started (nothing to bound)
    limits: HeldLimits | None = json_field(None, omit="none")
    resources: Usage | None = json_field(None, omit="none")
    # Cells that failed only because an optional part is not done yet (its stub still raises):
    # not errors, and named in the message.
    optional_not_done: tuple[int, ...] = json_field((), omit="empty")

    JSON_KEYS: ClassVar = (
        "status",
        "seconds",
        "errors",
        "isolation",
        "skipped_cells",
        "message",
        "limits",
        "resources",
        "optional_not_done",
    )

    @property
    def unisolated(self) -> bool:
        """True when the student's code ran with the grader's own rights (a kernel was started)."""
        return self.isolation == "none" and self.status != "invalid_notebook"


@dataclass(frozen=True)
class Submitter:
    """One student named on a submission (a group's submission names several)."""

    name: str = ""
    id: str = ""
    email: str = ""

    def to_dict(self) -> dict[str, Any]:
        return encode(self)


@dataclass(frozen=True)
class StudentInfo:
    """Who submitted and when (the contract's `student`): `submitted_at` is ISO 8601 or None
    when no time is known; `time_source` says where the time came from ("gradescope",
    "manifest", "mtime": the file's modification time, only on the TA's explicit flag)."""

    submitters: tuple[Submitter, ...] = ()
    submitted_at: str | None = None
    time_source: str = ""

    # The submitters' names, ids and emails joined (the report's flat keys), then the list.
    JSON_KEYS: ClassVar = ("names", "ids", "emails", "submitted_at", "time_source", "submitters")
    JSON_NAMES: ClassVar = {"names": "name", "ids": "id", "emails": "email"}

    @property
    def names(self) -> str:
        return "; ".join(s.name for s in self.submitters if s.name)

    @property
    def ids(self) -> str:
        return "; ".join(s.id for s in self.submitters if s.id)

    @property
    def emails(self) -> str:
        return "; ".join(s.email for s in self.submitters if s.email)

    def to_dict(self) -> dict[str, Any]:
        return encode(self)

    @classmethod
    def json_upgrade(cls, data: dict[str, Any]) -> dict[str, Any]:
        """A report written before `submitters`: its one student from the flat keys."""
        if not data.get("submitters") and (data.get("name") or data.get("id")):
            one = {k: data.get(k, "") for k in ("name", "id", "email")}
            return {**data, "submitters": [one]}
        return data

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> StudentInfo:
        return decode(cls, data)


@dataclass(frozen=True)
class LateInfo:
    """The late policy applied to a submission (the contract's `late`): whole days late (None:
    no submission time known), the points taken off, the score after them and why in words.
    `due` is the due date that applied (an extension's, where the student has one); `zeroed`
    is True past the policy's last day."""

    days: int | None
    penalty: float = json_field(missing=0.0)
    final_score: float = json_field(missing=0.0)
    why: str = json_field(missing="")
    due: str = ""
    zeroed: bool = False

    def to_dict(self) -> dict[str, Any]:
        return encode(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> LateInfo:
        return decode(cls, data)


@dataclass(frozen=True)
class GradingResults:
    submission: str
    questions: tuple[QuestionResult, ...]
    execution: ExecutionResult
    grader_version: str = json_field("", omit="empty")
    answers: tuple[WrittenAnswer, ...] = ()
    environment: dict[str, Any] = field(default_factory=dict, compare=False)
    # The lab graded: its name and the title its pages carry. Not in the JSON report (the
    # contract's format): whoever reads a report back knows its lab and says so (`from_dict`).
    lab: str = field(default="", compare=False)
    lab_title: str = field(default="", compare=False)
    # Who submitted it, and the late policy applied (a course's batch: grader/course).
    student: StudentInfo | None = json_field(None, omit="none")
    late: LateInfo | None = json_field(None, omit="none")

    JSON_KEYS: ClassVar = (
        "schema",
        "submission",
        "score",
        "max_score",
        "questions",
        "answers",
        "execution",
        "environment",
        "grader_version",
        "student",
        "late",
    )

    @property
    def schema(self) -> int:
        return SCHEMA_VERSION

    @property
    def score(self) -> float:
        return round(sum(q.score for q in self.questions), 6)

    @property
    def max_score(self) -> float:
        return round(sum(q.max_score for q in self.questions), 6)

    def question(self, qid: str) -> QuestionResult:
        for q in self.questions:
            if q.id == qid:
                return q
        raise KeyError(qid)

    def to_dict(self) -> dict[str, Any]:
        """The contract's JSON report (schema 1)."""
        return encode(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any], lab: str = "", lab_title: str = "") -> GradingResults:
        """Read a contract report (section 3) back into the value it was written from, a report
        of the lab named `lab` titled `lab_title`. Raises KeyError, TypeError or ValueError for
        a dict that is not a report (`load_report` says None instead)."""
        return decode(cls, data, lab=lab, lab_title=lab_title)


def load_report(path: Path, lab: str = "", lab_title: str = "") -> GradingResults | None:
    """The report at `path` read back (`GradingResults.from_dict`); None when it is missing,
    is not JSON or is not a report: whoever reads a folder of reports says so, never raises."""
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return report_of(data, lab, lab_title)


def report_of(data: Any, lab: str = "", lab_title: str = "") -> GradingResults | None:
    """`data` (a report's JSON, parsed) read back; None when it is not a report."""
    if not isinstance(data, dict):
        return None
    try:
        return GradingResults.from_dict(data, lab, lab_title)
    except (KeyError, TypeError, ValueError, AttributeError):
        return None
