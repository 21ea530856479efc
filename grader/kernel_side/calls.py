"""Calling a student's function safely from a probe, and swapping in reference callees."""

from __future__ import annotations

import contextlib
import traceback
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

MAX_EXCERPT_LINES = 4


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


def call(namespace: dict[str, Any], name: str, *args: Any) -> Call:
    """Call the student's `name(*args)`; any failure becomes a value, never an exception."""
    function = namespace.get(name)
    if function is None:
        return Call(None, {"kind": "missing", "message": f"{name} is not defined", "excerpt": ""})
    if not callable(function):
        message = f"{name} is a {type(function).__name__}, not a function"
        return Call(None, {"kind": "missing", "message": message, "excerpt": ""})
    try:
        return Call(function(*args), None)
    except KeyboardInterrupt:
        raise  # the grader's timeout: let it stop the probe
    except BaseException as error:  # noqa: BLE001 - SystemExit from a student's function included
        return Call(None, describe(error))


def load_reference(source: str) -> dict[str, Any]:
    """Define the reference functions (source from the solution notebook) in a namespace of their own."""
    namespace: dict[str, Any] = {"__name__": "lab3_reference"}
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


@contextlib.contextmanager
def lent_callee(namespace: dict[str, Any], name: str, source: str | None) -> Iterator[None]:
    """While the block runs, `name` is the reference's (defined from `source`), when the grader
    sent its source; without one (the self-check) the student's own `name` stays."""
    if source is None:
        yield
        return
    with swapped(namespace, name, load_reference(source)[name]):
        yield
