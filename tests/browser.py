"""A real front end for the tests: JupyterLab on 127.0.0.1 and headless Chromium driven by Selenium.

Nothing is downloaded: Chromium and its driver are the system's (Debian: `apt-get install chromium
chromium-driver`), Selenium and JupyterLab come with the `test` extra (`pip install -e '.[test]'`).
JupyterLab runs with its own throwaway settings, workspaces, config, data and runtime folders, so
nothing of the user's (or of the venv) is read or written, and with the news, the update check and
the cell windowing off: no popup covers the menus, and every cell's outputs are in the page.
"""

from __future__ import annotations

import contextlib
import importlib.util
import json
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request
from collections.abc import Iterator
from pathlib import Path

INSTALL_HINT = "install them: apt-get install chromium chromium-driver; pip install -e '.[test]'"
ARTIFACTS_ENV = "BROWSER_ARTIFACTS"  # where screenshots go; else tests/artifacts/browser/
DEFAULT_ARTIFACTS = Path(__file__).parent / "artifacts" / "browser"
BROWSERS = ("chromium", "chromium-browser", "google-chrome")
CHROMIUM_FLAGS = (
    "--headless=new",
    "--no-sandbox",  # as root (CI) Chromium refuses to start with its own sandbox
    "--disable-gpu",
    "--window-size=1400,1000",
    "--autoplay-policy=no-user-gesture-required",
    "--disable-dev-shm-usage",
    "--no-first-run",
    "--no-default-browser-check",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
)
# The user settings JupyterLab starts with (JUPYTERLAB_SETTINGS_DIR), plugin -> settings.
LAB_SETTINGS = {
    # every cell attached to the page, so that all outputs are in the DOM, in order
    "@jupyterlab/notebook-extension/tracker": {"windowingMode": "none"},
    # no "Would you like to receive official Jupyter news?" toast, no update check
    "@jupyterlab/apputils-extension/notification": {
        "fetchNews": "false",
        "checkForUpdates": False,
    },
}
# Not the student's: the test runner's own environment, which the student's kernel must not see.
DROPPED_ENV = ("LAB_GRADING", "MPLBACKEND", "PYTHONPATH", "PYTHONDONTWRITEBYTECODE")
SERVER_START_TIMEOUT = 120.0
SERVER_STOP_TIMEOUT = 30.0


def chromium_binary() -> str | None:
    return next((path for name in BROWSERS if (path := shutil.which(name))), None)


def browser_problem() -> str | None:
    """Why these tests cannot run here, or None."""
    missing = [m for m in ("selenium", "jupyterlab") if importlib.util.find_spec(m) is None]
    if missing:
        return f"{' and '.join(missing)} not importable"
    if chromium_binary() is None:
        return "no Chromium on PATH (chromium, chromium-browser or google-chrome)"
    if shutil.which("chromedriver") is None:
        return "no chromedriver on PATH"
    return None


def artifacts_dir(*parts: str) -> Path:
    """A folder for screenshots and logs that CI keeps: $BROWSER_ARTIFACTS, else
    tests/artifacts/browser/ (ignored by git)."""
    folder = Path(os.environ.get(ARTIFACTS_ENV) or DEFAULT_ARTIFACTS, *parts)
    folder.mkdir(parents=True, exist_ok=True)
    return folder


@contextlib.contextmanager
def chromium(script_timeout: float = 120.0) -> Iterator[object]:
    """Headless Chromium under the system's chromedriver (Selenium Manager never runs: both paths
    are given, so nothing is looked up or downloaded). Quits the browser on the way out."""
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    options.binary_location = chromium_binary() or ""
    for flag in CHROMIUM_FLAGS:
        options.add_argument(flag)
    # The page's console, to say what went wrong when a check fails.
    options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    service = Service(executable_path=shutil.which("chromedriver"))
    driver = webdriver.Chrome(options=options, service=service)
    try:
        driver.set_script_timeout(script_timeout)
        driver.set_page_load_timeout(120)
        yield driver
    finally:
        driver.quit()


def _stat(entry: Path) -> tuple[int, int] | None:
    """(parent pid, start time in clock ticks) of the process at /proc/<pid>, None if gone."""
    try:
        fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return None
    return int(fields[1]), int(fields[19])


def descendants(pid: int) -> dict[int, int]:
    """Every process under `pid` now: pid -> start time (to tell it from a later one of that pid)."""
    children: dict[int, list[tuple[int, int]]] = {}
    for entry in Path("/proc").glob("[0-9]*"):
        if (stat := _stat(entry)) is not None:
            children.setdefault(stat[0], []).append((int(entry.name), stat[1]))
    found: dict[int, int] = {}
    todo = [pid]
    while todo:
        for child, started in children.get(todo.pop(), []):
            found[child] = started
            todo.append(child)
    return found


def _alive(pid: int, started: int) -> bool:
    stat = _stat(Path(f"/proc/{pid}"))
    return stat is not None and stat[1] == started


def cmdline(pid: int) -> list[str]:
    try:
        raw = Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return []
    return [part.decode(errors="replace") for part in raw.split(b"\0") if part]


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


