"""The watchdog: while a probe runs, it stops from outside a call of a student's function that
outlives its timeout.

Such a call stopped the kernel's timer, or ignores its signals, or sleeps in C code. The watchdog,
a thread of the grader, reads the call's deadline, which the kernel-side code announces, and kills
the kernel KILL_DELAY seconds after it.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

from grader.kernel_side.calls import read_deadline

if TYPE_CHECKING:
    from grader.execution.kernel import Kernel

# Seconds past a call's deadline before the watchdog kills the kernel: the kernel's own timer
# fires at the deadline and stops a call that lets it; this is only for one that does not.
KILL_DELAY = 2.0
WATCH_INTERVAL = 0.05  # seconds between the watchdog's looks at the deadline


@dataclass(frozen=True)
class Stopped:
    """A call the watchdog stopped: the graded function, as the kernel named it, its timeout, and
    how long past that timeout it was killed (KILL_DELAY, and the watchdog's interval at most)."""

    function: str
    timeout: float
    overrun: float


class Watchdog:
    """While a probe runs: kill the kernel once a call of the student's has outlived its deadline
    by KILL_DELAY (the call stopped the kernel's timer, ignores its signals, or sleeps in C)."""

    def __init__(self, kernel: Kernel) -> None:
        self.kernel = kernel
        self.path = kernel.host(kernel.scratch.probes / "deadline")
        self.stopped: Stopped | None = None
        self._done = threading.Event()
        self._thread = threading.Thread(target=self._watch, name="watchdog", daemon=True)

    def __enter__(self) -> Watchdog:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._done.set()
        self._thread.join()

    def _watch(self) -> None:
        while not self._done.wait(WATCH_INTERVAL):
            try:
                deadline, timeout, function = read_deadline(self.path)
            except OSError:  # the kernel (and with it its sandbox's folders) is gone
                return
            if deadline and time.monotonic() > deadline + KILL_DELAY:
                self.kernel.kill()
                self.stopped = Stopped(function, timeout, time.monotonic() - deadline)
                return
