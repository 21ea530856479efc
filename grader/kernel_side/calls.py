"""Calling a student's function safely from a probe, and swapping in reference callees."""

from __future__ import annotations

import _signal
import contextlib
import mmap
import os
import signal
import struct
import threading
import time
import traceback
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .artefact_io import open_regular

# signal.signal itself, without the enum conversions of the `signal` module's wrapper: those were
# two thirds of a timed call's own cost (a probe makes thousands: Q2's took 0.34 s, 0.14 s now).
# It takes and gives back plain ints for SIG_DFL and SIG_IGN, which is all _restore needs.
_set_handler = _signal.signal
MAX_EXCERPT_LINES = 4
REARM_SECONDS = 0.5  # a timeout the function swallows (a bare except) is raised again this often
# The deadline of the timed call running now, for the grader's watchdog, which kills the kernel
# when a call outlives it (a function that stops the timer or ignores its signal): the deadline
# (time.monotonic(), which the sandbox shares with the grader; 0 when no call runs), the call's
# timeout, and the graded function's name. Written into a file the grader made (`watched`).
DEADLINE = struct.Struct("<dd64s")
_deadline: list[mmap.mmap] = []  # the mapping while a probe runs (`watched`), else empty


class CallTimeout(BaseException):
    """Raised in the main thread when a student's function runs past its call's timeout (a
    BaseException, so that `except Exception` in the student's code does not swallow it)."""


@dataclass
class Call:
    value: Any
    error: dict[str, str] | None  # {"kind": ..., "message": ..., "excerpt": ...}

    @property
    def ok(self) -> bool:
        return self.error is None


def describe(error: BaseException) -> dict[str, str]:
    """A one-line description of an exception and a short excerpt of where it happened."""
    frames = traceback.extract_tb(error.__traceback__)
    student = [f for f in frames if not f.filename.endswith(".py") or "ipykernel" in f.filename]
    shown = (student or frames)[-MAX_EXCERPT_LINES:]
    excerpt = "\n".join(f"line {f.lineno}: {(f.line or '').strip()}" for f in shown)
    message = str(error).strip().splitlines()[0][:300] if str(error).strip() else ""
    return {"kind": type(error).__name__, "message": message, "excerpt": excerpt}


@contextlib.contextmanager
def watched(path: str | None) -> Iterator[None]:
    """While the block runs, every timed call writes its deadline into the grader's file `path`
    (none given: the self-check, with no watchdog)."""
    if not path:
        yield
        return
    fd = os.open(path, os.O_RDWR)
    try:
        mapping = mmap.mmap(fd, DEADLINE.size)
    finally:
        os.close(fd)
    _deadline.append(mapping)
    try:
        yield
    finally:
        _deadline.remove(mapping)
        DEADLINE.pack_into(mapping, 0, 0.0, 0.0, b"")
        mapping.close()


def _announce(deadline: float, timeout: float, name: str) -> None:
    for mapping in _deadline:
        DEADLINE.pack_into(mapping, 0, deadline, timeout, name.encode()[:64])


def read_deadline(path: Path) -> tuple[float, float, str]:
    """The grader's side: the running call's deadline, timeout and function (0, 0, "": none, or
    the file is no longer the grader's: a link or a pipe the submission put in its place, never
    followed nor waited on). An OSError when it is gone (the kernel's sandbox with it)."""
    try:
        file = open_regular(path)
    except ValueError:
        return 0.0, 0.0, ""
    with file:
        data = file.read(DEADLINE.size)
    if len(data) < DEADLINE.size:
        return 0.0, 0.0, ""
    deadline, timeout, name = DEADLINE.unpack(data)
    return deadline, timeout, name.rstrip(b"\0").decode("ascii", "replace")


def _timer_available() -> bool:
    return hasattr(signal, "setitimer") and threading.current_thread() is threading.main_thread()


