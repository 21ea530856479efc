"""`python -m grader open GRADED_DIR`: a graded folder's pages served to a browser on this machine
(http://127.0.0.1:PORT/), for where no browser opens `file://` pages: a server without a desktop,
or root, as whom Chromium will not start without --no-sandbox. Only the loopback address listens,
only the folder's files are served, and Ctrl-C stops it."""

from __future__ import annotations

import re
import select
import signal
import subprocess
import sys
import threading
import time
import urllib.error
import urllib.request
from pathlib import Path

import pytest

from grader.cli import open as open_cli


def graded(tmp_path: Path) -> Path:
    out = tmp_path / "graded"
    (out / "answers").mkdir(parents=True, exist_ok=True)
    (out / "index.html").write_text("<h1>Class overview</h1>", encoding="utf-8")
    (out / "answers" / "index.html").write_text("<h1>Written answers</h1>", encoding="utf-8")
    (tmp_path / "secret.txt").write_text("not in the graded folder", encoding="utf-8")
    return out


def fetch(url: str) -> tuple[int, str]:
    try:
        with urllib.request.urlopen(url, timeout=10) as response:
            return response.status, response.read().decode("utf-8")
    except urllib.error.HTTPError as error:
        return error.code, ""


def test_the_folder_is_served_on_the_loopback_address_only_its_own_files(tmp_path):
    server = open_cli.serve(graded(tmp_path), 0)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        host, port = server.server_address[:2]
        assert host == "127.0.0.1"
        base = f"http://127.0.0.1:{port}"
        assert fetch(f"{base}/index.html") == (200, "<h1>Class overview</h1>")
        assert fetch(f"{base}/answers/index.html") == (200, "<h1>Written answers</h1>")
        assert fetch(f"{base}/missing.html")[0] == 404
        status, text = fetch(f"{base}/../secret.txt")  # nothing outside the folder
        assert "not in the graded folder" not in text
        status, text = fetch(f"{base}/%2e%2e/secret.txt")
        assert "not in the graded folder" not in text
    finally:
        server.shutdown()
        server.server_close()
        thread.join(timeout=10)
    assert not thread.is_alive()


def test_a_folder_or_port_that_cannot_be_served_is_a_usage_error(tmp_path, capsys):
    assert open_cli.main([str(tmp_path / "nowhere")]) == 2
    assert "no such folder" in capsys.readouterr().err
    assert open_cli.main([str(graded(tmp_path)), "--port", "70000"]) == 2
    assert "from 0 to 65535" in capsys.readouterr().err
    taken = open_cli.serve(graded(tmp_path), 0)
    try:
        port = str(taken.server_address[1])
        assert open_cli.main([str(graded(tmp_path)), "--port", port]) == 2
        assert "cannot serve on 127.0.0.1:" in capsys.readouterr().err
    finally:
        taken.server_close()


@pytest.mark.kernel
def test_the_verb_prints_its_address_serves_the_overview_and_stops_on_ctrl_c(tmp_path):
    out = graded(tmp_path)
    proc = subprocess.Popen(
        [sys.executable, "-m", "grader", "open", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        # As from a script or a test runner's worker that ignores SIGINT: Ctrl-C must still stop it.
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN),
    )
    try:
        deadline, url, seen = time.monotonic() + 60, None, ""
        while url is None and time.monotonic() < deadline:
            ready, _, _ = select.select([proc.stdout], [], [], 1)
            if ready:
                line = proc.stdout.readline()
                assert line, f"the verb ended: {seen}{proc.stderr.read()}"
                seen += line
                found = re.search(r"at (http://127\.0\.0\.1:\d+/index\.html)", line)
                url = found[1] if found else None
        assert url, seen
        assert fetch(url) == (200, "<h1>Class overview</h1>")
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=20) == 0
        seen += proc.stdout.read()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        proc.stdout.close()
        proc.stderr.close()
    assert f"{url.removesuffix('index.html')}answers/index.html" in seen  # the others named
