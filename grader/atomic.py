"""Files written atomically: through a temporary file beside the target that replaces it once
complete, so that a reader, or a run stopped midway, sees the old file or the new one, never half of
one. Reports, the gradebook and the zips the kit hands out are all written so. Imports nothing of
the grader."""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

TMP_SUFFIX = ".tmp"  # `<name>.tmp` beside the target (the Gradescope zip leaves such files out)


@contextmanager
def replacing(path: Path) -> Iterator[Path]:
    """A temporary path beside `path` to write to: it replaces `path` when the block ends, and is
    removed when the block fails (or is interrupted), leaving `path` as it was."""
    tmp = path.with_name(path.name + TMP_SUFFIX)
    try:
        yield tmp
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_atomically(path: Path, text: str) -> None:
    """Write `text` (UTF-8) to `path` through a temporary file beside it."""
    with replacing(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