def run_timed(
    function: Callable[..., Any],
    args: tuple[Any, ...],
    timeout: float | None,
    shown: str,
    name: str = "",
) -> Call:
    """`function(*args)` with at most `timeout` seconds of wall time (when the process can arm a
    timer: on the main thread, where signals exist); any failure becomes a value, a timeout the
    error kind "timeout". Its deadline is announced to the grader's watchdog as the call of the
    graded function `name`: a call that defeats the timer is stopped from outside."""
    timed = timeout is not None and timeout > 0 and _timer_available()
    fired: list[bool] = []
    armed = [timed]

    def on_alarm(signum: int, frame: Any) -> None:
        if armed[0]:
            fired.append(True)
            raise CallTimeout

    previous_handler: Any = None
    previous_timer = (0.0, 0.0)
    started = time.monotonic()
    if timed:
        previous_handler = _set_handler(signal.SIGALRM, on_alarm)
        previous_timer = signal.setitimer(signal.ITIMER_REAL, timeout, REARM_SECONDS)
        _announce(started + timeout, timeout, name)
    try:
        try:
            value = function(*args)
        finally:
            armed[0] = False  # from here on a late alarm is ignored
            if timed:
                _announce(0.0, 0.0, "")
        if fired:  # the function swallowed the timeout and returned anyway
            raise CallTimeout
        return Call(value, None)
    except KeyboardInterrupt:
        raise  # the grader's timeout for the whole probe: let it stop the probe
    except CallTimeout as error:
        described = describe(error)
        message = f"{shown} did not return within {timeout:g} s"
        return Call(None, {"kind": "timeout", "message": message, "excerpt": described["excerpt"]})
    except BaseException as error:  # noqa: BLE001 - SystemExit from a student's function included
        return Call(None, describe(error))
    finally:
        if timed:
            _restore(previous_handler, previous_timer, time.monotonic() - started)


def _restore(handler: Any, timer: tuple[float, float], elapsed: float) -> None:
    """Put back the SIGALRM handler and the timer that were there before the call."""
    signal.setitimer(signal.ITIMER_REAL, 0)
    _set_handler(signal.SIGALRM, signal.SIG_DFL if handler is None else handler)
    delay, interval = timer
    if delay > 0:  # someone else's timer was running: it goes on with what it had left
        signal.setitimer(signal.ITIMER_REAL, max(delay - elapsed, 1e-3), interval)


def call(
    namespace: dict[str, Any],
    name: str,
    *args: Any,
    timeout: float | None = None,
    shown: str | None = None,
) -> Call:
    """Call the student's `name(*args)`, for at most `timeout` seconds; any failure becomes a value,
    never an exception. `shown` is how the call reads in the feedback (default `name(...)`)."""
    function = namespace.get(name)
    if function is None:
        return Call(None, {"kind": "missing", "message": f"{name} is not defined", "excerpt": ""})
    if not callable(function):
        message = f"{name} is a {type(function).__name__}, not a function"
        return Call(None, {"kind": "missing", "message": message, "excerpt": ""})
    return run_timed(function, args, timeout, shown or f"{name}(...)", name)


def defined_from_source(source: str) -> dict[str, Any]:
    """Define the reference functions (source from the solution notebook) in a namespace of their own."""
    namespace: dict[str, Any] = {"__name__": "reference_solution"}
    exec(compile(source, "<reference solution>", "exec"), namespace)
    return namespace


@contextlib.contextmanager
def swapped(namespace: dict[str, Any], name: str, replacement: Any) -> Iterator[None]:
    """Let the student's functions see `replacement` as `name` (no double penalty), then restore."""
    missing = object()
    original = namespace.get(name, missing)
    namespace[name] = replacement
    try:
        yield
    finally:
        if original is missing:
            namespace.pop(name, None)
        else:
            namespace[name] = original


LENT = "lent"  # the inputs' key of the reference's callees: function name -> its source


@contextlib.contextmanager
def lent_callee(namespace: dict[str, Any], inputs: dict[str, Any], name: str) -> Iterator[None]:
    """While the block runs, `name` is the reference's, when the grader lent it (its source under
    `inputs["lent"]`); without one (the self-check) the student's own `name` stays."""
    source = inputs.get(LENT, {}).get(name)
    if source is None:
        yield
        return
    with swapped(namespace, name, defined_from_source(source)[name]):
        yield


def seed_everything(seed: int, *seeders: Callable[[int], Any]) -> None:
    """Seed the RNGs a student's function may draw from: random's, numpy's global one, and each of
    `seeders`, the global RNGs of a lab's own libraries (Lab 3's probes pass torch.manual_seed)."""
    import random

    import numpy as np

    random.seed(seed)
    np.random.seed(seed)
    for seeder in seeders:
        seeder(seed)


Probe = Callable[[dict[str, Any], dict[str, Any]], dict[str, Any]]


def probe_each(
    namespace: dict[str, Any],
    inputs: dict[str, Any],
    probes: dict[str, Probe],
    seeders: tuple[Callable[[int], Any], ...] = (),
) -> dict[str, Any]:
    """Run each graded function's probe from the same seed (seed_everything, with `seeders`); one
    that cannot call its function leaves its error under `errors[name]` and the others' results
    stand."""
    outputs: dict[str, Any] = {"errors": {}}
    for name, run in probes.items():
        seed_everything(int(inputs["seed"]), *seeders)
        results = run(namespace, inputs)
        if "error" in results:
            outputs["errors"][name] = results["error"]
        else:
            outputs.update(results)
    return outputs
