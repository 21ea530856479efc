"""What happened to a grading's notebook, in sentences for people: the execution's message in
the report, and why a cell was skipped."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Protocol

from grader.execution.bounded import OutputBound
from grader.execution.config import ExecutionConfig
from grader.execution.hangs import PASSED_OVER, Hang
from grader.execution.watchdog import Stopped
from grader.model.results import ExecutionError


class _Grading(Protocol):
    """What the messages read of a grading (execution/run.py's): what happened to its cells, its
    probes and its output."""

    own_cells: int
    errors: Sequence[ExecutionError]
    skipped: Mapping[int, str]  # cell index -> why
    passed_over: Mapping[int, str]  # cell index -> why, after a hang
    notes: Mapping[str, list[int]]  # a limit reached -> its cells
    not_done: Mapping[int, str]
    probe_deaths: Sequence[str]
    stopped_calls: Mapping[str, Stopped]
    unread: Mapping[str, str]
    hung: Mapping[str, Hang]
    bound: OutputBound


def _size(size: int | None) -> str:
    if not size:
        return "no limit"
    for unit, scale in (("GiB", 2**30), ("MiB", 2**20)):
        if size >= scale:
            return f"{size / scale:g} {unit}"
    return f"{size} bytes"


def over_memory_text(config: ExecutionConfig) -> str:
    """Why a cell that took the grading over its memory limit was skipped."""
    return (
        "went over the memory limit (the processes this notebook started used more than "
        f"{_size(config.limits.memory)} together and were stopped)"
    )


def _cells(numbers: list[int]) -> str:
    """ "cell 5", "cells 5, 7 and 9" (the message's first letter is made a capital at the end)."""
    numbers = sorted(set(numbers))
    if len(numbers) == 1:
        return f"cell {numbers[0]}"
    return "cells " + ", ".join(map(str, numbers[:-1])) + f" and {numbers[-1]}"


def _limit_notes(grading: _Grading, config: ExecutionConfig) -> list[str]:
    """What the grading's limits stopped, in plain words."""
    limits, notes, parts = config.limits, grading.notes, []
    over_memory = over_memory_text(config)
    memory = [n for n in notes.get("memory", []) if grading.skipped.get(n - 1) != over_memory]
    if memory:
        parts.append(
            f"the processes {_cells(memory)} started used more than {_size(limits.memory)} "
            "together: the memory limit stopped some of them"
        )
    if notes.get("processes"):
        parts.append(
            f"{_cells(notes['processes'])} tried to start more than {limits.processes} "
            "processes: the limit refused the rest"
        )
    if notes.get("disk"):
        parts.append(
            f"{_cells(notes['disk'])} filled the notebook's {_size(limits.disk)} of disk (its "
            "folder, /tmp or /dev/shm)"
        )
    return parts


def _probe_notes(grading: _Grading) -> list[str]:
    """What happened to the probes, where it was not what was asked."""
    parts = []
    for question in grading.probe_deaths:
        stopped = grading.stopped_calls.get(question)
        if stopped is None:
            how = f"the kernel died while checking {question}"
        else:
            how = (
                f"the grader stopped the kernel while checking {question}: a call of "
                f"{stopped.function or 'a graded function'} ran past its {stopped.timeout:g} s "
                "and could not be interrupted"
            )
        parts.append(
            f"{how}; the next questions were checked in a fresh kernel that ran the notebook again"
        )
    for question, why in grading.unread.items():
        parts.append(f"the check of {question} could not read what it observed ({why})")
    return parts


def _amount(size: int) -> str:
    """ "2 MiB", "983 MiB", "3.1 GiB": an amount of output, roughly."""
    if size >= 2**30:
        return f"{size / 2**30:.1f} GiB"
    return f"{size / 2**20:.0f} MiB" if size >= 2**20 else f"{size} bytes"


def _hang_notes(grading: _Grading) -> list[str]:
    """Which graded functions hung, and what the grading did not wait on again because of it."""
    parts = []
    for hang in grading.hung.values():
        if hang.cell is None:  # it hung in a probe: the probe's note says so
            continue
        why_over = PASSED_OVER.format(function=hang.function, cell=hang.cell)
        over = [i + 1 for i, why in grading.passed_over.items() if why == why_over]
        text = f"{hang.function} hung in cell {hang.cell}: the grader did not wait on it again"
        if over:
            verb = "calls" if len(over) == 1 else "call"
            text += f" ({_cells(over)}, which {verb} it, did not run but for their definitions)"
        parts.append(text)
    return parts


def _output_note(grading: _Grading) -> str:
    """ "cell 68 wrote 300 MiB of output: past the 1 MiB a cell keeps, the grader dropped it" ("" when
    nothing was dropped). The grader's own cells (the probes') are not named."""
    bound = grading.bound
    dropped = {i + 1: n for i, n in bound.dropped.items() if i < grading.own_cells and n}
    if not dropped:
        return ""
    verb = "wrote" if len(dropped) == 1 else "together wrote"
    return (
        f"{_cells(list(dropped))} {verb} more output than the grader keeps ({_size(bound.per_cell)} "
        f"a cell, {_size(bound.per_grading)} a notebook): {_amount(sum(dropped.values()))} of it was "
        "counted and dropped"
    )


def _malformed_note(grading: _Grading) -> str:
    """ "cell 4 sent an output or message that is not valid ...: the grader dropped it" ("" when
    none did). The grader's own cells (the probes') are not named."""
    malformed = {i + 1: n for i, n in grading.bound.malformed.items() if i < grading.own_cells}
    if not malformed:
        return ""
    count = sum(malformed.values())
    what = "an output or message" if count == 1 else f"{count} outputs or messages"
    verb = "is" if count == 1 else "are"
    it = "it" if count == 1 else "them"
    return (
        f"{_cells(list(malformed))} sent {what} that {verb} not valid (an output outside "
        "nbformat's schema, for instance display() of raw data that is not text, or a message "
        f"of its own the kernel's client cannot read): the grader dropped {it}"
    )


def _not_done_note(grading: _Grading) -> str:
    """ "the optional collect_long_data is not done yet (cell 63)" ("" when all is done)."""
    if not grading.not_done:
        return ""
    names = sorted({m.rsplit(" ", 1)[-1] for m in grading.not_done.values()})
    verb = "is" if len(names) == 1 else "are"
    return (
        f"the optional {' and '.join(names)} {verb} not done yet ({_cells(list(grading.not_done))} "
        "stopped at its stub)"
    )


def status_message(status: str, grading: _Grading, config: ExecutionConfig) -> str:
    """One line for a human: what happened to the notebook."""
    memory = _size(config.limits.memory)
    errors = grading.errors
    parts = []
    failing = [e.cell for e in errors if e.kind != "Timeout"]
    if status == "cell_errors":
        verb = "raised an error" if len(set(failing)) == 1 else "raised errors"
        parts.append(f"the notebook ran; {_cells(failing)} {verb}")
    elif status == "timeout":
        parts.append("the notebook ran over its time limit")
    if any(e.kind == "MemoryError" for e in errors):
        first = next(e for e in errors if e.kind == "MemoryError")
        parts.append(f"cell {first.cell} exceeded the memory limit ({memory})")
    over_memory = over_memory_text(config)
    for index, why in sorted(grading.skipped.items()):
        if why == over_memory:
            parts.append(
                f"cell {index + 1} went over the memory limit: the processes this notebook "
                f"started used more than {memory} together and were stopped; the cell was "
                "skipped and the notebook run again without it"
            )
    crashed = [i + 1 for i, why in sorted(grading.skipped.items()) if why != over_memory]
    if crashed:
        verb = "was" if len(crashed) == 1 else "were"
        again = "it" if len(crashed) == 1 else "them"
        parts.append(
            f"{_cells(crashed)} killed the kernel (a crash, an exit, the memory limit of "
            f"{memory}, or no answer after an interrupt) and {verb} skipped: the notebook was "
            f"run again without {again}"
        )
    parts += _limit_notes(grading, config)
    parts += _hang_notes(grading)
    parts += _probe_notes(grading)
    notes = [_not_done_note(grading), _output_note(grading), _malformed_note(grading)]
    notes = [note for note in notes if note]
    if status == "ok" and not parts:
        return f"The notebook ran without errors{''.join('; ' + note for note in notes)}."
    parts += notes
    if not parts:
        parts.append("the notebook's kernel died")
    text = "; ".join(parts)
    ending = "." if status == "cell_errors" and len(parts) == 1 else "; what ran was graded."
    return text[0].upper() + text[1:] + ending
