"""The class overview page, `OUT/index.html`: the score distribution, pass rates, the mistakes the
checks named ranked by how many made them (linking to their feedback pages), what went wrong in
running the notebooks, and the slowest and heaviest submissions. Reports are made up here: the
page reads nothing but them."""

from __future__ import annotations

import re
from html.parser import HTMLParser
from pathlib import Path
from typing import Any

from lab3 import LAB

from grader.batch import output_stem
from grader.batch.overview import write_overview
from grader.reports.overview import ClassEntry, histogram_svg, mistake_of, overview_html

SIGN = "simple_policy pushes left when the pole leans right: check the sign of the angle"


def report(score: float, failed: dict[str, str] | None = None, **execution: Any) -> dict:
    """A report in which every test passed but those in `failed` (test name -> feedback)."""
    failed = failed or {}
    questions = []
    for question in LAB.questions:
        tests = [
            {
                "name": t.name,
                "score": 0.0 if t.name in failed else t.points,
                "max_score": t.points,
                "status": "failed" if t.name in failed else "passed",
                "feedback": failed.get(t.name, ""),
                "hidden": t.hidden,
            }
            for t in question.tests
        ]
        got = sum(t["score"] for t in tests)
        questions.append({"id": question.id, "score": got, "max_score": question.max_score})
        questions[-1]["tests"] = tests
    run = {"status": "ok", "isolation": "bwrap", "seconds": 5.0, "skipped_cells": []}
    run.update(execution)
    return {"score": score, "max_score": LAB.max_score, "questions": questions, "execution": run}


FIRST_TEST = LAB.questions[0].tests[0].name


def entry(name: str, data: dict) -> ClassEntry:
    return ClassEntry(name, f"{name.replace('/', '__')}.html", data)


class Page(HTMLParser):
    """The page's links, its SVG rectangles and whether it holds any script."""

    def __init__(self, html: str) -> None:
        super().__init__()
        self.links: list[str] = []
        self.bars: list[float] = []
        self.scripts = 0
        self.feed(html)

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        values = dict(attrs)
        if tag == "a":
            self.links.append(values["href"] or "")
        if tag == "rect":
            self.bars.append(float(values["height"] or 0))
        if tag == "script" or any(name.startswith("on") for name, _ in attrs):
            self.scripts += 1


def test_the_histogram_counts_each_score_in_its_band_and_the_maximum_in_the_top_one():
    svg = histogram_svg([0, 0, 4.9, 5, 10], 10, bins=10)
    counts = [int(n) for n in re.findall(r'font-size="12">(\d+)</text>', svg)]
    assert counts == [2, 0, 0, 0, 1, 1, 0, 0, 0, 1]


def test_a_mistake_is_its_feedback_without_the_particulars():
    one = "with p_random=0.5 your policy differed from the rule in 503 of 4000 calls"
    two = "with p_random=0.5 your policy differed from the rule in 17 of 4000 calls"
    assert mistake_of(one) == mistake_of(two)
    assert "503" not in mistake_of(one) and "differed from the rule" in mistake_of(one)
    row = "e.g. row 3: from [0.1, -0.2, 0.3, 0.4] action 1 leads to 'x'"
    assert mistake_of(row) == "e.g. row …: from … action … leads to …"
    assert mistake_of(SIGN) != mistake_of("collect_data must pass its own p_random on")


def test_mistakes_are_ranked_by_how_many_made_them_and_link_to_their_pages():
    entries = [entry(f"s{i}/lab3.ipynb", report(8, {FIRST_TEST: SIGN})) for i in range(3)]
    entries.append(entry("rare/lab3.ipynb", report(9, {FIRST_TEST: "returns 2: not an action"})))
    entries.append(entry("right/lab3.ipynb", report(10)))
    html = overview_html(entries, LAB)
    common, rare = html.index("check the sign of the angle"), html.index("not an action")
    assert common < rare
    row = html[common : html.index("</tr>", common)]
    assert Page(row).links == [f"s{i}__lab3.ipynb.html" for i in range(3)]
    assert "right__lab3.ipynb.html" not in html[html.index("<h2>Mistakes") :].split("<h2>")[1]


def test_pass_rates_per_question_and_per_test():
    entries = [entry("a.ipynb", report(8, {FIRST_TEST: SIGN})), entry("b.ipynb", report(10))]
    html = overview_html(entries, LAB)
    first = LAB.questions[0]
    table = html[html.index("<h2>Questions") : html.index("<h2>Mistakes")]
    assert re.search(rf"<th>{first.id}</th><td>all tests</td><td[^>]*>1 / 2</td>", table)
    assert re.search(rf"<td>{re.escape(FIRST_TEST)}[^<]*</td><td[^>]*>1 / 2</td>", table)
    for question in LAB.questions[1:]:
        assert re.search(rf"<th>{question.id}</th><td>all tests</td><td[^>]*>2 / 2</td>", table)


def test_execution_problems_are_listed_with_links():
    entries = [
        entry("hung.ipynb", report(0, status="timeout")),
        entry("crashed.ipynb", report(3, skipped_cells=[{"cell": 5, "why": "crashed"}])),
        entry("unsandboxed.ipynb", report(10, isolation="none")),
        entry("fine.ipynb", report(10)),
    ]
    html = overview_html(entries, LAB)
    running = html[html.index("<h2>Running") : html.index("<h3>Slowest")]
    for what, page in (
        ("status: timeout", "hung.ipynb.html"),
        ("cells skipped", "crashed.ipynb.html"),
        ("isolation: none", "unsandboxed.ipynb.html"),
    ):
        row = running[running.index(what) : running.index("</tr>", running.index(what))]
        assert Page(row).links == [page], what
    assert "fine.ipynb" not in running


def test_the_slowest_and_heaviest_come_first():
    entries = [
        entry("quick.ipynb", report(10, seconds=2.0, resources={"peak_memory": 100 * 2**20})),
        entry("slow.ipynb", report(10, seconds=90.0, resources={"peak_memory": 50 * 2**20})),
        entry("heavy.ipynb", report(10, seconds=5.0, resources={"peak_memory": 3000 * 2**20})),
    ]
    html = overview_html(entries, LAB)
    slowest = html[html.index("<h3>Slowest") : html.index("<h3>Heaviest")]
    heaviest = html[html.index("<h3>Heaviest") :]
    assert Page(slowest).links[0] == "slow.ipynb.html" and "90.0 s" in slowest
    assert Page(heaviest).links[0] == "heavy.ipynb.html" and "3000 MiB" in heaviest


def test_what_a_submission_wrote_is_shown_inert():
    attack = '<script>alert(1)</script><img src=x onerror="alert(2)">'
    entries = [entry(f"{attack}.ipynb", report(0, {FIRST_TEST: attack}, status=attack))]
    page = Page(overview_html(entries, LAB))
    assert page.scripts == 0


def test_the_batch_writes_it_beside_the_reports_and_its_links_resolve(tmp_path: Path):
    graded = [("a/lab3.ipynb", report(8, {FIRST_TEST: SIGN})), ("b.ipynb", report(10))]
    path = write_overview(tmp_path, graded, LAB)
    assert path == tmp_path / "index.html"
    page = Page(path.read_text(encoding="utf-8"))
    assert max(page.bars) > 0
    feedback = {link for link in page.links if not link.startswith(("answers/", "gradebook"))}
    assert feedback == {f"{output_stem(name)}.html" for name, _ in graded}
