"""Issue 3's figures: grading the solution notebook against executing a bare notebook, side by side,
the same submission graded 20 times, and how long each question's probe takes.

Run: .venv/bin/python benchmarks/grading.py [--repeats 20]   (prints the figures; asserts nothing)
"""

from __future__ import annotations

import argparse
import importlib
import statistics
import tempfile
import time
from pathlib import Path

import nbformat
import numpy as np
from nbclient import NotebookClient

from grader import checks
from grader.checks import QUESTIONS
from grader.labs.lab3 import LAB
from grader.labs.lab3 import SOLUTION as DEFAULT_SOLUTION
from grader.pipeline import DEFAULT_SEED, grade_notebook
from grader.reference import load_reference

BARE = "import torch\nimport gymnasium as gym\n\nenv = gym.make('CartPole-v1')\nenv.reset(seed=0)"


def run_bare(folder: Path) -> float:
    """Seconds for nbclient to execute a notebook that only imports torch and gymnasium."""
    nb = nbformat.v4.new_notebook(cells=[nbformat.v4.new_code_cell(BARE)])
    nb.metadata["kernelspec"] = {
        "name": "python3",
        "display_name": "Python 3",
        "language": "python",
    }
    started = time.perf_counter()
    NotebookClient(
        nb, kernel_name="python3", resources={"metadata": {"path": str(folder)}}
    ).execute()
    return time.perf_counter() - started


def probe_seconds() -> dict[str, float]:
    """Each question's probe on the reference functions, in this process as the kernel runs it."""
    reference = load_reference(LAB)
    rng = np.random.default_rng(DEFAULT_SEED)
    seconds = {}
    for question in QUESTIONS:
        inputs = checks.make_inputs(question, rng, reference)
        namespace = reference.namespace()
        exec("import copy\nimport random\n\nimport numpy as np\nimport torch", namespace)
        probe = importlib.import_module(f"grader.kernel_side.{question.lower()}").probe
        started = time.perf_counter()
        probe(namespace, inputs)
        seconds[question] = time.perf_counter() - started
    return seconds


def run_grade() -> tuple[float, float]:
    started = time.perf_counter()
    results = grade_notebook(DEFAULT_SOLUTION)
    return time.perf_counter() - started, results.score


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeats", type=int, default=20)
    args = parser.parse_args()
    bare, graded, scores = [], [], []
    with tempfile.TemporaryDirectory() as folder:
        for i in range(args.repeats):
            bare.append(run_bare(Path(folder)))  # alternate, so both see the same machine load
            seconds, score = run_grade()
            graded.append(seconds)
            scores.append(score)
            print(
                f"run {i + 1:2d}: bare notebook {bare[-1]:.2f} s, grade {seconds:.2f} s, score {score:g}"
            )
    bare_median, grade_median = statistics.median(bare), statistics.median(graded)
    print(
        f"median: bare notebook {bare_median:.2f} s, grading the solution {grade_median:.2f} s "
        f"= {grade_median / bare_median:.2f}x (target <= 2x)"
    )
    print(f"scores over {len(scores)} gradings: {sorted(set(scores))} (target: one value)")
    probes = probe_seconds()
    print(
        "probes, in-process on the reference: "
        + ", ".join(f"{q} {t:.2f} s" for q, t in probes.items())
    )


if __name__ == "__main__":
    main()
