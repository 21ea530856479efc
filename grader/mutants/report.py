"""What the mutants tool says: one row a mutant, the problems found (a test that passed a mutant it
is about, a declaration that is wrong or fits nothing, a mutant only hidden tests catch with no
reason given), the table per question, and last the summary line; `--json` writes all of it."""

from __future__ import annotations

import json
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

from grader.atomic import write_atomically
from grader.model.results import QuestionResult
from grader.mutants.run import Graded

VERDICTS = ("public", "hidden", "equivalent", "survived")
SHOWN = {
    "public": "caught by public tests",
    "hidden": "caught only by hidden tests",
    "equivalent": "equivalent",
    "survived": "SURVIVED",
}


@dataclass(frozen=True)
class Summary:
    made: int
    public: int
    hidden: int
    survived: int
    equivalent: int

    def line(self) -> str:
        return (
            f"mutants: {self.made} made, {self.public} caught by public tests, {self.hidden} only "
            f"by hidden tests, {self.survived} survived, {self.equivalent} equivalent"
        )


def summary(results: list[Graded]) -> Summary:
    counts = Counter(g.verdict for g in results)
    return Summary(
        len(results), counts["public"], counts["hidden"], counts["survived"], counts["equivalent"]
    )


def per_question(results: list[Graded]) -> dict[str, Summary]:
    """The table per question: made, caught by public, only hidden, survived, equivalent."""
    questions = dict.fromkeys(g.mutant.question for g in results)
    return {q: summary([g for g in results if g.mutant.question == q]) for q in questions}


def row(g: Graded) -> str:
    """One mutant in one line: its number, question, function, operator, change, the points it
    lost, what caught it, and the tests of its function that still passed."""
    m = g.mutant
    caught = SHOWN[g.verdict]
    if g.verdict in ("public", "hidden"):
        tests = g.caught_public if g.verdict == "public" else g.caught_hidden
        caught += f" ({'; '.join(tests)}{', timed out' if g.timed_out else ''})"
    elif g.verdict == "equivalent":
        caught += f" ({m.equivalent.reason})" if m.equivalent else ""
    passed = (
        f" | still passed: {'; '.join(g.passed)}" if g.passed and g.verdict != "equivalent" else ""
    )
    return (
        f"#{m.number} {m.question} {m.function} [{m.operator}] {m.change.one_line()} | "
        f"-{g.lost:g} | {caught}{passed}"
    )


def problems_of(results: list[Graded]) -> list[str]:
    return [
        f"#{g.mutant.number} {g.mutant.question} {g.mutant.function}: {d}"
        for g in results
        for d in g.defects
    ]


def print_report(
    results: list[Graded],
    baseline: dict[str, QuestionResult],
    declaration_problems: tuple[str, ...],
    seconds: float,
    out: TextIO,
) -> None:
    for q in baseline.values():
        if q.score < q.max_score:
            print(
                f"note: the solution itself scores {q.score:g} of {q.max_score:g} on {q.id}; "
                "mutants are compared with that",
                file=out,
            )
    for g in results:
        print(row(g), file=out)
    problems = [*declaration_problems, *problems_of(results)]
    for problem in problems:
        print(f"problem: {problem}", file=out)
    for question, counts in per_question(results).items():
        print(
            f"{question}: {counts.made} made, {counts.public} public, {counts.hidden} only hidden, "
            f"{counts.survived} survived, {counts.equivalent} equivalent",
            file=out,
        )
    rate = len(results) / seconds * 60 if seconds > 0 else 0.0
    print(f"graded in {seconds:.1f} s ({rate:.0f} mutants a minute)", file=out)
    print(summary(results).line(), file=out)


def as_dict(
    lab: str,
    seed: int,
    results: list[Graded],
    baseline: dict[str, QuestionResult],
    declaration_problems: tuple[str, ...],
    seconds: float,
) -> dict[str, Any]:
    counts = summary(results)
    return {
        "schema": 1,
        "lab": lab,
        "seed": seed,
        "seconds": round(seconds, 3),
        "summary": {
            "made": counts.made,
            "public": counts.public,
            "hidden": counts.hidden,
            "survived": counts.survived,
            "equivalent": counts.equivalent,
        },
        "questions": {
            q: {
                "made": s.made,
                "public": s.public,
                "hidden": s.hidden,
                "survived": s.survived,
                "equivalent": s.equivalent,
                "solution_score": baseline[q].score if q in baseline else None,
                "max_score": baseline[q].max_score if q in baseline else None,
            }
            for q, s in per_question(results).items()
        },
        "problems": [*declaration_problems, *problems_of(results)],
        "mutants": [
            {
                "number": g.mutant.number,
                "question": g.mutant.question,
                "function": g.mutant.function,
                "operator": g.mutant.operator,
                "mistake": g.mutant.mistake is not None,
                "change": g.mutant.change.one_line(),
                "line": g.mutant.change.line,
                "before": list(g.mutant.change.removed),
                "after": list(g.mutant.change.added),
                "source": g.mutant.source,
                "lost": g.lost,
                "verdict": g.verdict,
                "caught_by_public": list(g.caught_public),
                "caught_by_hidden": list(g.caught_hidden),
                "still_passed": list(g.passed),
                "about": list(g.mutant.about),
                "timed_out": g.timed_out,
                "equivalent": g.mutant.equivalent.reason if g.mutant.equivalent else None,
                "hidden_only": g.mutant.hidden_only or None,
                "defects": list(g.defects),
                "seconds": round(g.seconds, 3),
            }
            for g in results
        ],
    }


def write_json(path: Path, report: dict[str, Any]) -> None:
    write_atomically(path, json.dumps(report, indent=2) + "\n")
