"""A class split across machines: `batch --shard K/N` grades the K-th of N parts, and `merge` joins
the parts into what one `batch` writes.

A submission's part depends on its own path relative to the class folder only (a stable hash), so
a late submission moves no other, and every machine that sees the same class agrees on the split.
Each part is a batch of its own in `OUT/shard-K-of-N/` (reports, meta, a partial gradebook, resumed
as `batch` resumes), with `shard.json`: the submissions it owns, and whether it has finished.

Schedulers hand a task its index: Slurm's array (`SLURM_ARRAY_TASK_ID`, from
`SLURM_ARRAY_TASK_MIN`, of `SLURM_ARRAY_TASK_COUNT`) and Kubernetes' Indexed Jobs
(`JOB_COMPLETION_INDEX`, the count from `--shard /N`). `shard_of` reads them, here only.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from grader.atomic import write_atomically
from grader.batch.discovery import Submission
from grader.batch.resume import META, read_json
from grader.batch.similarity import CODE
from grader.model.results import load_report

SHARD_FILE = "shard.json"
FOLDER = re.compile(r"^shard-(\d+)-of-(\d+)$")
# The files of one submission in an output folder, its meta last (as a batch installs them).
OUTPUTS = (".json", ".md", ".html", ".log", CODE, META)
SLURM_ID, SLURM_COUNT, SLURM_MIN = (
    "SLURM_ARRAY_TASK_ID",
    "SLURM_ARRAY_TASK_COUNT",
    "SLURM_ARRAY_TASK_MIN",
)
K8S_INDEX = "JOB_COMPLETION_INDEX"


class ShardError(ValueError):
    """A shard asked for that cannot be, or shards that do not fit together: the message says
    which, and what to do."""


@dataclass(frozen=True)
class Shard:
    index: int  # K, from 0
    count: int  # N

    @property
    def name(self) -> str:
        return f"shard-{self.index}-of-{self.count}"

    def folder(self, out: Path) -> Path:
        return out / self.name

    def owns(self, submission: Submission) -> bool:
        return part_of(submission.relative, self.count) == self.index

    def __str__(self) -> str:
        return f"{self.index}/{self.count}"


def part_of(relative: str, count: int) -> int:
    """The part (0..count-1) a submission's path falls in: a stable hash of the path alone."""
    digest = hashlib.sha256(relative.encode("utf-8")).digest()
    return int.from_bytes(digest[:8], "big") % count


def parse_shard(text: str) -> tuple[int | None, int]:
    """`K/N` (K may be left out, `/N`: it comes from the scheduler); ShardError unless
    0 <= K < N."""
    match = re.fullmatch(r"\s*(\d*)\s*/\s*(\d+)\s*", text)
    if not match:
        raise ShardError(f"--shard {text}: expected K/N, the K-th (from 0) of N parts, or /N")
    index = int(match[1]) if match[1] else None
    count = int(match[2])
    if count < 1:
        raise ShardError(f"--shard {text}: N must be at least 1")
    if index is not None and not 0 <= index < count:
        raise ShardError(f"--shard {text}: K counts from 0, so it must be below N ({count})")
    return index, count


def _from_scheduler(environ: Mapping[str, str]) -> tuple[int, int | None, str] | None:
    """(K, N or None, where it came from) as a scheduler gave it, or None."""
    if SLURM_ID in environ:
        try:
            task, first = int(environ[SLURM_ID]), int(environ.get(SLURM_MIN, "0"))
            count = int(environ[SLURM_COUNT]) if SLURM_COUNT in environ else None
        except ValueError:
            raise ShardError(f"{SLURM_ID}/{SLURM_COUNT}/{SLURM_MIN} are not numbers") from None
        said = f"{SLURM_ID}={task}" + (f" (from {SLURM_MIN}={first})" if first else "")
        said += f", {SLURM_COUNT}={count}" if count is not None else ""
        return task - first, count, said
    if K8S_INDEX in environ:
        try:
            return int(environ[K8S_INDEX]), None, f"{K8S_INDEX}={environ[K8S_INDEX]}"
        except ValueError:
            raise ShardError(f"{K8S_INDEX}={environ[K8S_INDEX]!r} is not a number") from None
    return None


def shard_of(given: str | None, environ: Mapping[str, str]) -> Shard | None:
    """The shard this batch grades: `--shard` as given, its missing K (or all of it) from the
    scheduler's variables; None for a whole class. A flag and a scheduler that disagree is a
    ShardError that names both."""
    scheduled = _from_scheduler(environ)
    if given is None:
        if scheduled is None or (scheduled[1] is None and K8S_INDEX not in environ):
            return None  # not an array task: the whole class
        index, count, said = scheduled
        if count is None:
            raise ShardError(
                f"{said} gives this task's part but not how many there are: "
                "pass --shard /N, N the Job's completions"
            )
        return _checked(index, count, said)
    index, count = parse_shard(given)
    if scheduled is not None:
        task, scheduled_count, said = scheduled
        if index is not None and index != task or scheduled_count not in (None, count):
            raise ShardError(f"--shard {given} disagrees with the scheduler's {said}")
        index = task
    if index is None:
        raise ShardError(
            f"--shard {given}: no K, and no scheduler gives one ({SLURM_ID}, {K8S_INDEX})"
        )
    return _checked(index, count, f"--shard {given}")


