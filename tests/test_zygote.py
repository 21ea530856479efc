"""Kernels forked from the zygote are kernels like fresh ones: the same world inside the same
sandbox, nothing of the zygote's within reach, the same grades, and a fresh start whenever the
zygote cannot serve.

What a cell saw comes back as the message of an error it raises (`Observed: {...}`), as in
test_sandbox.py. These tests need root and bubblewrap (CI has both: .ci/run).
"""

from __future__ import annotations

import csv
import json
import os
import time
from pathlib import Path

import nbformat
import pytest
from corpus import make_submission
from needs import skip_unless_available

from grader.batch import BatchConfig, discover, run_batch
from grader.execution.config import ExecutionConfig
from grader.execution.run import run_submission
from grader.execution.zygote import OFF, ZYGOTE_VARIABLE, zygote_problem, zygote_socket
from grader.model.lab import load_lab

pytestmark = [
    pytest.mark.kernel,
    *skip_unless_available(
        zygote_problem(), "start kernels from a zygote", "run the tests as root, with bubblewrap"
    ),
]

# What a cell reports of its world. Whether gymnasium is imported before the notebook imports it
# tells a zygote's kernel (which has it) from a fresh one.
LOOK = r"""
import os, re, sys, json, tempfile
def open_files():  # what each open descriptor is: "socket", "pipe", "anon_inode:[eventpoll]", a path
    kinds = []
    for fd in os.listdir("/proc/self/fd"):
        try:
            kinds.append(re.sub(r":\[\d+\]$", "", os.readlink(f"/proc/self/fd/{fd}")))
        except OSError:  # the listing's own descriptor, closed already
            pass
    return sorted(kinds)
def socket_names():  # where each open Unix socket is bound, or connected to
    import socket
    names = set()
    for fd in os.listdir("/proc/self/fd"):
        try:
            s = socket.socket(fileno=os.dup(int(fd)))
        except OSError:  # not a socket, or gone
            continue
        with s:
            for name in (s.getsockname, s.getpeername) if s.family == socket.AF_UNIX else ():
                try:
                    names.add(str(name()))
                except OSError:  # not connected
                    pass
    return sorted(n.replace(os.path.dirname(os.getcwd()), "SCRATCH") for n in names)
status = dict(l.split(":\t", 1) for l in open("/proc/self/status").read().splitlines() if ":\t" in l)
seen = {
    "preloaded": "gymnasium" in sys.modules,
    "uid": os.getuid(), "gid": os.getgid(), "groups": os.getgroups(),
    "path": [p.replace(os.path.dirname(os.getcwd()), "SCRATCH") for p in sys.path],
    "variables": sorted(os.environ),
    "files": open_files(),
    "sockets": socket_names(),
    "capabilities": {k: v.strip() for k, v in status.items() if k.startswith("Cap")},
    "no_new_privs": status["NoNewPrivs"].strip(),
    "root": sorted(os.listdir("/")),
    "limits": open("/proc/self/limits").read().splitlines()[1:],
    "flags": str(sys.flags),
    "executable": sys.executable,
    "tempdir": tempfile.gettempdir().replace(os.path.dirname(os.getcwd()), "SCRATCH"),
    "cwd_is_work": os.getcwd().endswith("/work"),
    "processes": {p: open(f"/proc/{p}/cmdline", "rb").read().decode(errors="replace")
                  for p in os.listdir("/proc") if p.isdigit()},
    "parent": os.getppid(),
}
seen["reachable"] = sorted({word for command in seen["processes"].values()
                            for word in command.split("\0") if os.path.exists(word)})
raise type("Observed", (Exception,), {})(json.dumps(seen))
"""


def look(tmp_path: Path, zygote: str | None) -> None:
    nb = nbformat.v4.new_notebook(cells=[nbformat.v4.new_code_cell(LOOK)])
    folder = tmp_path / ("zygote" if zygote else "fresh")
    folder.mkdir()
    config = ExecutionConfig(isolation="bwrap", zygote=zygote)
    result, _ = run_submission(nb, folder, lambda: [], config)
    (error,) = result.errors
    assert error.kind == "Observed", error


@pytest.fixture
def observations(tmp_path, monkeypatch):
    """What the same cell saw in a kernel from the session's zygote, and in a fresh one (whole:
    the report keeps 300 characters of a message, the cell's output all of it)."""
    import grader.execution.kernel as kernel

    kept: list[dict] = []
    execute = kernel.Kernel.execute

    def keep_outputs(self, cell, index, timeout, **kw):
        ran_over = execute(self, cell, index, timeout, **kw)
        for output in cell.get("outputs", []):
            if output.get("ename") == "Observed":
                kept.append(json.loads(output["evalue"]))
        return ran_over

    monkeypatch.setattr(kernel.Kernel, "execute", keep_outputs)
    socket = zygote_socket(os.environ)
    assert socket, "the session's zygote is running"
    look(tmp_path, socket)
    look(tmp_path, None)
    return kept


