"""Issue 23's figure for the class overview: seconds to write `index.html` for a class of 1,000.

The reports are copies of one real report (graded here first: the solution notebook), a quarter of
them with a test failed and feedback whose numbers differ from copy to copy, some timed out, one
in 40 blank (every function a stub) and one in 40 not a notebook; with `--course` each carries a
late policy's verdict, so the page shows the gradebook's final (the TA's merged scores read too).

    .venv/bin/python benchmarks/overview.py [--class-size 1000] [--course]
"""

from __future__ import annotations

import argparse
import copy
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from grader.batch.overview import write_overview
from grader.model.lab import load_lab

ROOT = Path(__file__).resolve().parents[1]
SOLUTION = ROOT / "solutions" / "lab3_solution.ipynb"


def graded_report(tmp: Path) -> dict:
    report = tmp / "solution.json"
    command = [sys.executable, "-m", "grader", "grade", str(SOLUTION), "--json", str(report)]
    subprocess.run(command, cwd=ROOT, check=True, capture_output=True)
    return json.loads(report.read_text(encoding="utf-8"))


def variant(report: dict, i: int, course: bool) -> dict:
    out = copy.deepcopy(report)
    if course:
        out["late"] = {"days": i % 3, "penalty": float(i % 3), "zeroed": False}
    if i % 40 in (1, 2):  # blank: every function a stub; or not a notebook at all
        stub = "{} is not implemented yet (it raises NotImplementedError)"
        why = f"not graded: s{i:04d}.pdf is not a notebook (.ipynb): submit the notebook itself"
        for question in out["questions"]:
            question["score"] = 0.0
            for test in question["tests"]:
                function = test["name"].split(":")[0] if ":" in test["name"] else "simple_policy"
                feedback = stub.format(function) if i % 40 == 1 else why
                test.update(status="error", score=0.0, feedback=feedback)
        out["score"] = 0.0
        if i % 40 == 2:
            out["execution"].update(status="invalid_notebook", message=why[len("not graded: ") :])
        return out
    if i % 4 == 3:  # a failed test, its feedback's numbers the student's own
        test = out["questions"][0]["tests"][1]
        test.update(status="failed", score=0.0)
        test["feedback"] = f"with p_random=0 your policy pushed left in {i % 97} of 400 states"
        out["score"] -= test["max_score"]
    if i % 50 == 0:
        out["execution"]["status"] = "timeout"
    out["execution"]["seconds"] = 3.0 + (i % 13)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--class-size", type=int, default=1000)
    parser.add_argument("--course", action="store_true", help="with a late policy: the final")
    args = parser.parse_args()
    lab = load_lab()
    _ = lab.questions  # (imports the question modules: not the page's time)
    with tempfile.TemporaryDirectory(prefix="overview-") as name:
        tmp = Path(name)
        report = graded_report(tmp)
        graded = [
            (f"s{i:04d}/lab3.ipynb", variant(report, i, args.course))
            for i in range(args.class_size)
        ]
        started = time.monotonic()
        page = write_overview(tmp, graded, lab)
        seconds = time.monotonic() - started
        size = page.stat().st_size
    shown = "final" if args.course else "automatic"
    print(
        f"class overview of {args.class_size} ({shown} score): {seconds:.2f} s, "
        f"{size / 1024:.0f} KiB"
    )


if __name__ == "__main__":
    main()
