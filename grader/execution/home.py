"""A kernel's home, started warm: what the lab's libraries cache per user, made once by the grader
and copied into each kernel's fresh home.

Every kernel starts with an empty home, so each one rebuilt matplotlib's font list at its first
`import matplotlib.pyplot` (0.2 s of every grading). The template is made by the grader's own
interpreter importing the lab's `home_caches` modules (Lab 3: matplotlib.font_manager) with the
template as its home and the kernels' environment: trusted code only, never a kernel's, so no
submission can leave anything in it for the next one. Each kernel gets a copy, and what it does to
its copy reaches no other. The template lives in the grader user's cache folder, one per
interpreter, module list and set of installed distributions (an upgrade makes a new one).
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import shutil
import subprocess
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path

from grader.execution.bwrap import python_dirs
from grader.execution.isolation import KERNEL_SETTINGS, PYTHON, kernel_environment

FOLDER = "grader/kernel-homes"  # in the grader user's cache folder
MAKE_TIMEOUT = 120.0  # seconds the imports have to make the template (a busy machine: several)
MAX_TEMPLATE_BYTES = 16 * 2**20  # a larger template is not copied (each kernel's home would grow)
IMPORT = "import importlib, sys\nfor name in sys.argv[1:]:\n    importlib.import_module(name)"


def cache_root(environ: Mapping[str, str]) -> Path:
    """Where the grader's user keeps caches: $XDG_CACHE_HOME, else ~/.cache."""
    given = environ.get("XDG_CACHE_HOME", "")
    return Path(given) if os.path.isabs(given) else Path.home() / ".cache"


def template_path(modules: Sequence[str], root: Path) -> Path:
    """The template's folder for `modules`: named by the interpreter, the modules and the
    distributions installed beside them (their folders name their versions)."""
    installed = sorted(
        entry.name
        for folder in python_dirs()
        if folder.name in ("site-packages", "dist-packages")
        for entry in os.scandir(folder)
        if entry.name.endswith(".dist-info")
    )
    key = "\n".join([PYTHON, *modules, *installed])
    return root / FOLDER / hashlib.sha256(key.encode()).hexdigest()[:16]


def ready_template(modules: Sequence[str], root: Path | None) -> Path | None:
    """The template for `modules` if it has been made (None when there is nothing to warm, or
    it has not been made yet)."""
    if not modules or root is None:
        return None
    path = template_path(modules, root)
    return path if path.is_dir() else None


def make_template(modules: Sequence[str], root: Path, base: Mapping[str, str]) -> Path | None:
    """Make the template for `modules` unless it exists: the modules imported by the grader's
    interpreter with the template as home and the kernels' environment (from `base`). Gradings
    racing to make it each make their own and the first one's stays. None when it failed (the
    kernels then start cold, as they did before)."""
    final = template_path(modules, root)
    if final.is_dir():
        return final
    try:  # (a cache folder that cannot be written: no template, the kernels start cold)
        final.parent.mkdir(parents=True, exist_ok=True, mode=0o700)
        work = Path(tempfile.mkdtemp(prefix="making-", dir=final.parent))
    except OSError:
        return None
    env = kernel_environment(base, {"HOME": str(work), **KERNEL_SETTINGS}, "bwrap")
    try:
        made = subprocess.run(
            [PYTHON, "-c", IMPORT, *modules],
            env=env,
            cwd=work,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            timeout=MAKE_TIMEOUT,
            check=False,
        )
        size = sum(p.stat().st_size for p in work.rglob("*") if p.is_file())
        if made.returncode == 0 and size <= MAX_TEMPLATE_BYTES:
            with contextlib.suppress(OSError):  # another grading made it first: theirs stays
                work.rename(final)
    except (OSError, subprocess.SubprocessError):
        pass
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return final if final.is_dir() else None


def warm_home(template: Path | None, home: Path) -> None:
    """Copy the template into a kernel's (empty) home; nothing when there is none, or the copy
    fails (the kernel then makes its caches itself)."""
    if template is None:
        return
    with contextlib.suppress(OSError, shutil.Error):
        shutil.copytree(template, home, symlinks=True, dirs_exist_ok=True)
