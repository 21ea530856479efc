"""A class of real, varied submissions, as a course export has it (one folder per student, the
notebook in each): the solution, single honest mistakes in Q2, Q4, Q5 and Q6, a stubbed function,
a cell that raises, a cell with a syntax error, the written answers left blank or in a student's own
words. Every notebook is the solution of this checkout changed by tests/corpus.py's helpers, and
grades quickly (no hang, no flood) and deterministically.

Issue 31: tests/test_class_reports.py grades it with today's grader and compares each report with
its golden one, made with the grader before the speed work (tests/fixtures/class-reports/, see its
README.md); benchmarks/whole_process.py grades `copies` of it as its class of varied submissions.

Re-make the golden reports (when a report legitimately changes):
    .venv/bin/python tests/varied_class.py --regenerate [--checkout OTHER_CHECKOUT]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import nbformat

sys.path.insert(0, str(Path(__file__).resolve().parent))  # (run as a script or imported)
from corpus import make_submission, mutated, without_body  # noqa: E402
from lab3 import DEFAULT_STUDENT, NOTEBOOK_NAME, REPO_ROOT  # noqa: E402

from grader.batch.discovery import output_stem  # noqa: E402

FIXTURES = Path(__file__).resolve().parent / "fixtures" / "class-reports"
# Of a report's `execution`: what a second grading of the same notebook changes.
TIMINGS = ("seconds", "resources")

# What students write in their own words, some of it too short for the question's minimum.
OWN_WORDS = {
    "Q5.believable": (
        "Mostly yes. The predicted cart and pole follow the true ones closely for the first part "
        "of the episode, and then the prediction slowly drifts because its errors add up."
    ),
    "Q5.p_random": "Yes, a bit.",
    "Q5.uses": (
        "A learned model can be used for planning: try actions in the model before taking them "
        "in the real environment, which is cheaper and safer than trying them for real."
    ),
    "Q6.best_loss": "The MSE, because it is the smoothest.",
}


def _answer_cells(nb: nbformat.NotebookNode) -> dict[str, nbformat.NotebookNode]:
    """The notebook's written answers' cells, by answer id."""
    return {
        c.metadata["lab"]["answer"]: c
        for c in nb.cells
        if c.cell_type == "markdown" and "answer" in c.metadata.get("lab", {})
    }


def _blank_answers(path: Path) -> None:
    """Every written answer as the student notebook hands it out: its placeholder only."""
    nb = nbformat.read(path, as_version=4)
    placeholders = _answer_cells(nbformat.read(DEFAULT_STUDENT, as_version=4))
    for answer_id, cell in _answer_cells(nb).items():
        cell.source = placeholders[answer_id].source
    nbformat.write(nb, path)


def _own_words(path: Path) -> None:
    """Some written answers in a student's own words, the others left as handed out."""
    _blank_answers(path)
    nb = nbformat.read(path, as_version=4)
    for answer_id, cell in _answer_cells(nb).items():
        if answer_id in OWN_WORDS:
            cell.source = OWN_WORDS[answer_id]
    nbformat.write(nb, path)


# student -> (the functions changed: name -> source, cells added after the imports, a last touch)
Case = tuple[dict[str, str], list[str], Callable[[Path], None] | None]


def cases() -> dict[str, Case]:
    """The class, by student folder (the sources are read from this checkout's solution)."""
    return {
        # The solution, with its model answers in the answer cells.
        "s01-solution": ({}, [], None),
        # Q2: the sensible action's sign flipped; the answers left as handed out.
        "s02-wrong-sign": (
            {
                "simple_policy": mutated(
                    "simple_policy", "1 if theta > 0 else 0", "0 if theta > 0 else 1"
                )
            },
            [],
            _blank_answers,
        ),
        # Q4: the state stored after the step instead of before it; answers in own words.
        "s03-state-after-step": (
            {
                "collect_data": mutated(
                    "collect_data", "states.append(state)", "states.append(next_state)"
                )
            },
            [],
            _own_words,
        ),
        # Q5: the gradients never zeroed, so they accumulate over the steps.
        "s04-no-zero-grad": (
            {"train_step": mutated("train_step", "optimiser.zero_grad()", "pass")},
            [],
            None,
        ),
        # Q6: the squared errors summed, not averaged.
        "s05-summed-mse": ({"mse_loss": mutated("mse_loss", ".mean()", ".sum()")}, [], None),
        # Q6: custom_loss left as a stub (it returns None).
        "s06-stubbed-custom-loss": ({"custom_loss": without_body("custom_loss")}, [], None),
        # A cell that raises, right after the imports (a student's leftover experiment).
        "s07-cell-raises": (
            {},
            ["values = [1, 2, 3]\nprint('the fourth value:', values[3])"],
            None,
        ),
        # Q4: a syntax error in collect_data's cell (a colon forgotten): nothing in it defined.
        "s08-syntax-error": (
            {"collect_data": mutated("collect_data", "while not done:", "while not done")},
            [],
            None,
        ),
    }