class JupyterLab:
    """JupyterLab serving `root` on 127.0.0.1, as a student starts it there (`jupyter lab`): the
    venv's Python and its `python3` kernel, no LAB_GRADING, SDL's dummy video driver. Its log goes
    to `log`. Use it as a context manager: it stops the server by its pid, then any of its
    processes still running (the kernel) by theirs."""

    def __init__(self, root: Path, home: Path, log: Path) -> None:
        self.root, self.home, self.log = root, home, log
        self.token = secrets.token_hex(16)
        self.process: subprocess.Popen | None = None
        self.base_url = ""

    def environment(self) -> dict[str, str]:
        env = {
            key: value
            for key, value in os.environ.items()
            if key not in DROPPED_ENV and not key.startswith(("JUPYTER", "JPY_", "PYTEST_"))
        }
        folders = {
            "JUPYTERLAB_SETTINGS_DIR": "lab-settings",
            "JUPYTERLAB_WORKSPACES_DIR": "lab-workspaces",
            "JUPYTER_CONFIG_DIR": "config",
            "JUPYTER_DATA_DIR": "data",
            "JUPYTER_RUNTIME_DIR": "runtime",
            "IPYTHONDIR": "ipython",
        }
        for key, name in folders.items():
            (self.home / name).mkdir(parents=True, exist_ok=True)
            env[key] = str(self.home / name)
        env["SDL_VIDEODRIVER"] = "dummy"
        # The venv's scripts first, as in an activated venv.
        env["PATH"] = os.pathsep.join([str(Path(sys.executable).parent), env.get("PATH", "")])
        return env

    def _write_settings(self, settings_dir: Path) -> None:
        for plugin, values in LAB_SETTINGS.items():
            path = settings_dir / f"{plugin}.jupyterlab-settings"
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(json.dumps(values, indent=2))

    def start(self) -> None:
        env = self.environment()
        self._write_settings(Path(env["JUPYTERLAB_SETTINGS_DIR"]))
        command = [
            sys.executable,
            "-m",
            "jupyterlab",
            "--no-browser",
            f"--IdentityProvider.token={self.token}",
            "--ServerApp.ip=127.0.0.1",
            f"--ServerApp.port={_free_port()}",
            f"--ServerApp.root_dir={self.root}",
            "--ServerApp.terminals_enabled=False",
            "--LabApp.news_url=None",
            "--LabApp.check_for_updates_class=jupyterlab.handlers.announcements.NeverCheckForUpdate",
        ]
        if hasattr(os, "geteuid") and os.geteuid() == 0:
            command.append("--allow-root")
        with open(self.log, "wb") as log:
            self.process = subprocess.Popen(
                command, cwd=self.root, env=env, stdout=log, stderr=subprocess.STDOUT
            )
        self.base_url = self._wait_until_serving(Path(env["JUPYTER_RUNTIME_DIR"]))

    def _wait_until_serving(self, runtime: Path) -> str:
        """The server's URL, once its API answers: read from the runtime file it writes (so a port
        taken meanwhile, which it steps past, still works)."""
        assert self.process is not None
        info = runtime / f"jpserver-{self.process.pid}.json"
        deadline = time.monotonic() + SERVER_START_TIMEOUT
        while time.monotonic() < deadline:
            if self.process.poll() is not None:
                raise RuntimeError(f"JupyterLab exited ({self.process.returncode}):\n{self.tail()}")
            if info.is_file():
                with contextlib.suppress(ValueError, OSError):
                    url = json.loads(info.read_text())["url"]
                    with contextlib.suppress(OSError):
                        with urllib.request.urlopen(
                            self.api_request(url, "api/status"), timeout=10
                        ):
                            return url
            time.sleep(0.5)
        raise RuntimeError(
            f"JupyterLab did not serve within {SERVER_START_TIMEOUT:.0f} s:\n{self.tail()}"
        )

    def api_request(self, base: str, path: str, method: str = "GET") -> urllib.request.Request:
        return urllib.request.Request(
            base + path, method=method, headers={"Authorization": f"token {self.token}"}
        )

    def api(self, path: str) -> object:
        with urllib.request.urlopen(self.api_request(self.base_url, path), timeout=30) as reply:
            return json.loads(reply.read())

    def url(self, path: str) -> str:
        """The page of `path` in JupyterLab, logged in with the token, in a fresh workspace."""
        return f"{self.base_url}lab/tree/{path}?token={self.token}&reset"

    def kernel_commands(self) -> list[list[str]]:
        """The command lines of the server's kernels now running."""
        if self.process is None:
            return []
        return [
            cmd
            for pid in descendants(self.process.pid)
            if "ipykernel_launcher" in " ".join(cmd := cmdline(pid))
        ]

    def tail(self, lines: int = 40) -> str:
        try:
            return "\n".join(self.log.read_text(errors="replace").splitlines()[-lines:])
        except OSError:
            return "(no log)"

    def stop(self) -> None:
        """Shut the server down through its API (it stops its kernels), then by its pid: SIGTERM,
        SIGKILL after a timeout; then SIGKILL any of its processes still alive, by pid."""
        process = self.process
        if process is None:
            return
        ours = descendants(process.pid)
        if process.poll() is None and self.base_url:
            with contextlib.suppress(OSError, urllib.error.URLError):
                urllib.request.urlopen(
                    self.api_request(self.base_url, "api/shutdown", "POST"), timeout=10
                ).close()
        try:
            process.wait(timeout=SERVER_STOP_TIMEOUT)
        except subprocess.TimeoutExpired:
            process.terminate()
            try:
                process.wait(timeout=SERVER_STOP_TIMEOUT)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait(timeout=SERVER_STOP_TIMEOUT)
        for pid, started in ours.items():
            if _alive(pid, started):
                with contextlib.suppress(ProcessLookupError, PermissionError):
                    os.kill(pid, signal.SIGKILL)
        self.process = None

    def __enter__(self) -> JupyterLab:
        try:
            self.start()
        except BaseException:
            self.stop()
            raise
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.stop()
