"""The result of grading one submission, as plain values (the contract's report, section 3).

Failure is a value here, never an exception: a notebook that cannot be read still yields a
`GradingResults` with every question present and `execution.status` saying what happened.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Any, Literal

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
    detail: str = ""

    @property
    def for_ta(self) -> str:
        """The feedback a TA reads: a hidden test's full text, else what the student reads."""
        return self.detail or self.feedback

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "name": self.name,
            "score": self.score,
            "max_score": self.max_score,
            "status": self.status,
            "feedback": self.feedback,
            "hidden": self.hidden,
        }
        if self.detail:
            out["ta_detail"] = self.detail
        return out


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
    rollout: Rollout | None = field(default=None, compare=False)

    @property
    def score(self) -> float:
        return round(sum(t.score for t in self.tests), 6)

    @property
    def max_score(self) -> float:
        return round(sum(t.max_score for t in self.tests), 6)

    def to_dict(self) -> dict[str, Any]:
        return {
            "id": self.id,
            "score": self.score,
            "max_score": self.max_score,
            "tests": [t.to_dict() for t in self.tests],
        }


@dataclass(frozen=True)
class ExecutionError:
    """An error raised by one cell of the submission (`cell` counts all cells from 1, as authoring errors do)."""

    cell: int
    kind: str
    message: str

    def to_dict(self) -> dict[str, Any]:
        return {"cell": self.cell, "kind": self.kind, "message": self.message}


AnswerStatus = Literal["answered", "unanswered", "not_found"]


@dataclass(frozen=True)
class WrittenAnswer:
    """A written question and the student's answer to it, as found in the submission."""

    id: str  # e.g. "Q5.believable"
    question: str
    text: str  # the student's words, placeholder removed ("" unless answered)
    status: AnswerStatus

    def to_dict(self) -> dict[str, Any]:
        return {"id": self.id, "question": self.question, "text": self.text, "status": self.status}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> WrittenAnswer:
        return cls(data["id"], data.get("question", ""), data.get("text", ""), data["status"])


@dataclass(frozen=True)
class SkippedCell:
    """A cell that killed the kernel, and that the notebook's next run left out (`cell` from 1)."""

    cell: int
    why: str

    def to_dict(self) -> dict[str, Any]:
        return {"cell": self.cell, "why": self.why}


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
    held_by: HeldBy
    disk_held_by: Literal["tmpfs", "rlimit"] | None = None

    def to_dict(self) -> dict[str, Any]:
        return {
            "memory": self.memory,
            "processes": self.processes,
            "cpus": self.cpus,
            "disk": self.disk,
            "held_by": self.held_by,
            "disk_held_by": self.disk_held_by,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> HeldLimits:
        return cls(
            data.get("memory"),
            data.get("processes"),
            data.get("cpus"),
            data.get("disk"),
            data.get("held_by", "rlimit"),
            data.get("disk_held_by"),
        )


@dataclass(frozen=True)
class Usage:
    """What a grading used (the contract's `execution.resources`), from its cgroup's own counters:
    None where there is none to read."""

    peak_memory: int | None = None  # bytes
    peak_processes: int | None = None
    cpu_seconds: float | None = None

    def to_dict(self) -> dict[str, Any]:
        cpu = None if self.cpu_seconds is None else round(self.cpu_seconds, 3)
        return {
            "peak_memory": self.peak_memory,
            "peak_processes": self.peak_processes,
            "cpu_seconds": cpu,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Usage:
        return cls(data.get("peak_memory"), data.get("peak_processes"), data.get("cpu_seconds"))


@dataclass(frozen=True)
class ExecutionResult:
    status: ExecutionStatus
    seconds: float
    errors: tuple[ExecutionError, ...] = ()
    message: str = ""
    isolation: Isolation = (
        "none"  # what kept the student's code in its place (execution/isolation.py)
    )
    skipped_cells: tuple[SkippedCell, ...] = ()
    limits: HeldLimits | None = None  # None: no kernel was started (nothing to bound)
    resources: Usage | None = None
    # Cells that failed only because an optional part is not done yet (its stub still raises):
    # not errors, and named in the message.
    optional_not_done: tuple[int, ...] = ()

    @property
    def unisolated(self) -> bool:
        """True when the student's code ran with the grader's own rights (a kernel was started)."""
        return self.isolation == "none" and self.status != "invalid_notebook"

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "status": self.status,
            "seconds": round(self.seconds, 3),
            "errors": [e.to_dict() for e in self.errors],
            "isolation": self.isolation,
            "skipped_cells": [c.to_dict() for c in self.skipped_cells],
        }
        if self.message:
            out["message"] = self.message
        if self.limits is not None:
            out["limits"] = self.limits.to_dict()
        if self.resources is not None:
            out["resources"] = self.resources.to_dict()
        if self.optional_not_done:
            out["optional_not_done"] = list(self.optional_not_done)
        return out


@dataclass(frozen=True)
class Submitter:
    """One student named on a submission (a group's submission names several)."""

    name: str = ""
    id: str = ""
    email: str = ""

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "id": self.id, "email": self.email}


