"""`python -m grader open GRADED_DIR [--port N] [--browser]`: serve a graded folder's pages (the
class overview `index.html`, each submission's feedback page, the written answers' pages, the
similarity page) to a browser on this machine, at http://127.0.0.1:PORT/, until Ctrl-C.

For a machine where no browser opens a `file://` page: a server without a desktop (reach it with
`ssh -L PORT:127.0.0.1:PORT`), or root, as whom Chromium refuses to start without `--no-sandbox`
(open the URL as your own user instead). Only this machine can connect (the loopback address);
the pages are read from the folder as they are, nothing is written."""

from __future__ import annotations

import argparse
import functools
import http.server
import signal
import sys
import webbrowser
from pathlib import Path

from grader.model.lab import Lab

HOST = "127.0.0.1"  # the loopback address only: the pages name students
EXIT_USAGE = 2
PAGES = ("answers/index.html", "similarity.html")  # shown besides the overview, when present


class _Pages(http.server.SimpleHTTPRequestHandler):
    """The folder's files, as they are; no line per request on the terminal."""

    def log_message(self, format: str, *args: object) -> None:  # noqa: A002 - the base's name
        pass


def serve(folder: Path, port: int = 0) -> http.server.ThreadingHTTPServer:
    """A server of `folder` on 127.0.0.1:`port` (0: a free port), bound, not yet serving;
    OSError when the port cannot be had."""
    handler = functools.partial(_Pages, directory=str(folder))
    return http.server.ThreadingHTTPServer((HOST, port), handler)


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m grader open", description=__doc__)
    p.add_argument(
        "graded", type=Path, metavar="GRADED_DIR", help="the folder `batch --out` (or merge) wrote"
    )
    p.add_argument(
        "--port",
        type=int,
        default=0,
        metavar="N",
        help="the port on 127.0.0.1 to serve on [0: a free one, printed]",
    )
    p.add_argument(
        "--browser",
        action="store_true",
        help="also open the overview in this machine's web browser (Python's webbrowser)",
    )
    return p


def main(argv: list[str] | None = None, lab: Lab | None = None) -> int:
    try:
        args = parser().parse_args(argv)
    except SystemExit as stop:  # argparse's own usage errors, or --help
        return EXIT_USAGE if stop.code else 0
    folder: Path = args.graded
    if not folder.is_dir():
        print(f"open: no such folder: {folder}", file=sys.stderr)
        return EXIT_USAGE
    if not 0 <= args.port <= 65535:
        print(f"open: --port {args.port}: a port is from 0 to 65535", file=sys.stderr)
        return EXIT_USAGE
    try:
        server = serve(folder, args.port)
    except OSError as error:
        print(f"open: cannot serve on {HOST}:{args.port}: {error.strerror}", file=sys.stderr)
        return EXIT_USAGE
    base = f"http://{HOST}:{server.server_address[1]}/"
    first = "index.html" if (folder / "index.html").is_file() else ""
    if not first:
        print(f"open: {folder} has no index.html (not graded yet?): its files are listed")
    print(f"open: serving {folder} at {base}{first}", flush=True)
    for page in PAGES:
        if (folder / page).is_file():
            print(f"open:   {base}{page}")
    print(
        "open: only this machine can connect; from another, `ssh -L "
        f"{server.server_address[1]}:{HOST}:{server.server_address[1]} THIS-MACHINE` first. "
        "Ctrl-C stops.",
        flush=True,
    )
    if args.browser and not webbrowser.open(base + first):
        print("open: no web browser found here: open the address above", file=sys.stderr)
    # Ctrl-C stops it even when its parent started it with SIGINT ignored (Python then keeps
    # SIGINT ignored: a TA's shell script or a test runner's worker), and so does a plain kill.
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, signal.default_int_handler)
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        pass
    finally:
        server.server_close()
    return 0
