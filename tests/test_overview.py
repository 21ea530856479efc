"""The class overview page, `OUT/index.html`: the score distribution (the final score where a
course file gives one), pass rates, the submissions not attempted or not graded apart, the
mistakes the checks named ranked by how many submissions made them (linking to their feedback
pages), what went wrong in running the notebooks, and the slowest and heaviest submissions.
Reports are made up here: the page reads nothing but them (and the TA's merged scores)."""

from __future__ import annotations

import csv
import json
import re
from dataclasses import replace
from html.parser import HTMLParser
from pathlib import Path
from typing import Any

from lab3 import LAB

from grader.answers import manual
from grader.batch import gradebook_row, output_stem
from grader.batch.overview import write_overview
from grader.model.results import GradingResults, WrittenAnswer
from grader.reports.overview import ClassEntry, histogram_svg, mistake_of, overview_html

SIGN = "simple_policy pushes left when the pole leans right: check the sign of the angle"


def report(
    score: float,
    failed: dict[str, str] | None = None,
    late: dict[str, Any] | None = None,
    **execution: Any,
) -> GradingResults:
    """A report in which every test passed but those in `failed` (test name -> feedback), read
    back as the page reads it. Its score is `score` where the passed tests' points come to more
    (taken off the last passed tests, their status kept, as a partly right answer loses part of
    a test's points), else those points."""
    failed = failed or {}
    excess = sum(t.points for q in LAB.questions for t in q.tests if t.name not in failed) - score
    questions = []
    for question in reversed(LAB.questions):
        tests = []
        for t in reversed(question.tests):
            got = 0.0 if t.name in failed else t.points
            taken = min(got, max(excess, 0.0))
            excess -= taken
            tests.insert(
                0,
                {
                    "name": t.name,
                    "score": got - taken,
                    "max_score": t.points,
                    "status": "failed" if t.name in failed else "passed",
                    "feedback": failed.get(t.name, ""),
                    "hidden": t.hidden,
                },
            )
        questions.insert(0, {"id": question.id, "tests": tests})
    run = {"status": "ok", "isolation": "bwrap", "seconds": 5.0, "skipped_cells": [], "errors": []}
    run.update(execution)
    data = {"submission": "lab3.ipynb", "questions": questions, "execution": run}
    return GradingResults.from_dict(data | ({"late": late} if late else {}))


FIRST_TEST = LAB.questions[0].tests[0].name


def entry(name: str, data: GradingResults) -> ClassEntry:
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
    row = "e.g. row 3: from [0.1, -0.2, 0.3, 0.4] action 1 leads to '<b>' and (1.5, 2)"
    assert mistake_of(row) == "e.g. row …: from … action … leads to … and …"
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
    entries = [entry("a.ipynb", report(9.75, {FIRST_TEST: SIGN})), entry("b.ipynb", report(10))]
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


def every_test(feedback: str) -> dict[str, str]:
    """Every test of the lab failed with `feedback` ("{function}" is each test's function)."""
    return {t.name: feedback.format(function=t.function) for q in LAB.questions for t in q.tests}


NOT_DONE = "{function} is not implemented yet (it raises NotImplementedError)"
PDF = "lab3.pdf is not a notebook (.ipynb): submit the notebook itself"
Q5 = LAB.question("Q5")
STEP_TESTS = [t.name for t in Q5.tests if t.function == "train_step"]


def section(html: str, heading: str) -> str:
    start = html.index(f"<h2>{heading}")
    return html[start : html.index("<h2>", start + 1)]


def rows(part: str) -> list[str]:
    return re.findall(r"<tr>(.*?)</tr>", part)[1:]  # (the header left out)


def swamped_class() -> list[ClassEntry]:
    """A blank, a file that is not a notebook and a grader's failure beside real mistakes: three
    made the same mistake in two tests each, one left train_step a stub, one is right."""
    pdf = every_test(f"not graded: {PDF}")
    wrong_step = {name: "train_step returns None: return the batch loss" for name in STEP_TESTS}
    return [
        entry("blank/lab3.ipynb", report(0, every_test(NOT_DONE), status="cell_errors")),
        entry(
            "pdf/lab3.pdf", report(0, pdf, status="invalid_notebook", message=PDF, isolation="none")
        ),
        entry(
            "broke/lab3.ipynb",
            report(
                0,
                every_test("not graded: internal grader error"),
                status="grader_error",
                message="internal grader error (KeyError: 'x'); tell a TA",
            ),
        ),
        *(entry(f"s{i}/lab3.ipynb", report(8.5, wrong_step)) for i in range(3)),
        entry(
            "stub/lab3.ipynb",
            report(8.25, {n: NOT_DONE.format(function="train_step") for n in STEP_TESTS}),
        ),
        entry("right/lab3.ipynb", report(10)),
    ]


