"""Issue 2's figures: how long the solution notebook takes in each mode, and how good its model is.

Run: .venv/bin/python benchmarks/notebook.py   (prints the figures; asserts nothing)
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from notebook_runner import errors_of, execute  # noqa: E402

from grader.labs.lab3 import SOLUTION as DEFAULT_SOLUTION  # noqa: E402


def main() -> None:
    for mode, grading, target in (("grading", True, 8), ("full", False, 60)):
        with tempfile.TemporaryDirectory() as folder:
            started = time.perf_counter()
            nb, quality = execute(DEFAULT_SOLUTION, Path(folder), grading, "MODEL_QUALITY")
            seconds = time.perf_counter() - started
        print(f"{mode:8s} mode: {seconds:5.1f} s (target < {target} s), errors: {errors_of(nb)}")
        print(
            f"          held-out one-step MSE {quality['held_out_mse']:.2e} "
            f"(predict no change {quality['baseline_mse']:.2e}); "
            f"open-loop tracked {quality['tracked']:.0%} of held-out episodes "
            "(angle within 0.05 rad, position within 0.1 m, whole episode)"
        )


if __name__ == "__main__":
    main()
