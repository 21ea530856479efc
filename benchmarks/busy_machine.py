"""Issue 11's third figure: the solution notebook in full mode with one CPU-bound busy process per
core running beside it, as the notebook is (one torch thread) and without its
`torch.set_num_threads(1)` line (torch's default threads), each stopped after --cap seconds.

Run: .venv/bin/python benchmarks/busy_machine.py [--cap 600]   (prints the figures; asserts nothing)
"""

from __future__ import annotations

import argparse
import multiprocessing
import os
import sys
import tempfile
import time

import nbformat
from nbclient import NotebookClient
from nbclient.exceptions import CellTimeoutError

from grader.labs.lab3 import SOLUTION as DEFAULT_SOLUTION

ONE_THREAD = "torch.set_num_threads(1)"


def busy() -> None:
    while True:
        pass


def full_run(nb: nbformat.NotebookNode, cap: float) -> str:
    env = dict(os.environ, SDL_VIDEODRIVER="dummy")
    env.pop("LAB_GRADING", None)
    env.pop("OMP_NUM_THREADS", None)
    with tempfile.TemporaryDirectory() as folder:
        client = NotebookClient(nb, timeout=int(cap), resources={"metadata": {"path": folder}})
        started = time.monotonic()
        try:
            with client.setup_kernel(env=env):
                for index, cell in enumerate(nb.cells):
                    if time.monotonic() - started > cap:
                        raise CellTimeoutError("cap")
                    client.execute_cell(cell, index)
        except CellTimeoutError:
            return f"more than {cap:g} s (stopped)"
        return f"{time.monotonic() - started:.1f} s"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cap", type=float, default=600.0)
    args = parser.parse_args()
    cores = len(os.sched_getaffinity(0))
    workers = [multiprocessing.Process(target=busy, daemon=True) for _ in range(cores)]
    for worker in workers:
        worker.start()
    try:
        nb = nbformat.read(DEFAULT_SOLUTION, as_version=4)
        print(f"{cores} busy processes beside the notebook, full mode:")
        print(f"  one torch thread (as the notebook is): {full_run(nb, args.cap)}")
        without = nbformat.read(DEFAULT_SOLUTION, as_version=4)
        for cell in without.cells:
            cell.source = cell.source.replace(ONE_THREAD, "pass")
        print(f"  torch's default threads (the line removed): {full_run(without, args.cap)}")
    finally:
        for worker in workers:
            worker.terminate()
    sys.stdout.flush()


if __name__ == "__main__":
    main()