def _checked(index: int, count: int, said: str) -> Shard:
    if count < 1 or not 0 <= index < count:
        raise ShardError(f"{said}: part {index} of {count} does not exist (K counts from 0)")
    return Shard(index, count)


# ---- what a shard records --------------------------------------------------------------------


def write_record(
    shard: Shard, out: Path, owned: Iterable[Submission], finished: bool, anonymous: bool = False
) -> None:
    """`shard.json` in the shard's folder: the submissions it owns (path, output stem) and whether
    its batch has finished (written false first, true once its gradebook is written)."""
    record = {
        "shard": shard.index,
        "shards": shard.count,
        "finished": finished,
        "anonymous": anonymous,
        "owned": [{"file": s.relative, "stem": s.stem} for s in owned],
    }
    write_atomically(shard.folder(out) / SHARD_FILE, json.dumps(record, indent=1) + "\n")


@dataclass(frozen=True)
class ShardState:
    shard: Shard
    folder: Path
    finished: bool
    owned: tuple[tuple[str, str], ...]  # (file, stem)
    anonymous: bool = False  # its batch's answer pages showed keys only

    def graded(self) -> int:
        """How many of the submissions it owns have their meta (a report installed)."""
        return sum((self.folder / f"{stem}{META}").is_file() for _, stem in self.owned)


def shard_states(out: Path) -> list[ShardState]:
    """The shards found in a batch's output folder, by index; ShardError when their counts
    differ or a record cannot be read."""
    states = []
    for folder in sorted(p for p in out.iterdir() if p.is_dir() and FOLDER.match(p.name)):
        index, count = map(int, FOLDER.match(folder.name).groups())  # type: ignore[union-attr]
        record = read_json(folder / SHARD_FILE)
        if not isinstance(record, dict) or not isinstance(record.get("owned"), list):
            raise ShardError(f"{folder.name}: no readable {SHARD_FILE} (has its batch started?)")
        owned = tuple((str(o["file"]), str(o["stem"])) for o in record["owned"])
        finished, anonymous = bool(record.get("finished")), bool(record.get("anonymous"))
        states.append(ShardState(Shard(index, count), folder, finished, owned, anonymous))
    counts = sorted({s.shard.count for s in states})
    if len(counts) > 1:
        raise ShardError(f"{out} holds shards of {' and '.join(map(str, counts))} parts: keep one")
    return sorted(states, key=lambda s: s.shard.index)


def progress(out: Path) -> list[str]:
    """A line per shard: graded so far out of owned, and whether it has finished."""
    lines = []
    for state in shard_states(out):
        done = "finished" if state.finished else "running or stopped"
        lines.append(f"{state.shard.name}: {state.graded()} of {len(state.owned)} graded, {done}")
    return lines


def _results(path: Path) -> Any:
    """What two gradings of one submission must agree on: the scores, test by test (None for a
    report that cannot be read back)."""
    report = load_report(path)
    if report is None:
        return None
    return [(q.id, [(t.name, t.score, t.status) for t in q.tests]) for q in report.questions]


def merge_shards(out: Path) -> list[str]:
    """Copy every shard's outputs into `out`, where one batch would have written them; ShardError
    (and nothing copied) when a shard is missing or unfinished, or one submission was graded by two
    shards with different results. Returns the submissions' paths."""
    states = shard_states(out)
    if not states:
        raise ShardError(f"no shard-K-of-N folders in {out}: run `batch --shard K/N` first")
    count = states[0].shard.count
    problems = []
    found = {s.shard.index for s in states}
    problems += [f"shard-{k}-of-{count} is missing" for k in range(count) if k not in found]
    for state in states:
        if not state.finished:
            progress_text = f"{state.graded()} of {len(state.owned)} graded"
            problems.append(f"{state.shard.name} has not finished ({progress_text})")
    sources: dict[str, tuple[ShardState, str]] = {}
    for state in states:
        for file, stem in state.owned:
            if file in sources:
                other, other_stem = sources[file]
                mine = _results(state.folder / f"{stem}.json")
                theirs = _results(other.folder / f"{other_stem}.json")
                if mine != theirs:
                    problems.append(
                        f"{file} was graded by {other.shard.name} and {state.shard.name} "
                        "with different results"
                    )
                continue
            sources[file] = (state, stem)
    if problems:
        raise ShardError("; ".join(problems))
    for _file, (state, stem) in sorted(sources.items()):
        for suffix in OUTPUTS:
            _place(state.folder / f"{stem}{suffix}", out / f"{stem}{suffix}")
    return sorted(sources)


def _place(source: Path, target: Path) -> None:
    """`source` at `target`, in one step: a hard link where both are on one file system (every
    output is rewritten by replacing it, never in place, so the two never change together), else
    a copy. A missing source (a submission without a log) is skipped."""
    staged = target.with_name(f"{target.name}.merging")
    try:
        os.link(source, staged)
    except FileNotFoundError:
        return
    except OSError:
        try:
            shutil.copy2(source, staged)
        except FileNotFoundError:
            return
    os.replace(staged, target)