@dataclass(frozen=True)
class StudentInfo:
    """Who submitted and when (the contract's `student`): `submitted_at` is ISO 8601 or None
    when no time is known; `time_source` says where the time came from ("gradescope",
    "manifest", "mtime": the file's modification time, only on the TA's explicit flag)."""

    submitters: tuple[Submitter, ...] = ()
    submitted_at: str | None = None
    time_source: str = ""

    @property
    def names(self) -> str:
        return "; ".join(s.name for s in self.submitters if s.name)

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.names,
            "id": "; ".join(s.id for s in self.submitters if s.id),
            "email": "; ".join(s.email for s in self.submitters if s.email),
            "submitted_at": self.submitted_at,
            "time_source": self.time_source,
            "submitters": [s.to_dict() for s in self.submitters],
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> StudentInfo:
        people = tuple(
            Submitter(str(p.get("name", "")), str(p.get("id", "")), str(p.get("email", "")))
            for p in data.get("submitters", [])
        )
        if not people and (data.get("name") or data.get("id")):
            people = (Submitter(data.get("name", ""), data.get("id", ""), data.get("email", "")),)
        return cls(people, data.get("submitted_at"), data.get("time_source", ""))


@dataclass(frozen=True)
class LateInfo:
    """The late policy applied to a submission (the contract's `late`): whole days late (None:
    no submission time known), the points taken off, the score after them and why in words.
    `due` is the due date that applied (an extension's, where the student has one); `zeroed`
    is True past the policy's last day."""

    days: int | None
    penalty: float
    final_score: float
    why: str
    due: str = ""
    zeroed: bool = False

    def to_dict(self) -> dict[str, Any]:
        return {
            "days": self.days,
            "penalty": self.penalty,
            "final_score": self.final_score,
            "why": self.why,
            "due": self.due,
            "zeroed": self.zeroed,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> LateInfo:
        days = data.get("days")
        return cls(
            None if days is None else int(days),
            float(data.get("penalty", 0.0)),
            float(data.get("final_score", 0.0)),
            str(data.get("why", "")),
            str(data.get("due", "")),
            bool(data.get("zeroed", False)),
        )


@dataclass(frozen=True)
class GradingResults:
    submission: str
    questions: tuple[QuestionResult, ...]
    execution: ExecutionResult
    grader_version: str = field(default="")
    answers: tuple[WrittenAnswer, ...] = ()
    environment: dict[str, Any] = field(default_factory=dict, compare=False)
    # The lab graded: its name and the title its pages carry. Not in the JSON report (the
    # contract's format): whoever reads a report back knows its lab and says so (`from_dict`).
    lab: str = field(default="", compare=False)
    lab_title: str = field(default="", compare=False)
    # Who submitted it, and the late policy applied (a course's batch: grader/course).
    student: StudentInfo | None = None
    late: LateInfo | None = None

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
        out: dict[str, Any] = {
            "schema": SCHEMA_VERSION,
            "submission": self.submission,
            "score": self.score,
            "max_score": self.max_score,
            "questions": [q.to_dict() for q in self.questions],
            "answers": [a.to_dict() for a in self.answers],
            "execution": self.execution.to_dict(),
            "environment": dict(self.environment),
        }
        if self.grader_version:
            out["grader_version"] = self.grader_version
        if self.student is not None:
            out["student"] = self.student.to_dict()
        if self.late is not None:
            out["late"] = self.late.to_dict()
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any], lab: str = "", lab_title: str = "") -> GradingResults:
        """Read a contract report (section 3) back into the value it was written from, a report
        of the lab named `lab` titled `lab_title`."""
        questions = tuple(
            QuestionResult(
                q["id"],
                tuple(
                    TestResult(
                        t["name"],
                        float(t["score"]),
                        float(t["max_score"]),
                        t["status"],
                        t.get("feedback", ""),
                        bool(t.get("hidden", False)),
                        t.get("ta_detail", ""),
                    )
                    for t in q["tests"]
                ),
            )
            for q in data["questions"]
        )
        ex = data["execution"]
        errors = tuple(ExecutionError(e["cell"], e["kind"], e["message"]) for e in ex["errors"])
        skipped = tuple(SkippedCell(c["cell"], c["why"]) for c in ex.get("skipped_cells", []))
        execution = ExecutionResult(
            ex["status"],
            float(ex["seconds"]),
            errors,
            ex.get("message", ""),
            ex.get("isolation", "none"),
            skipped,
            HeldLimits.from_dict(ex["limits"]) if ex.get("limits") else None,
            Usage.from_dict(ex["resources"]) if ex.get("resources") else None,
            tuple(ex.get("optional_not_done", ())),
        )
        answers = tuple(WrittenAnswer.from_dict(a) for a in data.get("answers", []))
        return cls(
            data["submission"],
            questions,
            execution,
            data.get("grader_version", ""),
            answers,
            dict(data.get("environment", {})),
            lab,
            lab_title,
            StudentInfo.from_dict(data["student"]) if data.get("student") else None,
            LateInfo.from_dict(data["late"]) if data.get("late") else None,
        )

    def to_gradescope_dict(self) -> dict[str, Any]:
        """Gradescope's results.json: hidden tests become visible only after grades are published.
        Each written answer is one more test worth 0 points, for the TA and the student to read
        (a TA scores it by hand in Gradescope's manual grading: docs/ta-guide.md)."""
        tests = []
        for q in self.questions:
            for t in q.tests:
                tests.append(
                    {
                        "name": f"{q.id}: {t.name}",
                        "score": t.score,
                        "max_score": t.max_score,
                        "status": "passed" if t.status == "passed" else "failed",
                        "output": t.feedback,
                        "visibility": "after_published" if t.hidden else "visible",
                    }
                )
        tests.extend(_gradescope_answer(a) for a in self.answers)
        output = self.execution.message or f"Notebook execution: {self.execution.status}"
        if self.execution.unisolated:
            output += "\nWARNING: graded without isolation (the student's code ran with the grader's rights)."
        return {
            "score": self.score,
            "execution_time": round(self.execution.seconds, 3),
            "output": output,
            "output_format": "text",  # the message may quote a student's text: never rendered
            "visibility": "visible",
            "stdout_visibility": "hidden",
            "tests": tests,
        }


