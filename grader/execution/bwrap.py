"""bubblewrap's command line for a kernel: what its sandbox shows (the system, the Python
environment, the grading's own folders) and what it hides (the grader's package, the checkout,
homes, a batch's folders, the secrets of /etc)."""

from __future__ import annotations

import os
import site
import sys
from collections.abc import Iterable, Mapping
from pathlib import Path

SANDBOX_UID = 65534  # the kernel's uid and gid inside bubblewrap's user namespace ("nobody")
GRADER_PACKAGE = Path(__file__).resolve().parents[1]  # .../grader
# What of /etc a kernel must not read: password hashes, sudo rules, host keys.
ETC_SECRETS = (
    "shadow",
    "shadow-",
    "gshadow",
    "gshadow-",
    "sudoers",
    "sudoers.d",
    "ssh",
    "ssl/private",
)


def python_dirs() -> list[Path]:
    """What the kernel's interpreter needs to see: its prefixes and site-packages folders."""
    dirs = [sys.prefix, sys.base_prefix, sys.exec_prefix, sys.base_exec_prefix]
    dirs += site.getsitepackages()
    if site.ENABLE_USER_SITE and site.getusersitepackages():
        dirs.append(site.getusersitepackages())
    dirs.append(str(Path(sys.executable).resolve().parent))
    return [Path(d).resolve() for d in dict.fromkeys(dirs) if Path(d).is_dir()]


def _inside(path: Path, folder: Path) -> bool:
    return path == folder or folder in path.parents


def bwrap_arguments(
    scratch: Path,
    workdir: Path,
    private: Iterable[Path],
    readonly: Iterable[Path],
    unseen: Iterable[Path],
    env: Mapping[str, str],
    disk: int | None = None,
    apart: Mapping[Path, int] | None = None,
) -> list[str]:
    """bubblewrap's command line (up to and including `--`) for a kernel that sees only the system,
    the Python environment and its grading's folder `scratch`.

    The kernel writes only to tmpfs mounts of its own, each holding at most `disk` bytes (a
    memory cgroup counts their pages too): `scratch` itself, with the `private` folders made in
    it (its working copy, home, temporary folder, the probes' files, its sockets), `/tmp` and
    `/dev/shm`. The folders `apart` are tmpfs mounts of their own, of the sizes given (the probes'
    files: a submission that fills its folder does not stop the grader writing the next probe's
    inputs). Filling one fails with ENOSPC in the kernel; the grading goes on, and the mounts
    vanish with the sandbox. The `readonly` folders (the kernel-side package, the connection
    files) are the grader's, bound into `scratch` read-only. Everything else, the sandbox's own
    root and `/dev` included, is read-only.

    `unseen` folders (the checkout, the grader's package, homes, a batch's folders) are covered by
    an empty read-only tmpfs wherever they lie inside something the kernel sees: a grader installed
    into site-packages, a checkout under /usr. Mounts are made parents first, so that a Python
    environment inside a hidden folder (a checkout's .venv) is bound back over its cover.
    """
    sized = ["--size", str(disk)] if disk else []
    args = ["bwrap", "--unshare-all", "--die-with-parent", "--new-session", "--cap-drop", "ALL"]
    args += ["--uid", str(SANDBOX_UID), "--gid", str(SANDBOX_UID)]
    covers: list[str] = []  # tmpfs mounts that only hide: read-only once made
    for top in ("/bin", "/sbin", "/lib", "/lib32", "/lib64", "/libx32"):
        if os.path.islink(top):
            args += ["--symlink", os.readlink(top), top]
        elif os.path.isdir(top):
            args += ["--ro-bind", top, top]
    args += ["--ro-bind", "/usr", "/usr", "--ro-bind", "/etc", "/etc"]
    for secret in ETC_SECRETS:
        path = Path("/etc") / secret
        if path.is_dir():
            args += ["--tmpfs", str(path)]
            covers.append(str(path))
        elif path.exists():
            args += ["--ro-bind", "/dev/null", str(path)]
    args += ["--ro-bind-try", "/sys/devices/system/cpu", "/sys/devices/system/cpu"]
    args += ["--proc", "/proc", "--dev", "/dev", *sized, "--tmpfs", "/dev/shm"]
    args += [*sized, "--tmpfs", "/tmp"]
    # (depth, order, arguments): parents before children, and at one path a cover before a bind.
    mounts: list[tuple[int, int, list[str]]] = []
    seen = python_dirs()
    for folder in seen:
        mounts.append((len(folder.parts), 1, ["--ro-bind", str(folder), str(folder)]))
    visible = [*seen, Path("/usr"), Path("/etc")]
    for folder in {Path(h).resolve() for h in unseen}:
        if folder.exists() and any(_inside(folder, v) for v in visible):
            mounts.append((len(folder.parts), 0, ["--tmpfs", str(folder)]))
            covers.append(str(folder))
    scratch = scratch.resolve()
    mounts.append((len(scratch.parts), 1, [*sized, "--tmpfs", str(scratch)]))
    for folder in private:
        folder = folder.resolve()
        mounts.append((len(folder.parts), 2, ["--dir", str(folder)]))
    for folder, size in (apart or {}).items():
        folder = folder.resolve()
        mounts.append((len(folder.parts), 2, ["--size", str(size), "--tmpfs", str(folder)]))
    for folder in readonly:
        folder = folder.resolve()
        mounts.append((len(folder.parts), 2, ["--ro-bind", str(folder), str(folder)]))
    for _, _, mount in sorted(mounts, key=lambda m: (m[0], m[1])):
        args += mount
    for read_only in [*covers, "/dev", "/"]:
        args += ["--remount-ro", read_only]
    args += ["--clearenv"]
    for key, value in env.items():
        args += ["--setenv", key, value]
    return [*args, "--chdir", str(workdir.resolve()), "--"]


def sandbox_view(init: int, path: Path) -> Path:
    """Where the grader reaches `path` of the sandbox whose first process is `init`: through that
    process's root, since the sandbox's own folders are mounts no one else sees."""
    return Path(f"/proc/{init}/root") / path.relative_to("/")


def default_unseen() -> list[Path]:
    """What no kernel may see, whatever the grading: the grader's package and the checkout around
    it, and the grader user's home."""
    unseen = [GRADER_PACKAGE, Path.home()]
    if (GRADER_PACKAGE.parent / "pyproject.toml").is_file():  # a checkout, not site-packages
        unseen.append(GRADER_PACKAGE.parent)
    return unseen
