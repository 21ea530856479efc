"""A fake kernel for the grading's core (grader/execution/run.py `run_in`): it answers, errs, hangs,
dies, floods or runs past the budget on cue, in no time (a fake clock), so that the restarts, the
budget, the crash and probe re-runs, the timeouts, a hang's single deadline and the output bound
are tested in milliseconds, without a kernel.

A cell's cue is its metadata's "fake" entry (its source stays Python, for what the grader reads of
it): {"do": "ok" | "error" | "hang" | "hang-dead" | "die" | "oom" | "flood", "seconds": S,
"ename": ..., "frames": [...], "bytes": N, "kernels": [K, ...] (only in those kernels; else ok)}. A probe's cue is the script's `probes[question]`:
{"do": "ok", "outputs": {...}} | {"do": "timeout"} | {"do": "die"} | {"do": "defeat", "function": F}.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import nbformat
from nbclient.exceptions import DeadKernelError

from grader.execution.bounded import OutputBound
from grader.execution.config import ExecutionConfig
from grader.execution.resources import Boundary, Events, ResourceLimits
from grader.execution.scratch import PROBE_PACKAGE, Scratch
from grader.kernel_side import artefact_io
from grader.kernel_side.calls import DEADLINE
from grader.model.results import HeldLimits


@dataclass
class Clock:
    """The grading's time: advanced by what the fake kernel's cells and probes take."""

    now: float = 1000.0

    def __call__(self) -> float:
        return self.now


@dataclass
class FakeBoundary(Boundary):
    """A boundary with no cgroup: its events are the fake kernel's (an OOM kill on cue)."""

    oom_kills: int = 0

    def events(self) -> Events:
        return Events(oom_kills=self.oom_kills)

    def kill(self) -> None:
        pass


def fake_boundary() -> FakeBoundary:
    return FakeBoundary(
        ResourceLimits(2**30, 64, 1.0, None), HeldLimits(2**30, 64, 1.0, None, "rlimit")
    )


@dataclass
class Script:
    """What every kernel of one grading does, and what they were asked (for the tests to read)."""

    clock: Clock = field(default_factory=Clock)
    probes: dict[str, dict[str, Any]] = field(default_factory=dict)
    started: int = 0
    ran: list[tuple[int, int]] = field(default_factory=list)  # (kernel, cell number from 1)
    probed: list[tuple[int, str]] = field(default_factory=list)  # (kernel, question)
    extras: list[str] = field(default_factory=list)  # the grader's other code sent
    responsive_after: int = 1  # seconds an interrupted kernel that answers takes to answer

    def start_kernel(
        self,
        nb: nbformat.NotebookNode,
        scratch: Scratch,
        config: ExecutionConfig,
        number: int,
        boundary: Boundary,
        submission: tuple[Path, str],
        bound: OutputBound,
    ) -> FakeKernel:
        return FakeKernel(self, nb, scratch, config, number, boundary, bound)


class FakeKernel:
    """Answers as grader.execution.kernel.Kernel does, on the cues of its script."""

    become = None

    def __init__(
        self,
        script: Script,
        nb: nbformat.NotebookNode,
        scratch: Scratch,
        config: ExecutionConfig,
        number: int,
        boundary: Boundary,
        bound: OutputBound,
    ) -> None:
        self.script, self.nb, self.scratch, self.config = script, nb, scratch, config
        self.number, self.boundary, self.bound = number, boundary, bound
        self.dead = False
        self.answers = True  # after an interrupt
        self.frames: list[str] = []

    # -- its life --

    def start(self) -> None:
        self.script.started += 1
        self.scratch.probes.mkdir(parents=True, exist_ok=True)
        (self.scratch.probes / "deadline").write_bytes(bytes(DEADLINE.size))

    def host(self, path: Path) -> Path:
        return path

    def alive(self) -> bool:
        return not self.dead

    def kill(self) -> None:
        self.dead = True

    def close(self) -> None:
        self.dead = True

    # -- cells --

    def execute(self, cell: nbformat.NotebookNode, index: int, timeout: float, **kw: Any) -> bool:
        if self.dead:
            raise DeadKernelError("dead")
        cue = cell.get("metadata", {}).get("fake", {"do": "ok"})
        self.script.ran.append((self.number, index + 1))
        do = cue.get("do", "ok") if self.number in cue.get("kernels", [self.number]) else "ok"
        seconds = float(cue.get("seconds", 0.01))
        if do in ("hang", "hang-dead") or seconds > timeout:
            self.script.clock.now += timeout
            self.answers = do != "hang-dead"
            self.frames = ["<module>", *cue.get("frames", [])]
            cell.outputs = [nbformat.v4.new_output("error", ename="KeyboardInterrupt", evalue="")]
            return True
        self.script.clock.now += seconds
        if do == "die":
            self.dead = True
            raise DeadKernelError("the kernel died")
        if do == "oom":
            self.dead = True
            assert isinstance(self.boundary, FakeBoundary)
            self.boundary.oom_kills += 1
            raise DeadKernelError("killed")
        if do == "error":
            error = nbformat.v4.new_output(
                "error", ename=cue.get("ename", "ValueError"), evalue=cue.get("evalue", "wrong")
            )
            cell.outputs = [error]
        if do == "flood":
            line = {"output_type": "stream", "name": "stdout", "text": "x" * 2**16}
            for _ in range(int(cue["bytes"]) // 2**16):
                if self.bound.admit(dict(line), 0, index):
                    cell.outputs.append(nbformat.v4.new_output("stream", text=line["text"]))
        self.bound.forget(index)
        return False

    def extra(self, source: str, timeout: float) -> tuple[nbformat.NotebookNode, bool]:
        cell = nbformat.v4.new_code_cell(source)
        self.nb.cells.append(cell)
        if self.dead:
            raise DeadKernelError("dead")
        if PROBE_PACKAGE not in source:
            self.script.extras.append(source)
            if source.startswith("def _grader_frames"):
                cell.outputs = [nbformat.v4.new_output("stream", text=" ".join(self.frames))]
            return cell, False
        question = next(q for q in self.script.probes if f"/{q.lower()}'" in source)
        self.script.probed.append((self.number, question))
        cue = self.script.probes[question]
        stem = self.scratch.probes / question.lower()
        if cue["do"] == "timeout":
            self.script.clock.now += timeout
            return cell, True
        if cue["do"] == "die":
            self.dead = True
            raise DeadKernelError("the kernel died")
        if cue["do"] == "defeat":  # announces a call long past its deadline: the watchdog's cue
            deadline = self.scratch.probes / "deadline"
            name = cue["function"].encode()
            deadline.write_bytes(DEADLINE.pack(0.001, 10.0, name))
            for _ in range(400):
                if self.dead:
                    raise DeadKernelError("killed by the watchdog")
                import time

                time.sleep(0.005)
            raise AssertionError("the watchdog never stopped the call")
        artefact_io.save(artefact_io.probe_files(stem)[1], cue.get("outputs", {}))
        return cell, False

    def responsive(self) -> bool:
        self.script.clock.now += self.script.responsive_after
        return self.answers and not self.dead

    def last_frames(self) -> list[str]:
        return list(self.frames) if self.answers else []
