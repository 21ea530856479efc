"""Plain-data files between the grader and the kernel: arrays in .npz, everything else in .json.

No pickle crosses the boundary in either direction: arrays are loaded with `allow_pickle=False`
and the rest is JSON.

What a probe and its judge exchange is a typed record, a dataclass a lab defines once per question
(for Lab 3, `grader/labs/lab3/probes/records.py`): the probe fills one and sends `as_data(record)`,
the judge reads `as_record(Record, data)`. Its fields are the plain data the files hold; a field
that maps names to arrays (a model's weights) is sent as one array per name, `<field>/<name>`.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import json
import os
import stat
from pathlib import Path
from typing import IO, Any, TypeVar

# numpy is imported by the functions that use it: the grader imports this module before its
# kernel starts, and numpy (0.15 s) is then imported meanwhile, by the grading's other thread.

R = TypeVar("R")

MAX_ARTEFACT_BYTES = 64 * 2**20  # a probe that writes more than this is treated as broken


def save(stem: Path, data: dict[str, Any]) -> None:
    """Write `data` as `stem.npz` (its numpy arrays) and `stem.json` (the rest)."""
    write(stem, encode(data))


def encode(data: dict[str, Any]) -> tuple[bytes, bytes]:
    """What `save` writes of `data`: the .npz's bytes and the .json's."""
    import numpy as np

    arrays = {k: v for k, v in data.items() if isinstance(v, np.ndarray)}
    rest = {k: v for k, v in data.items() if not isinstance(v, np.ndarray)}
    npz = io.BytesIO()
    np.savez(npz, **arrays)
    return npz.getvalue(), json.dumps(rest, allow_nan=True).encode("utf-8")


# Both sides of the boundary write and read files in a folder the other side can also write in:
# a name there may be left as a symbolic link (to a file of the grader's machine: the grader reaches
# the sandbox's folders through /proc/PID/root, and a link's absolute target is then the grader's
# own path) or as a pipe no one writes. Files are therefore made anew and opened without following
# a link or waiting on a pipe.


def _flags(*names: str) -> int:
    """The `os.open` flags of these names this system has: a student's self-check runs this module
    on Windows too, which has neither links to refuse nor O_NOFOLLOW, and needs O_BINARY."""
    flags = 0
    for name in names:
        flags |= getattr(os, name, 0)
    return flags


def write_file(path: Path, data: bytes) -> None:
    """Write `data` as a new file at `path`: whatever is at that name is removed first, and the file
    is created anew (O_EXCL follows no link; one made meanwhile fails the write with an OSError):
    through a link a submission left there, the grader would write over any file of its machine,
    as root."""
    with contextlib.suppress(FileNotFoundError):
        os.unlink(path)
    fd = os.open(
        path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | _flags("O_CLOEXEC", "O_BINARY"), 0o644
    )
    with os.fdopen(fd, "wb") as file:
        file.write(data)


def open_regular(path: Path) -> IO[bytes]:
    """`path` opened for reading if it is a regular file, never through a link at its name nor
    waiting on a pipe (ValueError if it is either, or anything else; FileNotFoundError if it is
    absent)."""
    try:
        fd = os.open(
            path, os.O_RDONLY | _flags("O_NOFOLLOW", "O_NONBLOCK", "O_CLOEXEC", "O_BINARY")
        )
    except FileNotFoundError:
        raise
    except OSError as error:  # ELOOP: a symbolic link; ENXIO: a socket
        raise ValueError(f"{path.name} is not a file ({os.strerror(error.errno or 0)})") from None
    file = os.fdopen(fd, "rb")
    if not stat.S_ISREG(os.fstat(fd).st_mode):
        file.close()
        raise ValueError(f"{path.name} is not a file")
    return file


def read_file(path: Path, limit: int | None = None) -> bytes:
    """The bytes of the regular file at `path` (`open_regular`); ValueError when it is missing, is
    no such file or holds more than `limit` bytes (MAX_ARTEFACT_BYTES)."""
    limit = MAX_ARTEFACT_BYTES if limit is None else limit
    try:
        file = open_regular(path)
    except FileNotFoundError:
        raise ValueError(f"{path.name} was not written") from None
    with file:
        size = os.fstat(file.fileno()).st_size
        # (no more than it holds is asked for: a read of `limit` bytes takes as much memory first,
        # which a kernel near its memory limit does not have)
        data = file.read(min(size, limit) + 1)
    if len(data) > limit:
        raise ValueError(f"{path.name} is larger than {limit >> 20} MiB")
    return data


def write(stem: Path, files: tuple[bytes, bytes]) -> None:
    """Write what `encode` made as `stem.npz` and `stem.json` (`write_file`)."""
    npz, js = files
    write_file(stem.with_suffix(".npz"), npz)
    write_file(stem.with_suffix(".json"), js)


def load(stem: Path) -> dict[str, Any]:
    """Read what `save` wrote; a missing, oversized or malformed file, or one that is no file (a
    link, a pipe), raises ValueError."""
    import numpy as np

    npz = read_file(stem.with_suffix(".npz"))
    js = read_file(stem.with_suffix(".json"))
    try:
        rest = json.loads(js.decode("utf-8"))
        with np.load(io.BytesIO(npz), allow_pickle=False) as arrays:
            data = {k: arrays[k] for k in arrays.files}
    except Exception as error:  # a corrupt file, whatever its kind, is a broken artefact
        raise ValueError(f"unreadable artefact {stem.name}: {error}") from None
    if not isinstance(rest, dict):
        raise ValueError(f"{js.name} does not hold an object")
    data.update(rest)
    return data


def _named_arrays(value: Any) -> bool:
    import numpy as np

    return (
        isinstance(value, dict)
        and bool(value)
        and all(isinstance(v, np.ndarray) for v in value.values())
    )


def as_data(record: Any) -> dict[str, Any]:
    """A record's fields as plain data (those left None are not sent; named arrays flattened)."""
    data: dict[str, Any] = {}
    for field in dataclasses.fields(record):
        value = getattr(record, field.name)
        if _named_arrays(value):
            data.update({f"{field.name}/{name}": array for name, array in value.items()})
        elif value is not None:
            data[field.name] = value
    return data


def as_record(kind: type[R], data: dict[str, Any]) -> R:
    """The record of type `kind` that `data` holds (named arrays gathered back). Keys it does not
    declare are ignored; a field it requires that is missing raises ValueError (the artefact is
    broken)."""
    values: dict[str, Any] = {}
    for field in dataclasses.fields(kind):  # type: ignore[arg-type]
        if field.name in data:
            values[field.name] = data[field.name]
            continue
        prefix = field.name + "/"
        named = {k[len(prefix) :]: v for k, v in data.items() if k.startswith(prefix)}
        if named:
            values[field.name] = named
    try:
        return kind(**values)
    except TypeError as error:
        raise ValueError(f"not a {kind.__name__}: {error}") from None


def probe_files(stem: Path) -> tuple[Path, Path]:
    """Where a probe's inputs and outputs live: `<stem>-in.*` and `<stem>-out.*`."""
    return stem.with_name(stem.name + "-in"), stem.with_name(stem.name + "-out")