# How a written answer that is not there is flagged, to the student and to the TA (also in the
# Markdown and HTML feedback).
ANSWER_FLAGS = {
    "unanswered": "unanswered: still the placeholder",
    "not_found": (
        "not found: the answer cell was deleted or moved; write your answer in the cell right "
        "after its question (or tell your TA where it is)"
    ),
}


# Gradescope's results.json spec, "Output String Formatting": "text" (the default for tests)
# renders no HTML, Markdown or ANSI, so a student's answer is shown exactly as typed and nothing
# in it can run on Gradescope's pages; "md" renders "some basic markdown" without saying whether
# HTML inside it is sanitized.
def _gradescope_answer(answer: WrittenAnswer) -> dict[str, Any]:
    """A written answer as a results.json test: 0 points, passed when answered, its text as typed."""
    question = " ".join(re.sub(r"^\s*\**\s*Questions?\.\s*\**\s*", "", answer.question).split())
    if len(question) > 100:
        question = question[:97].rstrip() + "..."
    answered = answer.status == "answered"
    return {
        "name": f"Written {answer.id}: {question}" if question else f"Written {answer.id}",
        "score": 0.0,
        "max_score": 0.0,
        "status": "passed" if answered else "failed",
        "output": answer.text if answered else ANSWER_FLAGS.get(answer.status, answer.status),
        "output_format": "text",
        "visibility": "visible",
    }
