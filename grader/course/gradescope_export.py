"""Gradescope's "Export Submissions" as the batch's input: a folder, or the zip Gradescope hands
out, with one `submission_<id>/` folder per submission and, at its root,
`submission_metadata.yml`, which maps each folder to its submitters and its time:

```yaml
submission_123456:
  :submitters:
  - :name: Zoë Ångström
    :sid: '20261234'
    :email: zoe@example.edu
  :created_at: 2026-12-12 23:58:10.123456000 +00:00
```

The keys are Ruby symbols (a leading colon), read here with PyYAML like any other key; a group's
submission lists several submitters. Sources: Gradescope's help center, "Exporting Submission
Data" (https://guides.gradescope.com/hc/en-us/articles/22066784117901-Grading-Online-Assignments,
"Exporting Submission Data"), its autograder documentation of the same metadata as JSON
(https://gradescope-autograders.readthedocs.io/en/latest/submission_metadata/: `created_at`,
`users` with `name`, `email`, "multiple users ... in the case of group submissions"), and exports
as tools that read them parse them (a `...` document end may sit between submissions).

A zip is extracted into a folder the batch owns (`OUT/gradescope-export/`), refusing any member
that would land outside it (an absolute path, `..`, a link)."""

from __future__ import annotations

import hashlib
import os
import shutil
import stat
import tempfile
import zipfile
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path, PurePosixPath
from typing import Any

import yaml

from grader.course.policy import CourseError
from grader.model.results import Submitter

METADATA = "submission_metadata.yml"
EXTRACTED = "gradescope-export"  # the folder under the batch's output that a zip goes to
DIGEST = ".zip-sha256"  # beside the extracted files: which zip they came from


@dataclass(frozen=True)
class ExportEntry:
    """One submission of the export: its folder, its submitters, and when it was made."""

    folder: str
    submitters: tuple[Submitter, ...]
    created_at: datetime | None


@dataclass(frozen=True)
class GradescopeExport:
    root: Path  # the folder holding submission_metadata.yml
    entries: dict[str, ExportEntry] = field(default_factory=dict)

    def entry_for(self, relative: str) -> ExportEntry | None:
        """The entry of a notebook's submission, from its path in the export."""
        return self.entries.get(PurePosixPath(relative).parts[0])


def _symbol_keys(value: Any) -> Any:
    """Ruby-style `:key` mapping keys as plain `key`, all the way down."""
    if isinstance(value, dict):
        return {
            (k[1:] if isinstance(k, str) and k.startswith(":") else k): _symbol_keys(v)
            for k, v in value.items()
        }
    if isinstance(value, list):
        return [_symbol_keys(v) for v in value]
    return value


def _created_at(value: Any, where: str) -> datetime | None:
    if value is None or value == "":
        return None
    if isinstance(value, str):
        try:
            value = datetime.fromisoformat(value.strip())
        except ValueError:
            raise CourseError(f"{where}: :created_at: {value!r} is not a time") from None
    if not isinstance(value, datetime):
        raise CourseError(f"{where}: :created_at: {value!r} is not a time")
    # PyYAML gives an aware time for an offset (Gradescope writes one); a bare time is UTC.
    return value.replace(tzinfo=timezone.utc) if value.tzinfo is None else value


def parse_metadata(text: str, where: str = METADATA) -> dict[str, ExportEntry]:
    """submission_metadata.yml's text read into its entries; CourseError when it does not fit."""
    try:
        documents = [d for d in yaml.safe_load_all(text) if d is not None]
    except yaml.YAMLError as error:
        raise CourseError(f"{where}: not valid YAML: {error}") from None
    entries: dict[str, ExportEntry] = {}
    for document in documents:
        if not isinstance(document, dict):
            raise CourseError(f"{where}: expected one entry per submission folder, found a list")
        for folder, raw in _symbol_keys(document).items():
            here = f"{where}: {folder}"
            if not isinstance(raw, dict) or not isinstance(raw.get("submitters"), list):
                raise CourseError(f"{here}: no :submitters: list")
            people = []
            for person in raw["submitters"]:
                if not isinstance(person, dict):
                    raise CourseError(f"{here}: a submitter is not a mapping")
                found = Submitter(
                    str(person.get("name") or "").strip(),
                    str(person.get("sid") or "").strip(),
                    str(person.get("email") or "").strip(),
                )
                if not (found.name or found.id or found.email):
                    raise CourseError(f"{here}: a submitter with no :name:, :sid: or :email:")
                people.append(found)
            entries[str(folder)] = ExportEntry(
                str(folder), tuple(people), _created_at(raw.get("created_at"), here)
            )
    return entries


