"""Issue 30's figures: each flood and hang scenario (tests/floods_and_hangs.py) graded by
`python -m grader grade` in a process of its own, its peak resident memory read from outside
(/proc/PID/status VmHWM, polled), its wall time and score, against a correct notebook's.

Run: .venv/bin/python benchmarks/hangs_and_floods.py [--size MB] [SCENARIO ...]
(the floods are 3 GB by default; prints the figures, asserts nothing)
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
from floods_and_hangs import MB, SCENARIOS, peak_kib, submission  # noqa: E402


def measure(path: Path, out: Path) -> dict:
    started = time.monotonic()
    command = [sys.executable, "-m", "grader", "grade", str(path), "--json", str(out)]
    process = subprocess.Popen(command, cwd=ROOT, stdout=subprocess.DEVNULL)
    peak = 0
    while process.poll() is None:
        peak = max(peak, peak_kib(process.pid))
        time.sleep(0.05)
    seconds = time.monotonic() - started
    report = json.loads(out.read_text()) if out.exists() else {}
    execution = report.get("execution", {})
    return {
        "seconds": seconds,
        "peak_mb": peak / 1024,
        "score": report.get("score"),
        "max": report.get("max_score"),
        "status": execution.get("status"),
        "message": execution.get("message", ""),
        "questions": {q["id"]: q["score"] for q in report.get("questions", [])},
    }


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--size", type=int, default=3072, help="MB of each flood")
    parser.add_argument("scenarios", nargs="*", default=list(SCENARIOS))
    args = parser.parse_args()
    names = ["correct", *[s for s in args.scenarios if s != "correct"]]
    with tempfile.TemporaryDirectory() as name:
        folder = Path(name)
        base = None
        for scenario in names:
            sub = folder / scenario
            sub.mkdir()
            path = submission(sub, scenario, args.size * MB)
            figures = measure(path, sub / "report.json")
            base = base or figures
            print(
                f"{scenario:16} {figures['seconds']:7.1f} s  score {figures['score']}/{figures['max']}"
                f"  {figures['questions']}  peak RSS {figures['peak_mb']:7.1f} MB"
                f" ({figures['peak_mb'] - base['peak_mb']:+.1f} vs correct)  {figures['status']}",
                flush=True,
            )
            print(f"{'':16} {figures['message']}", flush=True)


if __name__ == "__main__":
    main()
