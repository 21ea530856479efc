"""Resume: the small `.meta.json` beside each report records the grader version, the mode and the
notebook's sha256, so that a later batch skips what it would only grade again. The meta is written
last, so a run cut short never looks finished; a report the batch wrote itself (the grader gave
none) is marked so, and tried again."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

from grader import __version__
from grader.atomic import write_atomically
from grader.batch.discovery import Submission

META = ".meta.json"


def read_json(path: Path) -> Any:
    """A JSON file read back; None when it is missing or not JSON."""
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


def notebook_digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def meta_of(submission: Submission, full: bool) -> dict[str, Any]:
    return {
        "source": submission.relative,
        "sha256": notebook_digest(submission.path),
        "grader_version": __version__,
        "full": full,
    }


def current_meta(submission: Submission, out: Path, full: bool) -> dict[str, Any] | None:
    """The meta beside the report, when it matches this grader, mode and notebook content."""
    meta = read_json(submission.output(out, META))
    report = read_json(submission.output(out, ".json"))
    if not isinstance(meta, dict) or not isinstance(report, dict):
        return None
    same = {k: meta.get(k) for k in ("source", "sha256", "grader_version", "full")}
    return meta if same == meta_of(submission, full) else None


def is_up_to_date(submission: Submission, out: Path, full: bool) -> bool:
    """Graded before by this grader version, in this mode, from this very notebook content.
    A report the batch wrote because the grader gave none does not count: it is tried again."""
    meta = current_meta(submission, out, full)
    return meta is not None and not meta.get("fallback", False)


def write_meta(submission: Submission, out: Path, full: bool, fallback: bool) -> None:
    """The meta beside a report just written: the last of a submission's outputs."""
    record = {**meta_of(submission, full), "fallback": fallback}
    write_atomically(submission.output(out, META), json.dumps(record, indent=2) + "\n")