def test_the_blank_and_the_ungraded_are_a_short_list_apart_from_the_mistakes():
    html = overview_html(swamped_class(), LAB)
    apart = section(html, "Not attempted or not graded")
    listed = {row.split("</td>")[0]: Page(row).links for row in rows(apart)}
    assert len(listed) == 3, listed  # one row a reason: not 40 rows, one a test
    assert {tuple(links) for links in listed.values()} == {
        ("blank__lab3.ipynb.html",),
        ("pdf__lab3.pdf.html",),
        ("broke__lab3.ipynb.html",),
    }
    why = " ".join(listed)
    assert "not attempted" in why and "status: invalid_notebook" in why
    assert "status: grader_error" in why and "not a notebook" in why
    assert "8 submissions graded (3 of them not attempted or not gradable" in html
    assert "the file is not a notebook (.ipynb)" in why  # one reason, whatever the file's name
    mistakes = section(html, "Mistakes")
    for page in ("blank__", "pdf__", "broke__", "right__"):
        assert page not in mistakes, page


def test_pass_rates_count_the_attempted_and_graded_only_and_say_so():
    html = overview_html(swamped_class(), LAB)
    table = section(html, "Questions and tests")
    assert "Of the 5 submissions attempted and graded (the 3 not attempted or not graded" in table
    # the three set aside scored 0 everywhere: counted, no question would read 5 / 8
    for question in LAB.questions:
        assert re.search(rf"<th>{question.id}</th><td>all tests</td><td[^>]*>\d / 5</td>", table)


def test_a_mistake_is_one_row_counted_in_submissions_however_many_tests_it_failed():
    mistakes = section(overview_html(swamped_class(), LAB), "Mistakes")
    table = rows(mistakes)
    assert len(table) == 2, table  # two causes, though each failed three tests
    first, second = table
    assert "train_step returns None" in first and first.startswith('<td class="number">3</td>')
    assert Page(first).links == [f"s{i}__lab3.ipynb.html" for i in range(3)]
    assert all(name in first for name in STEP_TESTS)  # the tests it failed, named once each
    assert "train_step is not implemented yet" in second  # a stub among written code: a mistake
    assert second.startswith('<td class="number">1</td>') and Page(second).links == [
        "stub__lab3.ipynb.html"
    ]


def test_a_written_answer_or_code_that_broke_is_an_attempt():
    answered = replace(
        report(0, every_test(NOT_DONE)),
        answers=(WrittenAnswer("Q5.believable", "", "it drifts", "answered"),),
    )
    undefined = "{function} is not defined: keep the function's name and define it at the top level"
    broke = report(
        0,
        every_test(undefined),
        status="cell_errors",
        errors=[{"cell": 14, "kind": "SyntaxError", "message": "invalid"}],
    )
    blank = report(
        0,
        every_test(undefined),
        status="cell_errors",
        errors=[{"cell": 26, "kind": "NameError", "message": "train_states"}],
    )
    html = overview_html(
        [entry("wrote.ipynb", answered), entry("broke.ipynb", broke), entry("blank.ipynb", blank)],
        LAB,
    )
    assert Page(section(html, "Not attempted")).links == ["blank.ipynb.html"]
    assert {"wrote.ipynb.html", "broke.ipynb.html"} <= set(Page(section(html, "Mistakes")).links)


def test_names_keep_their_digits_when_the_numbers_are_taken_out():
    kept = (
        "lab3.ipynb",
        "Q2",
        "mse_loss",
        "x_dot",
        "float32",
        "next_states[i]",
        "log1p",
        "the model's predictions and the student's code",
        "'theta_dot'",
    )
    for name in kept:
        assert name in mistake_of(f"{name} went wrong in 3 of 40 rows, by 1.5e-3"), name
    assert (
        mistake_of("lab3.ipynb has 12 cells; Q2 needs 4.") == "lab3.ipynb has … cells; Q2 needs …."
    )
    html = overview_html(
        [entry("a/lab3.ipynb", report(9, {FIRST_TEST: "in lab3.ipynb cell 7"}))], LAB
    )
    assert "in lab3.ipynb cell …" in section(html, "Mistakes")


