"""Plain-data files between the grader and the kernel: arrays in .npz, everything else in .json.

No pickle crosses the boundary in either direction: arrays are loaded with `allow_pickle=False`
and the rest is JSON.

What a probe and its judge exchange is a typed record, a dataclass a lab defines once per question
(for Lab 3, `grader/labs/lab3/probes/records.py`): the probe fills one and sends `as_data(record)`,
the judge reads `as_record(Record, data)`. Its fields are the plain data the files hold; a field
that maps names to arrays (a model's weights) is sent as one array per name, `<field>/<name>`.
"""

from __future__ import annotations

import dataclasses
import io
import json
from pathlib import Path
from typing import Any, TypeVar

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


def write(stem: Path, files: tuple[bytes, bytes]) -> None:
    """Write what `encode` made as `stem.npz` and `stem.json`."""
    npz, js = files
    stem.with_suffix(".npz").write_bytes(npz)
    stem.with_suffix(".json").write_bytes(js)


def load(stem: Path) -> dict[str, Any]:
    """Read what `save` wrote; a missing, oversized or malformed file raises ValueError."""
    import numpy as np

    npz, js = stem.with_suffix(".npz"), stem.with_suffix(".json")
    for path in (npz, js):
        if not path.is_file():
            raise ValueError(f"{path.name} was not written")
        if path.stat().st_size > MAX_ARTEFACT_BYTES:
            raise ValueError(f"{path.name} is larger than {MAX_ARTEFACT_BYTES >> 20} MiB")
    try:
        rest = json.loads(js.read_text(encoding="utf-8"))
        # (read whole first, its size checked above: a seek and a read per array less)
        with np.load(io.BytesIO(npz.read_bytes()), allow_pickle=False) as arrays:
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