def export_root(folder: Path) -> Path | None:
    """The folder holding submission_metadata.yml: `folder` or its one subfolder that does."""
    if (folder / METADATA).is_file():
        return folder
    found = [p.parent for p in folder.glob(f"*/{METADATA}")]
    return found[0] if len(found) == 1 else None


def read_export(root: Path) -> GradescopeExport:
    path = root / METADATA
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as error:
        raise CourseError(f"{path}: cannot be read: {error}") from None
    return GradescopeExport(root, parse_metadata(text, str(path)))


def _is_link(info: zipfile.ZipInfo) -> bool:
    return stat.S_ISLNK(info.external_attr >> 16)


def unsafe_members(archive: zipfile.ZipFile) -> list[str]:
    """The members that would land outside the folder they are extracted to, or are links."""
    bad = []
    for info in archive.infolist():
        name = info.filename.replace("\\", "/")
        parts = PurePosixPath(name).parts
        if name.startswith("/") or ".." in parts or (parts and ":" in parts[0]) or _is_link(info):
            bad.append(info.filename)
    return bad


def extract_zip(zip_path: Path, out: Path) -> Path:
    """The export zip extracted once into `out/gradescope-export/` (again only when the zip
    changed); CourseError for a zip that is not one or would write outside that folder."""
    try:
        with zip_path.open("rb") as source:
            hasher = hashlib.sha256()
            for chunk in iter(lambda: source.read(1 << 20), b""):
                hasher.update(chunk)
        digest = hasher.hexdigest()
        archive = zipfile.ZipFile(zip_path)
    except (OSError, zipfile.BadZipFile) as error:
        raise CourseError(f"{zip_path}: not a zip file that can be read: {error}") from None
    target = out / EXTRACTED
    with archive:
        bad = unsafe_members(archive)
        if bad:
            raise CourseError(
                f"{zip_path}: refused: {len(bad)} member(s) would be written outside the "
                f"folder it is extracted to or are links: {', '.join(bad[:5])}"
            )
        marker = target / DIGEST
        if marker.is_file() and marker.read_text(encoding="utf-8").strip() == digest:
            return target  # extracted before (a resumed batch, another shard)
        out.mkdir(parents=True, exist_ok=True)
        staging = Path(tempfile.mkdtemp(prefix=".extracting-", dir=out))
        try:
            archive.extractall(staging)
            (staging / DIGEST).write_text(digest + "\n", encoding="utf-8")
            if marker.is_file() and marker.read_text(encoding="utf-8").strip() == digest:
                return target  # another shard extracted the same zip meanwhile: use its copy
            if target.exists():
                shutil.rmtree(target)
            try:
                os.replace(staging, target)
            except OSError:  # another shard put the same zip there first
                if not (target / DIGEST).is_file():
                    raise
        finally:
            shutil.rmtree(staging, ignore_errors=True)
    return target


@dataclass(frozen=True)
class PreparedInput:
    target: str  # what to discover the notebooks in
    export: GradescopeExport | None


def prepare_input(target: str, out: Path) -> PreparedInput:
    """The batch's input as it is to be graded: a Gradescope export (folder or zip) read with
    its metadata, anything else (a folder, a glob) as given."""
    path = Path(target)
    if path.is_file() and path.suffix.lower() == ".zip":
        folder = extract_zip(path, out)
        root = export_root(folder)
        if root is None:
            raise CourseError(f"{path}: no {METADATA} at its root: not a Gradescope export")
        return PreparedInput(str(root), read_export(root))
    if path.is_dir():
        root = export_root(path)
        if root is not None:
            return PreparedInput(str(root), read_export(root))
    return PreparedInput(target, None)
