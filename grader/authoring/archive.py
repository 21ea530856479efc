"""Zips that the kit hands out (the Gradescope autograder, the student kit): written atomically and
reproducibly, so the same files give the same zip, byte for byte."""

from __future__ import annotations

import zipfile
from collections.abc import Iterable
from pathlib import Path

from grader.atomic import replacing

FIXED_TIME = (1980, 1, 1, 0, 0, 0)  # no timestamps: the same files give the same bytes
# The folder that holds `grader/` (a checkout, or site-packages): where the kits' files come from.
KIT_ROOT = Path(__file__).resolve().parents[2]


def write_zip(out: Path, files: Iterable[tuple[str, bytes, int]]) -> list[str]:
    """Write `files`, (name in the zip, contents, Unix permissions) each, to `out` through a
    temporary file beside it; the names written, in order."""
    out.parent.mkdir(parents=True, exist_ok=True)
    names = []
    with (
        replacing(out) as tmp,
        zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED) as archive,
    ):
        for name, data, mode in files:
            info = zipfile.ZipInfo(name, date_time=FIXED_TIME)
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = (0o100000 | mode) << 16  # a regular file, with these permissions
            archive.writestr(info, data)
            names.append(name)
    return names
