"""The course file, `course.toml` (the contract's section 4), and the late policy it states.

```toml
[due]
at = "2026-12-12T23:59:00"      # ISO 8601, in `timezone` unless it carries an offset
timezone = "Europe/London"
grace_minutes = 15
[late]
penalty_per_day = 0.10          # a share of the maximum score
penalty_of = "total"            # "total" (automatic plus written answers, the default) or "automatic"
max_days = 5                    # after this many days late the submission scores 0
extensions = "extensions.csv"   # columns: student, due (ISO 8601, same time zone)
[submissions]                   # optional: where times come from when the input has none
manifest = "manifest.csv"       # columns: file, submitted_at (and name, id, email)
```

Days late are counted from the due date plus the grace period, and a started day counts as a whole
day (one minute past the grace is one day late). The penalty is `penalty_per_day` times the
maximum score for each day; past `max_days` the score is 0. The maximum is the total's (the
automatic maximum plus the written answers' points: `penalty_of = "total"`, the default) or the
automatic part's alone (`penalty_of = "automatic"`, which leaves the written answers' scores
untouched). Either way the penalty never takes the score below 0. Relative paths in the file are
relative to the file's folder."""

from __future__ import annotations

import csv
import io
import math
import sys
from dataclasses import dataclass, field
from datetime import datetime, timedelta
from pathlib import Path
from typing import Any
from zoneinfo import ZoneInfo, ZoneInfoNotFoundError

from grader.model.results import LateInfo, Submitter

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover (Python 3.10: the same parser, as a package)
    import tomli as tomllib

DAY = timedelta(days=1)
PENALTY_BASES = ("total", "automatic")  # what `penalty_of` may say; the first is the default


class CourseError(ValueError):
    """A course file, extension list, manifest or export that cannot be used, said plainly."""


@dataclass(frozen=True)
class ManifestRow:
    """One line of the TA's manifest: a submission (its path in the class) and its time."""

    file: str
    submitted_at: datetime | None
    submitter: Submitter | None = None


@dataclass(frozen=True)
class CoursePolicy:
    due: datetime  # aware, in `timezone`
    timezone: str
    grace: timedelta
    penalty_per_day: float
    max_days: int
    extensions: dict[str, datetime] = field(default_factory=dict)  # student (id/email/name) -> due
    manifest: dict[str, ManifestRow] = field(default_factory=dict)  # file -> row
    source: str = "course.toml"
    penalty_of: str = PENALTY_BASES[0]  # "total" (automatic plus written) or "automatic"

    @property
    def zone(self) -> ZoneInfo:
        return ZoneInfo(self.timezone)

    def due_for(self, submitters: tuple[Submitter, ...]) -> tuple[datetime, str]:
        """The due date that applies to a submission, and whose extension it is ("" if none): a
        group gets the latest of its members' extensions."""
        best, whose = self.due, ""
        for person in submitters:
            for key in (person.id.casefold(), person.email.casefold(), person.name.casefold()):
                extended = self.extensions.get(key) if key else None
                if extended is not None and extended > best:
                    best, whose = extended, person.name or person.id or person.email
        return best, whose


def _table(data: dict[str, Any], key: str, where: str) -> dict[str, Any]:
    value = data.get(key)
    if not isinstance(value, dict):
        raise CourseError(f"{where}: missing the [{key}] table")
    return value


def _number(table: dict[str, Any], key: str, where: str, low: float, high: float | None) -> float:
    value = table.get(key)
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise CourseError(f"{where}: {key} must be a number, not {value!r}")
    if value < low or (high is not None and value > high):
        bound = f"from {low:g} to {high:g}" if high is not None else f"at least {low:g}"
        raise CourseError(f"{where}: {key} must be {bound}, not {value!r}")
    return float(value)


def parse_time(text: str, zone: ZoneInfo, where: str) -> datetime:
    """An ISO 8601 time; one without an offset is read in `zone`."""
    try:
        moment = datetime.fromisoformat(text.strip())
    except ValueError:
        raise CourseError(
            f"{where}: {text!r} is not an ISO 8601 time (like 2026-12-12T23:59:00)"
        ) from None
    return moment.replace(tzinfo=zone) if moment.tzinfo is None else moment


def _csv_rows(path: Path, required: tuple[str, ...], what: str) -> list[tuple[int, dict[str, str]]]:
    try:
        text = path.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise CourseError(f"{what} {path} does not exist") from None
    except (OSError, UnicodeDecodeError) as error:
        raise CourseError(f"{what} {path} cannot be read: {error}") from None
    reader = csv.DictReader(io.StringIO(text))
    header = [h.strip() for h in reader.fieldnames or []]
    missing = [c for c in required if c not in header]
    if missing:
        raise CourseError(
            f"{path}: the header must name {', '.join(required)}; missing {', '.join(missing)} "
            f"(found {', '.join(header) or 'nothing'})"
        )
    rows = []
    for number, row in enumerate(reader, start=2):
        clean = {(k or "").strip(): (v or "").strip() for k, v in row.items() if k is not None}
        if any(clean.values()):
            rows.append((number, clean))
    return rows


