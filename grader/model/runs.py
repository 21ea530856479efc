"""What the grader asks of the kernel and what comes back, as plain values (no kernel machinery:
the checks and the students' self-check import this without nbclient)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

ProbeStatus = Literal["ok", "timeout", "kernel_died", "error", "skipped"]


@dataclass(frozen=True)
class ProbeRequest:
    """Ask the kernel to run the probe `kernel_side.probes.<probe>` for `question` on `inputs`."""

    question: str
    probe: str
    inputs: dict[str, Any]
    # `inputs` as the probe's files hold them (artefact_io.encode), when made already: a batch's
    # forkserver encodes its seed's once for all its gradings
    files: tuple[bytes, bytes] | None = None


@dataclass(frozen=True)
class ProbeRun:
    question: str
    status: ProbeStatus
    outputs: dict[str, Any]
    message: str = ""
    # The graded function whose call the grader stopped from outside (it ran past its timeout and
    # could not be interrupted: the kernel was killed), as the kernel named it; "" otherwise.
    culprit: str = ""
