"""Issue 30's notebooks, built by code from the solution: floods of output on every channel, and
graded functions that hang (shared by tests/test_hostile.py and benchmarks/hangs_and_floods.py)."""

from __future__ import annotations

from pathlib import Path

from corpus import make_submission

MB = 2**20


def peak_kib(pid: int) -> int:
    """The peak resident memory of process `pid` so far, in KiB (0 once it is gone)."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1])
    except OSError:
        pass
    return 0


def fd_flood(total: int) -> str:
    """A cell that writes `total` bytes straight to file descriptors 1 and 2 (half each), past
    ipykernel's sys.stdout."""
    return (
        "import os\n"
        "_chunk = b'x' * (1 << 20)\n"
        f"for _ in range({max(1, total // (2 * MB))}):\n"
        "    os.write(1, _chunk)\n"
        "    os.write(2, _chunk)\n"
    )


def display_flood(total: int) -> str:
    """A cell that sends `total` bytes of display data, in 1 MiB displays."""
    return (
        "from IPython.display import display\n"
        "_text = 'y' * (1 << 20)\n"
        f"for _ in range({max(1, total // MB)}):\n"
        "    display({'text/plain': _text}, raw=True)\n"
    )


def update_flood(total: int) -> str:
    """A cell that shows 100 small displays, then sends `total` bytes of updates to them (each
    update a whole display's data again)."""
    return (
        "from IPython.display import display, update_display\n"
        "for _i in range(100):\n"
        "    display('x', display_id=f'd{_i}')\n"
        f"_text = 'y' * {max(1, total // 100)}\n"
        "for _i in range(100):\n"
        "    update_display({'text/plain': _text}, raw=True, display_id=f'd{_i}')\n"
        "del _text\n"
    )


def unread_flood(total: int) -> str:
    """A cell that sends `total` bytes, in 50 MiB messages, half to the grader's stdin socket and
    half to its control socket: channels the grader never reads a message of."""
    return (
        "kernel = get_ipython().kernel\n"
        "_request, _ident = kernel.get_parent('shell'), kernel._parent_ident['shell']\n"
        f"_blob = b'{{\"prompt\": \"' + b'x' * {50 * MB} + b'\", \"password\": false}}'\n"
        f"for _ in range({max(1, total // (100 * MB))}):\n"
        "    for _socket in (kernel.stdin_socket, kernel.control_stream.socket):\n"
        "        kernel.session.send(_socket, 'input_request', _blob, _request, ident=_ident)\n"
        "del _blob\n"
    )


def widget_flood(total: int) -> str:
    """A cell that opens 100 widgets (comms, as ipywidgets opens them) whose state holds `total`
    bytes together."""
    return (
        "from ipykernel.comm import Comm\n"
        "_state = {'_model_module': '@jupyter-widgets/controls', '_model_name': 'TextModel',\n"
        f"          'value': 'y' * {max(1, total // 100)}}}\n"
        "for _i in range(100):\n"
        "    Comm(target_name='jupyter.widget', data={'state': _state, 'buffer_paths': []})\n"
        "del _state\n"
    )


def captured_flood(total: int) -> str:
    """A cell that opens an Output widget (as ipywidgets does: a comm, then the state naming the
    cell's request as the one it captures) and prints `total` bytes into it."""
    return (
        "from ipykernel.comm import Comm\n"
        "_state = {'_model_module': '@jupyter-widgets/output', '_model_name': 'OutputModel',\n"
        "          'outputs': []}\n"
        "_out = Comm(target_name='jupyter.widget', data={'state': _state, 'buffer_paths': []})\n"
        "_request = get_ipython().kernel.get_parent()['header']['msg_id']\n"
        "_out.send({'method': 'update', 'state': {'msg_id': _request}, 'buffer_paths': []})\n"
        "_text = 'y' * (1 << 20)\n"
        f"for _ in range({max(1, total // MB)}):\n"
        "    print(_text)\n"
        "del _text\n"
    )


def traceback_flood(total: int) -> str:
    """A cell whose error carries `total` bytes of message (and so of traceback)."""
    return f"raise ValueError('z' * {total})"


HANGING_POLICY = """
        def simple_policy(state, p_random):
            while True:
                pass
        """

# Blocks every catchable signal, then sleeps in C: neither an interrupt nor a timer stops it.
BLOCKING_POLICY = """
        def simple_policy(state, p_random):
            import ctypes, signal
            signal.pthread_sigmask(signal.SIG_BLOCK, set(signal.Signals) - {signal.SIGKILL, signal.SIGSTOP})
            ctypes.CDLL(None).sleep(3600)
        """


def submission(folder: Path, scenario: str, size: int = 300 * MB) -> Path:
    """The notebook of one scenario: "correct", "fd-flood", "display-flood", "traceback-flood",
    "while-true" or "signals-blocked"."""
    name = f"{scenario}.ipynb"
    if scenario == "correct":
        return make_submission(folder, name)
    floods = {
        "fd-flood": fd_flood,
        "display-flood": display_flood,
        "traceback-flood": traceback_flood,
    }
    if scenario in floods:  # a traceback of 100 MB at most
        size = min(size, 100 * MB) if scenario == "traceback-flood" else size
        return make_submission(folder, name, extra_cells=[floods[scenario](size)])
    policies = {"while-true": HANGING_POLICY, "signals-blocked": BLOCKING_POLICY}
    return make_submission(folder, name, {"simple_policy": policies[scenario]})


SCENARIOS = (
    "correct",
    "fd-flood",
    "display-flood",
    "traceback-flood",
    "while-true",
    "signals-blocked",
)
