"""Plain-data files between the grader and the kernel: arrays in .npz, everything else in .json.

No pickle crosses the boundary in either direction: arrays are loaded with `allow_pickle=False`
and the rest is JSON.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

MAX_ARTEFACT_BYTES = 64 * 2**20  # a probe that writes more than this is treated as broken


def save(stem: Path, data: dict[str, Any]) -> None:
    """Write `data` as `stem.npz` (its numpy arrays) and `stem.json` (the rest)."""
    arrays = {k: v for k, v in data.items() if isinstance(v, np.ndarray)}
    rest = {k: v for k, v in data.items() if not isinstance(v, np.ndarray)}
    np.savez(stem.with_suffix(".npz"), **arrays)
    stem.with_suffix(".json").write_text(json.dumps(rest, allow_nan=True), encoding="utf-8")


def load(stem: Path) -> dict[str, Any]:
    """Read what `save` wrote; a missing, oversized or malformed file raises ValueError."""
    npz, js = stem.with_suffix(".npz"), stem.with_suffix(".json")
    for path in (npz, js):
        if not path.is_file():
            raise ValueError(f"{path.name} was not written")
        if path.stat().st_size > MAX_ARTEFACT_BYTES:
            raise ValueError(f"{path.name} is larger than {MAX_ARTEFACT_BYTES >> 20} MiB")
    try:
        rest = json.loads(js.read_text(encoding="utf-8"))
        with np.load(npz, allow_pickle=False) as arrays:
            data = {k: arrays[k] for k in arrays.files}
    except Exception as error:  # a corrupt file, whatever its kind, is a broken artefact
        raise ValueError(f"unreadable artefact {stem.name}: {error}") from None
    if not isinstance(rest, dict):
        raise ValueError(f"{js.name} does not hold an object")
    data.update(rest)
    return data


def probe_files(stem: Path) -> tuple[Path, Path]:
    """Where a probe's inputs and outputs live: `<stem>-in.*` and `<stem>-out.*`."""
    return stem.with_name(stem.name + "-in"), stem.with_name(stem.name + "-out")