def read_extensions(path: Path, zone: ZoneInfo) -> dict[str, datetime]:
    """`student,due` rows: the student's id, email or name, and their own due date."""
    extensions: dict[str, datetime] = {}
    for number, row in _csv_rows(path, ("student", "due"), "the extensions file"):
        where = f"{path} line {number}"
        if not row["student"]:
            raise CourseError(f"{where}: no student named")
        key = row["student"].casefold()  # an id, an email or a name
        if key in extensions:
            raise CourseError(f"{where}: {row['student']} has a second extension")
        extensions[key] = parse_time(row["due"], zone, f"{where} (due)")
    return extensions


def read_manifest(path: Path, zone: ZoneInfo) -> dict[str, ManifestRow]:
    """`file,submitted_at[,name,id,email]` rows: each submission's time (and student)."""
    manifest: dict[str, ManifestRow] = {}
    for number, row in _csv_rows(path, ("file", "submitted_at"), "the manifest"):
        where = f"{path} line {number}"
        if row["file"] in manifest:
            raise CourseError(f"{where}: {row['file']} is listed twice")
        when = row["submitted_at"]
        at = parse_time(when, zone, f"{where} (submitted_at)") if when else None
        person = Submitter(row.get("name", ""), row.get("id", ""), row.get("email", ""))
        manifest[row["file"]] = ManifestRow(
            row["file"], at, person if any(person.to_dict().values()) else None
        )
    return manifest


