"""The code that runs inside the student's kernel: the one entry point the grader calls there.

`run` reads the grader's inputs, lets the question's probe (a module of the lab's, in `probes`)
call the student's functions, and writes what they returned and what was observed back as plain
data (`artefact_io`). It keeps no state in the kernel and judges nothing: every comparison happens
in the grader.

This package imports nothing else of the grader (relative imports only), so the sandbox copies it
into the kernel's world under its own name, and the student kit ships it for the self-check.
"""

from __future__ import annotations

import importlib
import sys
import threading
from pathlib import Path
from typing import Any

from . import artefact_io
from .calls import watched


def mount_probes(folder: Path) -> None:
    """Make `folder` (a lab's probes) the `probes` package, in the grader's own process; a lab
    mounted before is forgotten (its probe modules are imported afresh from the new folder)."""
    from . import probes

    folder = Path(folder).resolve()
    if list(probes.__path__) == [str(folder)]:
        return
    for name in [n for n in sys.modules if n.startswith(probes.__name__ + ".")]:
        del sys.modules[name]
    probes.__path__[:] = [str(folder)]


def run(namespace: dict[str, Any], probe_module: str, stem: str, deadline: str = "") -> None:
    """Run the probe `probe_module` on the inputs at `stem`, its timed calls announced in the
    grader's `deadline` file; write its outputs beside them."""
    probe = importlib.import_module(f".probes.{probe_module}", __package__).probe
    inputs_path, outputs_path = artefact_io.probe_files(Path(stem))
    inputs = artefact_io.load(inputs_path)
    with watched(deadline):
        outputs = probe(namespace, inputs)
    artefact_io.save(outputs_path, outputs)


def warm_up(modules: list[str]) -> None:
    """Prepare the kernel before the notebook's first cell.

    Tracebacks are formatted in IPython's minimal mode: the grader reads only an error's kind and
    message, and the default mode takes seconds to format a RecursionError's thousands of frames.
    The lab's `modules` (Lab 3's torch._dynamo, which its first optimiser imports: about a second)
    are imported in the background while the first cells run. The kernel stops announcing what
    the grader never reads (`_announce_less`).
    """
    from IPython import get_ipython

    shell = get_ipython()
    if shell is not None:
        shell.InteractiveTB.set_mode(mode="Minimal")
        _announce_less(getattr(shell, "kernel", None))
    for module in modules:
        threading.Thread(target=importlib.import_module, args=(module,), daemon=True).start()


def _announce_less(kernel: Any) -> None:
    """From now on `kernel` (ipykernel's) publishes on IOPub neither each request's code
    (execute_input) nor its start (status "busy"): a notebook front end shows them, the grader
    reads neither (nbclient collects a cell's outputs until its "idle"). Each costs the grader
    about 0.35 ms of CPU to receive and pass over, two for every cell and probe: 0.02 CPU-s of a
    grading's 0.25. Outputs, errors and "idle" are published as before."""
    publish_status = getattr(kernel, "_publish_status", None)
    if publish_status is None or not hasattr(kernel, "_publish_execute_input"):
        return  # not an ipykernel this knows: it announces everything, as before

    def status_but_busy(status: str, channel: str, parent: Any = None) -> None:
        if status != "busy":
            publish_status(status, channel, parent)

    kernel._publish_status = status_but_busy
    kernel._publish_execute_input = lambda code, parent, execution_count: None
