"""One grading's scratch folder: everything a kernel of the grading may see of the disk.

Under bubblewrap the kernel writes only to tmpfs mounts of its sandbox's own, sized by the disk
limit: its working copy of the submission's folder (copied in once the kernel has started, through
the sandbox's first process), its home and temporary folders, the probes' files and its sockets.
The grader reaches them through that process's root; the kernel sees only a read-only copy of
`grader.kernel_side`, with the lab's probes as its `probes`, and its connection file. Without
bubblewrap all of them are folders of the scratch folder on the grader's disk.
"""

from __future__ import annotations

import contextlib
import shutil
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from grader import kernel_side
from grader.execution.isolation import hand_over, user_ids

if TYPE_CHECKING:
    from grader.execution.config import ExecutionConfig

PROBE_PACKAGE = (
    "grader_kernel_side"  # the name the kernel imports its copy of grader.kernel_side by
)
MAX_SCRATCH_COPY_BYTES = 200 * 2**20  # larger submission folders are copied without their data


@dataclass(frozen=True)
class Scratch:
    """One grading's private folder: everything a kernel of this grading may see of the disk. The
    paths are the kernel's: under bubblewrap only `package` and `connections` are on the grader's
    disk (bound read-only into the sandbox), the others on the sandbox's own tmpfs."""

    root: Path

    @property
    def work(self) -> Path:  # the copy of the submission's folder: the kernel's working directory
        return self.root / "work"

    @property
    def home(self) -> Path:  # the kernel's home, a copy of the warm template (home.py) if any
        return self.root / "home"

    @property
    def package(self) -> Path:  # the kernel-side package, read-only for the kernel
        return self.root / "pkg"

    @property
    def connections(self) -> Path:  # the kernels' connection files, read-only for them
        return self.root / "conn"

    @property
    def probes(self) -> Path:  # the probes' input and output files, and the calls' deadline
        return self.root / "probes"

    @property
    def ipc(self) -> Path:  # the kernel's sockets
        return self.root / "ipc"

    @property
    def private(self) -> tuple[Path, ...]:
        """The folders the kernel writes to (under bubblewrap, made in its sandbox; the probes'
        a tmpfs of its own there, of kernel.PROBES_SIZE)."""
        return (self.work, self.home, self.root / "tmp", self.probes, self.ipc)


def copy_submission(folder: Path, notebook_name: str, into: Path, most: int) -> None:
    # The submission may read files beside it; copy them, skipping very large folders' contents.
    size = sum(p.stat().st_size for p in folder.rglob("*") if p.is_file() and not p.is_symlink())
    if size <= most:
        shutil.copytree(folder, into, symlinks=True, dirs_exist_ok=True)
    for stale in into.glob("*.ipynb"):
        if stale.name != notebook_name:
            stale.unlink(missing_ok=True)


def copy_limit(config: ExecutionConfig) -> int:
    """The largest submission folder copied whole: at most half the kernel's own disk."""
    disk = config.limits.disk
    return min(MAX_SCRATCH_COPY_BYTES, disk // 2) if disk else MAX_SCRATCH_COPY_BYTES


@contextlib.contextmanager
def scratch_folder(folder: Path, notebook_name: str, config: ExecutionConfig) -> Iterator[Scratch]:
    with tempfile.TemporaryDirectory(prefix=config.scratch_prefix) as name:
        scratch = Scratch(Path(name).resolve())
        scratch.connections.mkdir()
        if config.isolation != "bwrap":  # else the sandbox makes them on its own tmpfs
            for private in scratch.private:
                private.mkdir()
            copy_submission(folder, notebook_name, scratch.work, copy_limit(config))
        shutil.copytree(
            Path(kernel_side.__file__).parent,
            scratch.package / PROBE_PACKAGE,
            ignore=shutil.ignore_patterns("__pycache__"),
        )
        if config.probes is not None:
            shutil.copytree(
                config.probes,
                scratch.package / PROBE_PACKAGE / "probes",
                ignore=shutil.ignore_patterns("__pycache__"),
                dirs_exist_ok=True,
            )
        if config.run_as:
            hand_over(scratch.root, *user_ids(config.run_as))
        yield scratch
