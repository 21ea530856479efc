"""How long the written answers' reading pages take for a class: 200 submissions by default, each a
copy of one report with its answers varied (Markdown, math, an attack, unanswered, not found).

    .venv/bin/python benchmarks/answer_pages.py [--submissions 200] [--repeat 3]

Prints the seconds to build every page (pure: reports + declarations -> HTML) and to write them as
`batch` does (the same plus reading the reports back from JSON), best of the repeats."""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

from grader.answers.declared import solution_answers
from grader.answers.pages import Graded, answer_pages
from grader.batch import graded_answers, write_answer_outputs
from grader.labs.lab3 import LAB
from grader.model.results import ExecutionResult, GradingResults, WrittenAnswer

STYLES = (
    "The model **tracks** the true states for about {n} steps, then drifts: $|x - \\hat x| > 0.1$.",
    "No.\n\n* the pole angle diverges after {n} steps\n* the cart position is fine\n\n"
    "See [the plot](https://example.org/{n}).",
    "I think so <script>alert({n})</script> <img src=x onerror=alert(1)> [x](javascript:alert(1))",
    "",  # unanswered
    None,  # not found
    "A longer answer. " * 40 + "Step {n}.",
)


def a_class(size: int) -> list[Graded]:
    out = []
    for n in range(size):
        answers = []
        for i, item in enumerate(LAB.written):
            style = STYLES[(n + i) % len(STYLES)]
            if style is None:
                answers.append(WrittenAnswer(item.id, "the question", "", "not_found"))
            else:
                text = style.format(n=n)
                answers.append(
                    WrittenAnswer(
                        item.id, "the question", text, "answered" if text else "unanswered"
                    )
                )
        results = GradingResults(
            "lab3.ipynb", (), ExecutionResult("ok", 1.0), "bench", tuple(answers)
        )
        out.append(Graded(f"student{n:03d}/lab3.ipynb", results))
    return out


def main() -> None:
    args = argparse.ArgumentParser()
    args.add_argument("--submissions", type=int, default=200)
    args.add_argument("--repeat", type=int, default=3)
    options = args.parse_args()
    specs = solution_answers(LAB.solution_path)[0]
    graded = a_class(options.submissions)
    reports = [(g.relative, json.loads(json.dumps(g.results.to_dict()))) for g in graded]
    build, write = [], []
    for _ in range(options.repeat):
        started = time.perf_counter()
        pages = answer_pages(specs, graded, True, LAB)
        build.append(time.perf_counter() - started)
        with tempfile.TemporaryDirectory() as folder:
            started = time.perf_counter()
            write_answer_outputs(graded_answers(reports, LAB), Path(folder), True, LAB)
            write.append(time.perf_counter() - started)
    size = sum(len(p) for p in pages.values())
    print(
        f"{options.submissions} submissions, {len(pages)} pages ({size / 1e6:.1f} MB): "
        f"built in {min(build):.3f} s; read back and written as batch does in {min(write):.3f} s "
        f"(best of {options.repeat})"
    )


if __name__ == "__main__":
    main()
