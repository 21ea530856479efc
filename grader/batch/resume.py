"""Resume: the small `.meta.json` beside each report records the grader version, the mode and the
notebook's sha256, so that a later batch skips what it would only grade again. The meta is written
last, so a run cut short never looks finished; a report the batch wrote itself (the grader gave
none) is marked so, and tried again.

A forced regrade (`--force`) grades everything again, so the metas cannot say what it has done:
`regrade.jsonl` in the output folder does. Its first line is the regrade's start, with a digest of
the grader's code (and the lab's) and the mode; each line after it a submission the regrade has
graded. A `--force` that finds it unfinished, for the same code and mode, carries on: it grades
only what that regrade had not reached. A regrade that finishes removes it, so the next `--force`
starts over; so does one for other code (a check changed since)."""

from __future__ import annotations

import contextlib
import hashlib
import importlib.util
import json
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from grader import __version__
from grader.atomic import write_atomically
from grader.batch.discovery import Submission
from grader.model.lab import Lab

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


# ---- a forced regrade's progress -----------------------------------------------------------

REGRADE = "regrade.jsonl"


def code_digest(lab: Lab) -> str:
    """A digest of the code a grading runs: the grader's modules, the lab's and its solution
    notebook (a check changed without a new version changes it)."""
    roots = [Path(__file__).resolve().parents[1]]
    spec = importlib.util.find_spec(lab.package) if lab.package else None
    if spec is not None and spec.submodule_search_locations:
        roots += [Path(p) for p in spec.submodule_search_locations]
    files = sorted({p for root in roots for p in root.rglob("*.py")} | {lab.solution_path})
    digest = hashlib.sha256()
    for path in files:
        with contextlib.suppress(OSError):
            digest.update(path.name.encode() + b"\0" + path.read_bytes() + b"\0")
    return digest.hexdigest()[:16]


@dataclass
class Regrade:
    """A forced regrade under way in an output folder: when it started, what it had graded
    before this run (`done`), and whether this run carries it on."""

    path: Path
    started: str
    done: frozenset[str] = field(default_factory=frozenset)
    resumed: bool = False
    abandoned: str = ""  # an unfinished regrade for other code or mode: when it started

    def record(self, relative: str) -> None:
        """One more submission regraded (a line appended: a cut-off last line is ignored)."""
        with contextlib.suppress(OSError), self.path.open("a", encoding="utf-8") as sink:
            sink.write(json.dumps({"file": relative}) + "\n")  # (lost: it is graded again)

    def finish(self) -> None:
        """The regrade is complete: the next `--force` starts over."""
        self.path.unlink(missing_ok=True)


def _read_regrade(path: Path) -> tuple[dict[str, Any], set[str]] | None:
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError):
        return None
    records = []
    for line in lines:
        try:
            records.append(json.loads(line))
        except ValueError:
            continue  # a line cut off by the interruption
    if not records or not isinstance(records[0], dict) or "code" not in records[0]:
        return None
    done = {
        r["file"] for r in records[1:] if isinstance(r, dict) and isinstance(r.get("file"), str)
    }
    return records[0], done


def start_regrade(out: Path, code: str, full: bool) -> Regrade:
    """The forced regrade this batch runs: the unfinished one in `out`, carried on, when it was
    for the same code and mode; else a new one (recorded at once)."""
    path = out / REGRADE
    found = _read_regrade(path)
    if found is not None:
        head, done = found
        if head.get("code") == code and head.get("full") == full:
            return Regrade(path, str(head.get("started", "")), frozenset(done), resumed=True)
    started = datetime.now(timezone.utc).replace(microsecond=0).isoformat()
    head = {"started": started, "code": code, "full": full}
    write_atomically(path, json.dumps(head) + "\n")
    abandoned = str(found[0].get("started") or "an unknown time") if found is not None else ""
    return Regrade(path, started, abandoned=abandoned)


def unfinished_regrade(out: Path) -> str:
    """When the forced regrade left unfinished in `out` started ("" when there is none)."""
    found = _read_regrade(out / REGRADE)
    return str(found[0].get("started") or "at an unknown time") if found is not None else ""