def test_a_file_that_never_ran_is_not_listed_as_run_without_bubblewrap():
    html = overview_html(swamped_class() + [entry("open.ipynb", report(10, isolation="none"))], LAB)
    running = html[html.index("<h2>Running") : html.index("<h3>Slowest")]
    isolation = running[running.index("isolation: none") :]
    assert Page(isolation[: isolation.index("</tr>")]).links == ["open.ipynb.html"]
    assert "pdf__" not in running and "broke__" not in running  # never ran / not graded


LATE = {"days": 1, "penalty": 1.0, "final_score": 7.0, "zeroed": False, "why": "one day late"}


def test_with_a_course_file_the_overview_shows_the_gradebooks_final(tmp_path: Path):
    graded = [
        ("late/lab3.ipynb", report(8, late=LATE)),
        ("on-time/lab3.ipynb", report(10, late={"days": 0, "penalty": 0.0})),
        ("too-late/lab3.ipynb", report(9, late={"days": 9, "penalty": 9.0, "zeroed": True})),
        ("unknown/lab3.ipynb", report(7, late={"days": None})),
    ]
    scored = {"Q5.believable": "1", "Q5.p_random": "1", "Q5.uses": "0.5", "Q6.best_loss": "1"}
    header = manual.columns(LAB)
    lines = [",".join(header)]
    lines.append(",".join({"file": "on-time/lab3.ipynb", **scored}.get(c, "") for c in header))
    (tmp_path / manual.MERGED).write_text("\n".join(lines) + "\n", encoding="utf-8")
    html = write_overview(tmp_path, graded, LAB).read_text(encoding="utf-8")
    scores = section(html, "Scores")
    written_max = sum(manual.points_of(LAB).values())
    # The gradebook's own finals: 8 - 1 (written unscored, 0), 10 + 3.5, zeroed; none unknown.
    saved = manual.read(lines[0] + "\n" + lines[1] + "\n", [g[0] for g in graded], LAB)
    finals = [gradebook_row(f, r, LAB, saved.rows.get(f))["final"] for f, r in graded]
    assert finals == ["7", "13.5", "0", ""]
    assert f"mean {(7 + 13.5 + 0) / 3:.2f}, median 7 of {LAB.max_score + written_max:g}" in scores
    assert f"the final score (of {LAB.max_score + written_max:g})" in scores  # the caption
    assert "The automatic score alone: mean 8.50" in scores
    assert "1 have no final" in scores and "2 have written answers not scored yet" in scores
    bars = re.findall(r"<title>[^<]*: (\d+)</title>", scores)
    assert sum(int(n) for n in bars) == 3  # the three finals, not the automatic four


def test_without_a_course_file_it_says_it_shows_the_automatic_score(tmp_path: Path):
    html = write_overview(tmp_path, [("a.ipynb", report(8)), ("b.ipynb", report(10))], LAB)
    scores = section(html.read_text(encoding="utf-8"), "Scores")
    assert "The automatic score: mean 9.00" in scores and "final" not in scores


def test_the_gradebook_verb_rewrites_the_overview_with_the_ta_s_merged_scores(tmp_path: Path):
    from answer_fakes import run, submission

    from grader.cli import gradebook as gradebook_cli

    folder, out = tmp_path / "in", tmp_path / "graded"
    for name in ("alice/lab3.ipynb", "bob/lab3.ipynb"):
        submission(folder / name, {"Q5.believable": "it drifts"})
    assert run(folder, out, jobs=2).count("graded") == 2
    for name in ("alice/lab3.ipynb", "bob/lab3.ipynb"):  # as a course file's batch stamps them
        path = out / f"{output_stem(name)}.json"
        stamped = dict(json.loads(path.read_text(encoding="utf-8")), late=LATE)
        path.write_text(json.dumps(stamped), encoding="utf-8")
    assert gradebook_cli.main([str(out)], LAB) == 0
    before = section((out / "index.html").read_text(encoding="utf-8"), "Scores")
    assert f"median {LAB.max_score - 1:g} of" in before and "2 have written answers not" in before
    sheet = out / manual.MANUAL  # the TA scores every written answer 1
    with sheet.open(encoding="utf-8", newline="") as source:
        rows = [row | {q: "1" for q in manual.scored_ids(LAB)} for row in csv.DictReader(source)]
    with sheet.open("w", encoding="utf-8", newline="") as sink:
        writer = csv.DictWriter(sink, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    assert gradebook_cli.main([str(out), "--manual", str(sheet)], LAB) == 0
    after = section((out / "index.html").read_text(encoding="utf-8"), "Scores")
    written = sum(manual.points_of(LAB).values())
    assert f"median {LAB.max_score + written - 1:g} of {LAB.max_score + written:g}" in after
    assert "not scored yet" not in after