def load_course(path: Path) -> CoursePolicy:
    """Read and check `course.toml`; CourseError names the file and the key."""
    where = str(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise CourseError(f"no such course file: {path}") from None
    except (OSError, UnicodeDecodeError) as error:
        raise CourseError(f"{where}: cannot be read: {error}") from None
    except tomllib.TOMLDecodeError as error:
        raise CourseError(f"{where}: not valid TOML: {error}") from None
    known = {"due", "late", "submissions"}
    unknown = sorted(set(data) - known)
    if unknown:
        raise CourseError(
            f"{where}: unknown table(s) {', '.join(unknown)} (known: due, late, submissions)"
        )
    due, late = _table(data, "due", where), _table(data, "late", where)
    for table, name, keys in (
        (due, "due", {"at", "timezone", "grace_minutes"}),
        (late, "late", {"penalty_per_day", "penalty_of", "max_days", "extensions"}),
    ):
        extra = sorted(set(table) - keys)
        if extra:
            raise CourseError(f"{where}: [{name}] has unknown key(s) {', '.join(extra)}")
    zone_name = due.get("timezone")
    if not isinstance(zone_name, str) or not zone_name:
        raise CourseError(f'{where}: [due] timezone must name a time zone, like "Europe/London"')
    try:
        zone = ZoneInfo(zone_name)
    except (ZoneInfoNotFoundError, ValueError):
        raise CourseError(
            f"{where}: [due] timezone {zone_name!r} is not a known time zone (IANA names, like "
            '"Europe/London" or "America/New_York")'
        ) from None
    at = due.get("at")
    if isinstance(at, datetime):  # TOML's own date-time (written without quotes)
        at = at.isoformat()
    if not isinstance(at, str):
        raise CourseError(f'{where}: [due] at must be an ISO 8601 time, like "2026-12-12T23:59:00"')
    moment = parse_time(at, zone, f"{where}: [due] at")
    grace = _number(due, "grace_minutes", where, 0, None) if "grace_minutes" in due else 0.0
    share = _number(late, "penalty_per_day", where, 0, 1)
    penalty_of = late.get("penalty_of", PENALTY_BASES[0])
    if penalty_of not in PENALTY_BASES:
        raise CourseError(
            f'{where}: [late] penalty_of must be "total" (the automatic maximum plus the written '
            'answers\' points, the default) or "automatic" (the automatic maximum alone), '
            f"not {penalty_of!r}"
        )
    max_days = late.get("max_days")
    if isinstance(max_days, bool) or not isinstance(max_days, int) or max_days < 0:
        raise CourseError(
            f"{where}: [late] max_days must be a whole number of days >= 0, not {max_days!r}"
        )
    base = path.parent
    extensions: dict[str, datetime] = {}
    if "extensions" in late:
        if not isinstance(late["extensions"], str):
            raise CourseError(f"{where}: [late] extensions must name a CSV file")
        extensions = read_extensions(base / late["extensions"], zone)
    manifest: dict[str, ManifestRow] = {}
    submissions = data.get("submissions", {})
    if not isinstance(submissions, dict) or set(submissions) - {"manifest"}:
        raise CourseError(f"{where}: [submissions] takes one key, manifest (a CSV file)")
    if "manifest" in submissions:
        if not isinstance(submissions["manifest"], str):
            raise CourseError(f"{where}: [submissions] manifest must name a CSV file")
        manifest = read_manifest(base / submissions["manifest"], zone)
    return CoursePolicy(
        moment.astimezone(zone),
        zone_name,
        timedelta(minutes=grace),
        share,
        max_days,
        extensions,
        manifest,
        where,
        penalty_of,
    )


def _when(moment: datetime, zone: ZoneInfo) -> str:
    return moment.astimezone(zone).strftime("%Y-%m-%d %H:%M") + f" {zone.key}"


def _span(delta: timedelta) -> str:
    minutes = math.ceil(delta.total_seconds() / 60)
    days, rest = divmod(minutes, 24 * 60)
    hours, minutes = divmod(rest, 60)
    parts = (
        [f"{days} d"] * bool(days)
        + [f"{hours} h"] * bool(hours)
        + [f"{minutes} min"] * bool(minutes)
    )
    return " ".join(parts) or "0 min"


def penalty_base(policy: CoursePolicy, max_score: float, written_max: float) -> tuple[float, str]:
    """The maximum the penalty is a share of, and how the feedback names it."""
    if policy.penalty_of == "automatic" or not written_max:
        name = "automatic maximum" if written_max else "maximum"
        note = " (the written answers' scores are not penalised)" if written_max else ""
        return max_score, f"of the {name} {max_score:g}{note}"
    total = max_score + written_max
    return total, (
        f"of the total {total:g} (the automatic {max_score:g} and the written answers' "
        f"{written_max:g})"
    )


def late_verdict(
    policy: CoursePolicy,
    submitted_at: datetime | None,
    score: float,
    max_score: float,
    submitters: tuple[Submitter, ...] = (),
    time_note: str = "",
    written_max: float = 0.0,
) -> LateInfo:
    """The late policy applied to one submission's score: days late (a started day counts),
    the penalty and the score after it, and why. No known time: no penalty, said so.

    `score`/`max_score` are the automatic part; `written_max` the written answers' points, which
    the penalty's base includes under `penalty_of = "total"`. There the penalty comes off the
    automatic score plus the written scores (the gradebook's `final`), so it is not capped at the
    automatic score, and `final_score` is the automatic score less it (never below 0)."""
    due, whose = policy.due_for(submitters)
    zone = policy.zone
    due_text = _when(due, zone) + (f" (extended for {whose})" if whose else "")
    grace = f" and its {_span(policy.grace)} of grace" if policy.grace else ""
    if submitted_at is None:
        return LateInfo(
            None,
            0.0,
            score,
            f"no submission time is known, so the late policy was not applied (due {due_text}): "
            "the export has no time for it and the manifest lists none; the TA must check it",
            due.isoformat(),
        )
    deadline = due + policy.grace
    note = f" ({time_note})" if time_note else ""
    if submitted_at <= deadline:
        return LateInfo(
            0,
            0.0,
            score,
            f"submitted {_when(submitted_at, zone)}{note}, by the due date {due_text}{grace}",
            due.isoformat(),
        )
    days = math.ceil((submitted_at - deadline) / DAY)
    past = f"submitted {_when(submitted_at, zone)}{note}, {_span(submitted_at - deadline)} after the due date {due_text}{grace}"
    counted = f"{days} day{'s' * (days != 1)} late (a started day counts as a whole day)"
    if days > policy.max_days:
        return LateInfo(
            days,
            score,
            0.0,
            f"{past}: {counted}, more than the {policy.max_days} days after which a submission scores 0",
            due.isoformat(),
            zeroed=True,
        )
    base, base_text = penalty_base(policy, max_score, written_max)
    raw = round(policy.penalty_per_day * base * days, 6)
    on_total = base != max_score  # the written answers are in the base
    penalty = raw if on_total else min(raw, score)
    capped = " (capped at the score)" if penalty < raw else ""
    taken = " off the automatic score plus the written answers' scores" if on_total else ""
    return LateInfo(
        days,
        penalty,
        round(max(0.0, score - penalty), 6),
        f"{past}: {counted}, {policy.penalty_per_day:.0%} a day {base_text}: "
        f"-{penalty:g} points{taken}{capped}",
        due.isoformat(),
    )
