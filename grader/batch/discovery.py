"""Finding the submissions and naming their outputs: every `*.ipynb` under a folder (or matched by
a glob), each with a safe, unique stem for its files in the output folder."""

from __future__ import annotations

import glob
import hashlib
import os
import re
import unicodedata
from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class Submission:
    path: Path  # the notebook, absolute
    relative: str  # its path relative to the input folder, posix style: the gradebook's "file"
    stem: str  # the name of its outputs in the output folder, safe and unique

    def output(self, out: Path, suffix: str) -> Path:
        return out / f"{self.stem}{suffix}"


def page_of(report: Path) -> Path:
    """The feedback page beside a report: `<stem>.json` -> `<stem>.html`."""
    return report.with_suffix(".html")


def output_stem(relative: str) -> str:
    """A file-name-safe stem for a relative path; a digest of the path keeps stems unique even
    where sanitising makes two names alike (`a/x` vs `a_x`, case-insensitive file systems)."""
    text = unicodedata.normalize("NFC", relative)
    text = text[: -len(".ipynb")] if text.lower().endswith(".ipynb") else text
    readable = re.sub(r"[^\w.-]+", "_", text.replace("/", "__")).strip("._")[:80] or "notebook"
    digest = hashlib.sha256(relative.encode("utf-8")).hexdigest()[:10]
    return f"{readable}-{digest}"


def _is_checkpoint(path: Path) -> bool:
    return ".ipynb_checkpoints" in path.parts


def discover(target: str) -> list[Submission]:
    """Every `*.ipynb` under a folder (recursively), or every file a glob matches; sorted."""
    folder = Path(target)
    if folder.is_dir():
        base = folder.resolve()
        paths = [p for p in base.rglob("*.ipynb") if p.is_file()]
    else:
        paths = [Path(p).resolve() for p in glob.glob(target, recursive=True)]
        paths = [p for p in paths if p.is_file()]
        base = Path(os.path.commonpath([p.parent for p in paths])) if paths else Path.cwd()
    paths = sorted(p for p in paths if not _is_checkpoint(p.relative_to(base)))
    subs = [Submission(p, p.relative_to(base).as_posix(), "") for p in paths]
    subs = [Submission(s.path, s.relative, output_stem(s.relative)) for s in subs]
    stems = [s.stem for s in subs]
    assert len(set(stems)) == len(stems), "two submissions map to one output name"
    return sorted(subs, key=lambda s: s.relative)