def write_varied_class(folder: Path, copies: int = 1) -> list[Path]:
    """Write the class under `folder` (`<student>/lab3.ipynb`), `copies` times over (the second
    copy's students are `c01-...`, and so on): the notebooks written, in the order of cases()."""
    written = []
    for copy in range(copies):
        for student, (functions, early, touch) in cases().items():
            name = student if copy == 0 else f"c{copy:02d}-{student}"
            (folder / name).mkdir(parents=True, exist_ok=True)
            path = make_submission(folder / name, NOTEBOOK_NAME, functions, early_cells=early)
            if touch is not None:
                touch(path)
            written.append(path)
    return written


# ---- the golden reports ---------------------------------------------------------------------------


def normalised(report: dict[str, Any]) -> dict[str, Any]:
    """A report without what a second grading of the same notebook changes, its `execution`'s
    timings (seconds, resources), and with the cgroup version of what held its limits made
    "cgroup" (the machine's kernel, not the grader, says 1 or 2). Nothing else varies: two
    gradings of the class give the same bytes otherwise (the reports hold no absolute path)."""
    data = json.loads(json.dumps(report))
    execution = data.get("execution", {})
    for name in TIMINGS:
        execution.pop(name, None)
    limits = execution.get("limits") or {}
    if str(limits.get("held_by", "")).startswith("cgroup"):
        limits["held_by"] = "cgroup"
    return data


def outputs_of(out: Path, student: str) -> tuple[Path, Path]:
    """The batch's report and feedback page of one student's notebook."""
    stem = output_stem(f"{student}/{NOTEBOOK_NAME}")
    return out / f"{stem}.json", out / f"{stem}.md"


def grade_class(folder: Path, out: Path, checkout: Path = REPO_ROOT, jobs: int = 2) -> None:
    """`python -m grader batch folder --out out -j jobs` with `checkout`'s grader, run from it."""
    env = {**os.environ, "SDL_VIDEODRIVER": "dummy", "MPLBACKEND": "Agg"}
    if checkout.resolve() != REPO_ROOT.resolve():
        env["PYTHONPATH"] = str(checkout.resolve())
    argv = [sys.executable, "-m", "grader", "batch", str(folder), "--out", str(out)]
    done = subprocess.run(
        [*argv, "-j", str(jobs)], cwd=checkout, env=env, capture_output=True, text=True, timeout=900
    )
    if done.returncode != 0:
        raise SystemExit(f"the batch exited {done.returncode}:\n{done.stderr[-3000:]}")


def graded(out: Path) -> dict[str, tuple[dict[str, Any], str]]:
    """Each student's report, normalised, and feedback page, as a batch into `out` wrote them."""
    found = {}
    for student in cases():
        report, page = outputs_of(out, student)
        found[student] = (
            normalised(json.loads(report.read_text(encoding="utf-8"))),
            page.read_text(encoding="utf-8"),
        )
    return found


def golden() -> dict[str, tuple[dict[str, Any], str]]:
    """The golden reports and feedback pages, by student."""
    return {
        student: (
            json.loads((FIXTURES / f"{student}.json").read_text(encoding="utf-8")),
            (FIXTURES / f"{student}.md").read_text(encoding="utf-8"),
        )
        for student in cases()
    }


def regenerate(checkout: Path = REPO_ROOT) -> None:
    """Grade the class with `checkout`'s grader and write its reports as the golden ones."""
    with tempfile.TemporaryDirectory(prefix="varied-class-") as tmp:
        folder, out = Path(tmp) / "class", Path(tmp) / "out"
        write_varied_class(folder)
        grade_class(folder, out, checkout)
        reports = graded(out)
    FIXTURES.mkdir(parents=True, exist_ok=True)
    for old in [*FIXTURES.glob("*.json"), *FIXTURES.glob("*.md")]:
        if old.name != "README.md":
            old.unlink()
    for student, (report, page) in reports.items():
        text = json.dumps(report, indent=1, sort_keys=True, ensure_ascii=False) + "\n"
        (FIXTURES / f"{student}.json").write_text(text, encoding="utf-8")
        (FIXTURES / f"{student}.md").write_text(page, encoding="utf-8")
        print(f"{student}: score {report['score']:g}, {report['execution']['status']}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--regenerate", action="store_true", help="re-make the golden reports")
    parser.add_argument("--write", type=Path, help="only write the class into this folder")
    parser.add_argument(
        "--checkout", type=Path, default=REPO_ROOT, help="grade with this checkout's grader"
    )
    args = parser.parse_args()
    if args.write:
        for path in write_varied_class(args.write):
            print(path)
    elif args.regenerate:
        regenerate(args.checkout)
    else:
        parser.error("say --regenerate (or --write FOLDER)")


if __name__ == "__main__":
    main()