def test_a_kernel_from_the_zygote_sees_what_a_fresh_one_sees(observations):
    zygote, fresh = observations
    assert zygote.pop("preloaded") and not fresh.pop("preloaded")
    # The sandbox's processes: bubblewrap's init and the kernel, and the zygote's placeholder.
    assert sorted(zygote.pop("processes")) == ["1", "2", "3"]
    assert sorted(fresh.pop("processes")) == ["1", "2"]
    # A fresh kernel is bubblewrap's init's child; a zygote's has its parent outside the sandbox.
    assert (zygote.pop("parent"), fresh.pop("parent")) == (0, 1)
    zygote.pop("reachable"), fresh.pop("reachable")
    # Open files: ipykernel's own sockets and event descriptors, alike. (A fresh kernel imports
    # torch._dynamo in the background meanwhile, so it may be reading a module just then; its
    # standard input is a pipe from jupyter_client, the zygote's kernel's is /dev/null.)
    zygote_files, fresh_files = zygote.pop("files"), fresh.pop("files")

    def kernel_own(files: list[str]) -> set[str]:
        return {f for f in files if f.startswith(("socket", "anon_inode"))}

    assert kernel_own(zygote_files) == kernel_own(fresh_files)
    # (How many sockets a fresh kernel holds varies with the load: its client may have connected
    # twice. Where they lead does not.)
    assert zygote == fresh
    assert set(zygote["capabilities"].values()) == {"0000000000000000"}
    assert zygote["no_new_privs"] == "1" and zygote["uid"] == 65534
    # Nothing of the zygote's open files comes along: only ipykernel's own sockets, pipes and
    # event descriptors, and /dev/null for the standard streams.
    assert {f for f in zygote_files if not f.startswith(("socket", "pipe", "anon_inode"))} == {
        "/dev/null"
    }


def test_nothing_of_the_zygote_is_within_a_kernel_s_reach(observations):
    zygote, _ = observations
    # The kernel keeps the zygote's command line, which names the zygote's script and socket:
    # neither exists in the sandbox.
    assert "zygote_server.py" in zygote["processes"]["3"]
    assert not [path for path in zygote["reachable"] if "zygote" in path]
    assert not [name for name in zygote["sockets"] if "zygote" in name]  # not its socket either
    assert zygote["parent"] == 0  # its parent, the zygote, has no PID in the sandbox
    assert not any("zygote" in p for p in zygote["path"])


def test_kernels_start_afresh_when_the_zygote_cannot_serve(tmp_path):
    nb = nbformat.v4.new_notebook(cells=[nbformat.v4.new_code_cell(LOOK)])
    config = ExecutionConfig(isolation="bwrap", zygote=str(tmp_path / "no-such.sock"))
    result, _ = run_submission(nb, tmp_path, lambda: [], config)
    assert result.status == "cell_errors"
    (error,) = result.errors
    assert error.kind == "Observed" and '"preloaded": false' in error.message


REPORTS_PRELOAD = """
import sys
assert "gymnasium" in sys.modules, "this kernel started afresh"
"""


def gradebook(out: Path) -> dict[str, dict[str, str]]:
    with (out / "gradebook.csv").open(encoding="utf-8", newline="") as source:
        return {row["file"]: row for row in csv.DictReader(source)}


def test_a_batch_grades_alike_with_its_zygote_and_without(tmp_path, monkeypatch):
    # One right submission and one with mistakes, each with a first cell that fails unless its
    # kernel came from a zygote: the batch's own (none is inherited here), then none at all.
    inbox = tmp_path / "in"
    for student in ("right", "wrong"):
        (inbox / student).mkdir(parents=True)
    wrong = {"simple_policy": "def simple_policy(state, p_random):\n    return 0\n"}
    for student, functions in (("right", {}), ("wrong", wrong)):
        path = make_submission(inbox / student, "lab3.ipynb", functions)
        nb = nbformat.read(path, as_version=4)
        nb.cells.insert(0, nbformat.v4.new_code_cell(REPORTS_PRELOAD))  # before any import
        nbformat.write(nb, path)
    monkeypatch.delenv(ZYGOTE_VARIABLE)
    rows = {}
    for kind in ("zygote", "afresh"):
        if kind == "afresh":
            monkeypatch.setenv(ZYGOTE_VARIABLE, OFF)
        out = tmp_path / kind
        config = BatchConfig(out=out, jobs=2, progress=False, isolation="bwrap")
        run_batch(discover(str(inbox)), config)
        rows[kind] = gradebook(out)
    statuses = {kind: {f: row["status"] for f, row in r.items()} for kind, r in rows.items()}
    assert set(statuses["zygote"].values()) == {"ok"}, statuses
    assert set(statuses["afresh"].values()) == {"cell_errors"}, statuses
    questions = [q.id for q in load_lab().questions]
    for name in rows["zygote"]:
        assert [rows["zygote"][name][q] for q in questions] == [
            rows["afresh"][name][q] for q in questions
        ]
    assert rows["zygote"]["right/lab3.ipynb"]["total"] == rows["zygote"]["right/lab3.ipynb"]["max"]
    assert float(rows["zygote"]["wrong/lab3.ipynb"]["Q2"]) < float(
        rows["zygote"]["right/lab3.ipynb"]["Q2"]
    )


def test_the_zygote_collects_its_ended_kernels(tmp_path, session_zygote):
    # A kernel's parent is the zygote once the child that forked it is gone: ended, it must not
    # stay a zombie (a class of 300 would leave 300).
    for _ in range(2):
        look_folder = tmp_path / f"k{time.monotonic_ns()}"
        look_folder.mkdir()
        nb = nbformat.v4.new_notebook(cells=[nbformat.v4.new_code_cell("1")])
        run_submission(nb, look_folder, lambda: [], ExecutionConfig(isolation="bwrap",
                       zygote=session_zygote.socket))  # fmt: skip
    pid = session_zygote.process.pid
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        children = Path(f"/proc/{pid}/task/{pid}/children").read_text().split()
        states = [Path(f"/proc/{c}/stat").read_text().rsplit(")", 1)[1].split()[0] for c in children
                  if Path(f"/proc/{c}/stat").exists()]  # fmt: skip
        if "Z" not in states:
            break
        time.sleep(0.2)
    assert "Z" not in states
