"""The similarity check by pair of students (issue 23, item 2; issue 32, item 2): one row a pair
with the functions they share and the evidence summed over them, ranked; the textbook (the
solution's code, the starter code, what much of the class wrote) is no evidence between two
students, and a pair that both match the solution is listed apart; each disguised copy of the
corpus's class is found (renamed, reformatted, padded with dead statements, two functions
transplanted) and no independent pair is; the page shows the students' own code side by side
with their names, or keys with --anonymous, and is inert whatever the code holds. Graded folders
are made here (a meta, a report and the recorded code each): no kernel, but in the last test."""

from __future__ import annotations

import csv
import html
import itertools
import json
import random
import re
from pathlib import Path

import nbformat
import numpy as np
import pytest
from answer_fakes import run as fake_batch
from similarity_corpus import (
    COPIES,
    DISGUISES,
    FUNCTIONS,
    STUDENTS,
    TEXTBOOK_PAIRS,
    TRANSPLANTED,
    commented,
    copy_of,
    disguised,
    disguised_class,
    independent,
    notebook_of,
    padded,
    renamed,
    split_cells,
    textbook,
    textbook_class,
    variant,
)

from grader.answers.pages import keys_for
from grader.batch import similarity
from grader.batch.similarity import (
    CODE,
    COLUMNS,
    Entry,
    Settings,
    code_cells,
    graded_sources,
    marks_in_own_text,
    normalised,
    pair_counts,
    record_code,
    similar_pairs,
    solution_code,
    starter_code,
)
from grader.cli import main as grader_main
from grader.model.lab import load_lab

LAB = load_lab()
STARTER, SOLUTION = starter_code(LAB), solution_code(LAB)
NO_DISCOUNT = Settings(common_min=10**9)  # (with solution=(): nothing is the textbook)
HOSTILE = '''def train_model(model, optimiser, loss_fn, inputs, targets, num_epochs, batch_size):
    """</pre><script>alert(1)</script> "quoted" & 'single' <b>bold</b>"""
    marker = "</pre><script>alert(1)</script>"
    history = []
    for epoch in range(num_epochs):
        order = torch.randperm(len(inputs))
        losses = [train_step(model, optimiser, loss_fn, inputs[order[i:i + batch_size]],
                             targets[order[i:i + batch_size]]) for i in range(0, len(inputs), batch_size)]
        history.append(sum(losses) / len(losses) + 0 * len(marker))
    return history
'''


def entry(name: str, cells: list[str]) -> Entry:
    return Entry(name, name.replace("/", "_"), graded_sources(cells, FUNCTIONS))


def entries_of(students: dict[str, dict[str, str]]) -> list[Entry]:
    return [entry(s, list(code.values())) for s, code in students.items()]


def pair(a: str, b: str) -> tuple[str, str]:
    return (a, b) if a < b else (b, a)


def listed(comparison, kind: str = "shared code") -> dict[tuple[str, str], object]:
    return {pair(p.a.relative, p.b.relative): p for p in comparison.pairs if p.kind == kind}


def compare(entries, functions=FUNCTIONS, solution=SOLUTION, settings=None):
    return similar_pairs(entries, functions, STARTER, solution, settings or Settings())


# ---- the corpus and its class -----------------------------------------------------------------


@pytest.mark.parametrize("function", FUNCTIONS)
def test_the_corpus_has_ten_or_more_independent_implementations_of_each_function(function):
    students = independent(function)
    assert len(students) >= 10
    defined = [graded_sources([c], FUNCTIONS)[function] for c in students.values()]
    assert all(f"def {function}(" in d for d in defined)
    assert len({renamed(d) for d in defined}) == len(defined)  # no two alike but for names


@pytest.fixture(scope="module")
def copied_class():
    """The class of twelve with its disguised copies, compared once."""
    students, copies = disguised_class()
    return students, copies, compare(entries_of(students))


@pytest.mark.parametrize("copy", COPIES, ids=lambda c: f"{c.original}-{c.how}")
def test_each_disguised_copy_of_the_class_is_found(copied_class, copy):
    _, _, comparison = copied_class
    found = listed(comparison).get(pair(copy.original, copy.copier))
    assert found is not None, f"{copy.copier}'s copy of {copy.original} ({copy.how}) not found"
    if copy.functions == TRANSPLANTED:  # only what was transplanted is alike
        assert set(found.function_names) == set(TRANSPLANTED)
    else:  # a whole notebook: the functions with code of their own (alice: train_step is the
        assert len(found.function_names) >= 4  # solution's, mse_loss a one-line answer)
    assert found.evidence == pytest.approx(sum(f.evidence for f in found.functions))


def test_no_independent_pair_of_the_class_is_listed(copied_class):
    students, copies, comparison = copied_class
    planted = {pair(c.original, c.copier) for c in copies}
    assert set(listed(comparison)) == planted
    assert not listed(comparison, "matches the solution")
    assert len(list(itertools.combinations(students, 2))) - len(planted) == 145


def test_a_small_class_of_rings_is_found_whole():
    """Four students' notebooks, each copied by two more (disguised each their own way), a class
    of twelve: every ring of three is found (what a third of the class has is not 'the class'),
    and no pair across two rings."""
    originals = ("alice", "chen", "emeka", "ivan")
    ways = [h for h in DISGUISES if h != "two functions transplanted"]
    students = {s: notebook_of(s) for s in originals}
    for n, s in enumerate(originals):
        for k in range(2):
            how = ways[(2 * n + k) % len(ways)]
            students[f"{s}-{k}"] = {
                f: disguised(how, c, 10 * n + k) for f, c in students[s].items()
            }
    found = set(listed(compare(entries_of(students))))
    rings = {
        pair(a, b) for s in originals for a, b in itertools.combinations((s, f"{s}-0", f"{s}-1"), 2)
    }
    assert found == rings


def test_a_copy_is_found_however_it_was_disguised():
    original = notebook_of("chen")  # collect_data with a helper, its own train_model...
    disguises = {
        "renamed": {f: renamed(c, "r") for f, c in original.items()},
        "commented": {f: copy_of(c) for f, c in original.items()},
        "cells reversed": {f: "\n\n".join(split_cells(c)) for f, c in original.items()},
        "padded": {f: padded(c, 7) for f, c in original.items()},
    }
    for how, code in disguises.items():
        students = {s: notebook_of(s) for s in STUDENTS} | {how: code}
        assert pair("chen", how) in listed(compare(entries_of(students))), how


# ---- the textbook is no evidence --------------------------------------------------------------


def test_independent_pairs_sharing_the_textbook_five_line_train_step_are_not_listed():
    """Two students who both wrote the lecture's train_step (the solution's five lines, their
    own names and comments) and nothing else alike: not a pair to look at. Without the discount
    the old rule (one function enough) listed it."""
    students = {s: notebook_of(s) for s in STUDENTS}
    steps = textbook("step")
    students["kofi"]["train_step"], students["lena"]["train_step"] = (
        steps["step_a"],
        steps["step_b"],
    )
    entries = entries_of(students)
    assert pair("kofi", "lena") not in listed(compare(entries))
    old = compare(entries, solution=(), settings=Settings(min_shared=20, common_min=10**9))
    assert pair("kofi", "lena") in listed(old)  # the test can fail: that pair is alike


def test_the_textbooks_short_functions_written_alike_are_not_listed():
    """Three pairs write the textbook (alice and bilal its train_step, simple_policy and
    mse_loss; chen and dana, emeka and farah its train_step in other orders): none is listed.
    The solution's discount is what keeps alice and bilal out."""
    entries = entries_of(textbook_class())
    textbook_pairs = {pair(a, b) for a, b, _ in TEXTBOOK_PAIRS}
    comparison = compare(entries)
    assert not listed(comparison) and not listed(comparison, "matches the solution")
    without = compare(entries, solution=(), settings=NO_DISCOUNT)
    assert set(listed(without)) & textbook_pairs == {pair("alice", "bilal")}


def test_code_the_class_shares_is_no_evidence_but_two_who_share_it_are_listed():
    shared = independent("train_model")["dana"]
    everyone = {s: notebook_of(s) | {"train_model": renamed(shared, s)} for s in STUDENTS}
    assert not listed(compare(entries_of(everyone)))
    two = {s: notebook_of(s) for s in STUDENTS if s not in ("dana", "ivan", "kofi")}
    two["x"] = notebook_of("ivan") | {"train_model": shared}
    two["y"] = notebook_of("kofi") | {"train_model": renamed(shared)}
    assert set(listed(compare(entries_of(two)))) == {pair("x", "y")}


def test_the_starter_code_is_left_out():
    """Two submissions that left the stubs as they were, with the student notebook's provided
    cells: the same text, nothing of their own."""
    cells = list(code_cells(LAB.student_path))
    entries = [entry("a", cells), entry("b", cells)]
    assert all(e.code["collect_data"] for e in entries)
    comparison = compare(entries)
    assert comparison.pairs == []


def test_a_pair_that_both_match_the_solution_is_listed_apart():
    """Two students who both handed in the solution's code (one of them renamed and commented)
    are not a copy between them, but worth knowing: listed apart, as matching the solution."""
    solution = graded_sources(list(SOLUTION), FUNCTIONS)
    students = {s: notebook_of(s) for s in STUDENTS}
    students["leak-1"] = dict(solution)
    students["leak-2"] = {f: commented(renamed(c, "z")) for f, c in solution.items()}
    comparison = compare(entries_of(students))
    assert pair("leak-1", "leak-2") not in listed(comparison)
    apart = listed(comparison, "matches the solution")
    assert set(apart) == {pair("leak-1", "leak-2")}
    leak = apart[pair("leak-1", "leak-2")]
    assert {"collect_data", "train_model"} <= set(leak.function_names)
    assert all(f.both_match_solution for f in leak.functions)
    assert comparison.matching_solution["collect_data"] == 2
    # without the discount, the same two would be a copy
    assert pair("leak-1", "leak-2") in listed(compare(entries_of(students), solution=()))


def test_the_page_and_the_csv_list_the_pairs_that_match_the_solution_apart(tmp_path):
    solution = graded_sources(list(SOLUTION), FUNCTIONS)
    sources: dict = {f"{s}.ipynb": notebook_of(s) for s in STUDENTS}
    sources["leak-1.ipynb"] = solution
    sources["leak-2.ipynb"] = {f: commented(renamed(c, "z")) for f, c in solution.items()}
    out = graded_folder(tmp_path / "g", sources)
    assert grader_main(["similarity", str(out)]) == 0
    (row,) = rows_of(out)
    assert row["kind"] == "matches the solution" and {row["a"], row["b"]} == {
        "leak-1.ipynb",
        "leak-2.ipynb",
    }
    page = (out / "similarity.html").read_text(encoding="utf-8")
    apart = page[page.index("<h2>Pairs that both match the solution</h2>") :]
    assert "No pair of submissions shares enough code of its own" in page
    assert 'class="pair"' in apart and "leak-2.ipynb" in apart
    assert '<mark class="solution">' in apart


# ---- by pair ----------------------------------------------------------------------------------


def test_one_row_per_pair_ranked_by_the_evidence_summed_over_its_functions():
    """A copier of five of alice's functions and one who took bilal's collect_data alone: two
    rows, the five-function pair first, each with its functions and their evidence summed."""
    students = {s: notebook_of(s) for s in STUDENTS}
    five = [f for f in FUNCTIONS if f != "mse_loss"]
    students["five"] = notebook_of("alice") | {f: copy_of(notebook_of("alice")[f]) for f in five}
    students["five"] = {f: c for f, c in students["five"].items()}
    students["five"]["mse_loss"] = independent("mse_loss")["goran"]  # their own
    students["one"] = notebook_of("kofi") | {
        "collect_data": renamed(notebook_of("bilal")["collect_data"])
    }
    students.pop("kofi")
    comparison = compare(entries_of(students))
    rows = [pair(p.a.relative, p.b.relative) for p in comparison.pairs]
    assert rows == [pair("alice", "five"), pair("bilal", "one")]  # one row each, ranked
    first, second = comparison.pairs
    assert len(first.functions) >= 4 and second.function_names == ("collect_data",)
    assert first.evidence > second.evidence
    for p in comparison.pairs:
        assert p.evidence == pytest.approx(sum(f.evidence for f in p.functions))
        assert list(p.functions) == sorted(p.functions, key=lambda f: -f.evidence)


def test_one_short_function_alike_is_not_enough_but_two_are():
    """chen's train_step and custom_loss are short: a student who took one of them is not
    listed (it could be the textbook); one who took both is."""
    students = {s: notebook_of(s) for s in STUDENTS if s != "kofi"}
    chen = notebook_of("chen")
    students["x"] = notebook_of("kofi") | {"train_step": renamed(chen["train_step"], "q")}
    assert pair("chen", "x") not in listed(compare(entries_of(students)))
    students["x"]["custom_loss"] = renamed(chen["custom_loss"], "q")
    found = listed(compare(entries_of(students)))[pair("chen", "x")]
    assert set(found.function_names) == {"train_step", "custom_loss"}
    assert all(f.evidence < Settings().min_shared for f in found.functions)


def test_lowering_the_thresholds_lists_more_and_raising_them_fewer():
    entries = entries_of(textbook_class())
    assert not listed(compare(entries))
    assert listed(compare(entries, settings=Settings(min_shared=15)))
    students, _ = disguised_class()
    assert not listed(compare(entries_of(students), settings=Settings(min_shared=10**6)))


# ---- what is compared -------------------------------------------------------------------------


def test_statements_that_do_nothing_are_left_out_but_those_that_do_something_are_kept():
    code = independent("collect_data")["emeka"]
    assert normalised(padded(code, 3)) == normalised(code)
    shown = variant(code, random.Random(1))  # prints and asserts of their own
    assert normalised(shown) != normalised(code) and "print(" in normalised(shown)


def test_the_code_is_compared_whatever_its_layout_and_order_of_cells():
    code = notebook_of("chen")["collect_data"]  # a helper, then the function
    reversed_cells = "\n\n".join(split_cells(code))
    assert sorted(normalised(code).split("\n;\n")) == sorted(
        normalised(reversed_cells).split("\n;\n")
    )


def test_code_that_does_not_parse_or_is_too_deep_is_compared_without_a_traceback():
    broken = "def collect_data(env, num_episodes, p_random:\n    return 1\n"
    deep = "def train_model(*a):\n    return " + "(" * 3000 + "1" + ")" * 3000 + "\n"
    odd = 'def mse_loss(pred, target):\n    return """unterminated\n'
    code = {"collect_data": broken, "train_model": deep, "mse_loss": odd}
    comparison = compare([Entry(n, n, code) for n in ("a", "b")])
    assert [pair(p.a.relative, p.b.relative) for p in comparison.pairs] in ([], [("a", "b")])
    assert normalised(broken) == broken


def test_rarity_weights_fall_from_one_for_a_pair_to_zero_for_the_whole_class():
    weights = similarity.rarity_weights(np.array([2, 10, 100]), 100)
    assert weights[0] == pytest.approx(1.0) and weights[-1] == pytest.approx(0.0)
    assert 0 < weights[1] < 1


def test_the_pair_counts_are_those_of_the_sets(monkeypatch):
    monkeypatch.setattr(similarity, "CHUNK", 3)  # several blocks
    rng = random.Random(5)
    sets = [set(rng.sample(range(40), rng.randrange(0, 15))) for _ in range(9)]
    shared, weighted, sizes = pair_counts([np.array(sorted(s), dtype=np.int64) for s in sets])
    for i, j in itertools.combinations(range(9), 2):
        assert shared[i, j] == len(sets[i] & sets[j])
        assert weighted[i, j] <= shared[i, j] + 1e-6
    assert list(sizes) == [len(s) for s in sets]


def test_the_marks_fall_on_the_students_own_text_not_on_their_comments():
    own = "def f(a, b):\n    # my comment\n    total = a + b   # adds\n    return (total)\n"
    compared = normalised(own)
    marks = marks_in_own_text(own, compared, [(0, len(compared))])
    assert [own[s:e] for s, e in marks] == ["def f(a, b):", "total = a + b", "return", "total"]


# ---- graded folders, the page and the CSV -----------------------------------------------------


def graded_folder(
    out: Path, sources: dict[str, str | dict[str, str] | None], names: dict[str, str] | None = None
) -> Path:
    """A graded folder as a batch leaves it: meta and report each (the student's name in it
    where `names` gives one), the recorded code where given (a cell, or {function: code})."""
    out.mkdir(parents=True, exist_ok=True)
    for relative, code in sources.items():
        stem = re.sub(r"\W+", "_", relative)
        (out / f"{stem}.meta.json").write_text(json.dumps({"source": relative}))
        report: dict = {
            "submission": relative,
            "questions": [],
            "execution": {"status": "ok", "seconds": 1},
        }
        if names and relative in names:
            report["student"] = {"name": names[relative], "id": "1"}
        (out / f"{stem}.json").write_text(json.dumps(report))
        if code is not None:
            cells = list(code.values()) if isinstance(code, dict) else [code]
            (out / f"{stem}{CODE}").write_text(json.dumps(graded_sources(cells, FUNCTIONS)))
    return out


def class_folder(tmp_path: Path) -> Path:
    """The twelve (names known for all but lena), alice's notebook copied by `ziggy/lab3.ipynb`
    (renamed and commented), her collect_data as she wrote it: `S, A, S_next = [], [], []`."""
    sources: dict = {f"{s}/lab3.ipynb": notebook_of(s) for s in STUDENTS}
    sources["ziggy/lab3.ipynb"] = {f: copy_of(c, "z") for f, c in notebook_of("alice").items()}
    names = {f"{s}/lab3.ipynb": f"{s.title()} Student" for s in STUDENTS if s != "lena"}
    names["ziggy/lab3.ipynb"] = "Ziggy O'Brien"
    return graded_folder(tmp_path / "graded", sources, names)


def rows_of(out: Path) -> list[dict[str, str]]:
    with open(out / "similarity.csv", newline="", encoding="utf-8") as f:
        return list(csv.DictReader(f))


def test_the_page_shows_the_students_own_code_side_by_side_with_their_names(tmp_path, capsys):
    out = class_folder(tmp_path)
    alice = notebook_of("alice")
    assert "S, A, S_next = [], [], []" in alice["collect_data"]  # as she wrote it
    assert grader_main(["similarity", str(out)]) == 0
    assert "1 pairs sharing code of their own" in capsys.readouterr().out
    page = (out / "similarity.html").read_text(encoding="utf-8")
    text = html.unescape(re.sub(r"<[^>]+>", "", page))
    assert "Alice Student" in text and "Ziggy O'Brien" in text  # names, files beside them
    assert "alice/lab3.ipynb" in text and "ziggy/lab3.ipynb" in text
    assert "S, A, S_next = [], [], []" in text  # her own code, not `([], [], [])`
    assert "S, A, S_next = ([], [], [])" not in text
    assert "    # explore sometimes\n    if random.random() < p_random:" in text  # her comment
    assert "# here we handle this part" in text  # the copier's
    assert page.count('class="pair"') == 1 and "<mark>" in page
    assert 'href="alice_lab3_ipynb.html"' in page  # each side's feedback page
    for mark in re.findall(r"<mark>(.*?)</mark>", page, flags=re.S):
        assert "#" not in html.unescape(mark)  # comments are never the shared part


def test_the_csv_has_one_clean_row_a_pair(tmp_path):
    out = class_folder(tmp_path)
    copy = independent("collect_data")["emeka"]
    graded_folder(out, {"c1.ipynb": notebook_of("ivan") | {"collect_data": copy}})
    graded_folder(out, {"c2.ipynb": notebook_of("kofi") | {"collect_data": copy_of(copy)}})
    assert grader_main(["similarity", str(out)]) == 0
    with open(out / "similarity.csv", newline="", encoding="utf-8") as f:
        table = list(csv.reader(f))
    assert tuple(table[0]) == COLUMNS and all(len(r) == len(COLUMNS) for r in table)
    rows = rows_of(out)
    by_pair = {pair(r["a_file"], r["b_file"]): r for r in rows}
    assert len(by_pair) == len(rows)  # one row a pair
    alice = by_pair[pair("alice/lab3.ipynb", "ziggy/lab3.ipynb")]
    assert {alice["a"], alice["b"]} == {"Alice Student", "Ziggy O'Brien"}
    assert int(alice["functions"]) == len(alice["shared_functions"].split()) >= 4
    emeka = by_pair[pair("c1.ipynb", "c2.ipynb")]
    assert emeka["a"] == "c1.ipynb" and emeka["shared_functions"] == "collect_data"  # no name
    assert [r["rank"] for r in rows] == [str(n) for n in range(1, len(rows) + 1)]
    evidence = [float(r["evidence"]) for r in rows]
    assert evidence == sorted(evidence, reverse=True)
    for r in rows:
        assert r["kind"] == "shared code" and float(r["most_alike"]) >= 0.8
        assert r["a_page"].endswith(".html") and len(r["a_key"]) >= 6


def test_anonymous_names_no_student_and_no_file_only_keys(tmp_path):
    out = class_folder(tmp_path)
    assert grader_main(["similarity", str(out), "--anonymous"]) == 0
    page = (out / "similarity.html").read_text(encoding="utf-8")
    keys = keys_for([f"{s}/lab3.ipynb" for s in STUDENTS] + ["ziggy/lab3.ipynb"], LAB)
    assert keys["alice/lab3.ipynb"] in page and keys["ziggy/lab3.ipynb"] in page
    assert "lab3.ipynb" not in page and "alice" not in page.lower()  # no file, no name
    assert "Student" not in page and "Brien" not in page and "ziggy" not in page.lower()
    assert "# here we handle this part" in page  # the code itself is still shown
    (row,) = rows_of(out)
    assert {row["a"], row["b"]} == {keys["alice/lab3.ipynb"], keys["ziggy/lab3.ipynb"]}
    assert row["a_file"] == row["b_file"] == row["a_page"] == ""


def hostile_folder(tmp_path: Path) -> Path:
    others = {f"ind/{s}.ipynb": notebook_of(s) for s in STUDENTS if s not in ("ivan", "kofi")}
    return graded_folder(
        tmp_path / "graded",
        {
            '<script>alert("a")</script>.ipynb': notebook_of("ivan") | {"train_model": HOSTILE},
            "b'\"&.ipynb": notebook_of("kofi") | {"train_model": renamed(HOSTILE, "q")},
            **others,
        },
        {"b'\"&.ipynb": "<img src=x onerror=alert(1)>"},
    )


def test_the_verb_writes_a_page_that_is_inert_whatever_the_code_holds(tmp_path, capsys):
    out = hostile_folder(tmp_path)
    assert grader_main(["similarity", str(out)]) == 0
    page = (out / "similarity.html").read_text(encoding="utf-8")
    assert "1 pairs sharing code of their own" in capsys.readouterr().out
    assert "<script" not in page.lower() and "javascript:" not in page.lower()
    assert not re.search(r"<[^>]+\son\w+\s*=", page)  # no event handler attribute
    assert "<img" not in page and "&lt;img src=x" in page
    assert "&lt;/pre&gt;&lt;script&gt;alert(1)&lt;/script&gt;" in page
    assert "&quot;quoted&quot;" in page and "&#x27;single&#x27;" in page
    assert "<b>" not in page
    assert page.count("<pre>") == page.count("</pre>") == 2  # the code never closes its <pre>
    assert "<mark>" in page  # the shared parts are marked
    assert "a reason to look, not a verdict" in page
    assert 'href="_script_alert_a_script_ipynb.html"' in page  # each side's feedback page


def test_a_class_without_similar_pairs_says_so(tmp_path, capsys):
    out = graded_folder(tmp_path / "g", {f"{s}.ipynb": notebook_of(s) for s in STUDENTS})
    assert grader_main(["similarity", str(out)]) == 0
    assert "0 pairs sharing code of their own" in capsys.readouterr().out
    page = (out / "similarity.html").read_text()
    assert "No pair of submissions shares enough code of its own" in page
    assert rows_of(out) == []


def test_only_the_first_pairs_are_shown_side_by_side(tmp_path):
    sources = {f"{s}.ipynb": notebook_of(s) for s in STUDENTS}
    sources |= {
        f"copy-{s}.ipynb": {f: renamed(c, s) for f, c in notebook_of(s).items()}
        for s in ("chen", "dana")
    }
    out = graded_folder(tmp_path / "g", sources)
    assert grader_main(["similarity", str(out), "--shown", "1"]) == 0
    page = (out / "similarity.html").read_text()
    assert page.count('class="pair"') == 1 and "1 more pairs" in page
    assert len(rows_of(out)) == 2


# ---- the verb's errors ------------------------------------------------------------------------


def test_a_folder_that_is_not_a_graded_one_is_a_usage_error(tmp_path, capsys):
    assert grader_main(["similarity", str(tmp_path)]) == 2
    assert "not a graded folder" in capsys.readouterr().err
    assert grader_main(["similarity", str(tmp_path / "missing")]) == 2
    assert "no such folder" in capsys.readouterr().err
    assert grader_main(["similarity", str(tmp_path), "--threshold", "2"]) == 2
    assert grader_main(["similarity", str(tmp_path), "--common-share", "0"]) == 2


def test_a_folder_graded_before_the_code_was_recorded_gets_a_clear_message(tmp_path, capsys):
    out = graded_folder(tmp_path / "old", {"a.ipynb": None, "b.ipynb": None})
    assert grader_main(["similarity", str(out)]) == 2
    err = capsys.readouterr().err
    assert "graded before the batch recorded their code" in err and "Traceback" not in err
    assert "--similarity" in err
    graded_folder(out, {"c.ipynb": HOSTILE})  # some with, some without: those compared, and said
    assert grader_main(["similarity", str(out)]) == 0
    assert "2 submissions were graded before their code was recorded" in capsys.readouterr().err


def test_a_submission_that_left_the_class_is_not_compared(tmp_path):
    code = notebook_of("alice")
    out = graded_folder(
        tmp_path / "g", {"a.ipynb": code, "b.ipynb": {f: renamed(c) for f, c in code.items()}}
    )
    (out / "class.json").write_text(json.dumps({"submissions": ["a.ipynb"]}))
    assert grader_main(["similarity", str(out)]) == 0
    assert rows_of(out) == []
    (out / "class.json").write_text(json.dumps({"submissions": ["a.ipynb", "b.ipynb"]}))
    assert grader_main(["similarity", str(out)]) == 0
    assert len(rows_of(out)) == 1


# ---- the batch records the code ---------------------------------------------------------------


def notebook(path: Path, cells: list[str]) -> Path:
    """A notebook whose first cell the fake worker reads (no answers), then the code cells."""
    nb = nbformat.v4.new_notebook(
        cells=[nbformat.v4.new_code_cell("{}")] + [nbformat.v4.new_code_cell(c) for c in cells]
    )
    path.parent.mkdir(parents=True, exist_ok=True)
    nbformat.write(nb, path)
    return path


def test_the_batch_records_each_submissions_graded_functions_as_written(tmp_path):
    step = independent("train_step")["dana"]
    notebook(tmp_path / "class" / "a.ipynb", ["import torch", step, "x = 1"])
    copied = split_cells(copy_of(independent("train_model")["chen"]))
    notebook(tmp_path / "class" / "b.ipynb", copied)
    out = tmp_path / "out"
    summary = fake_batch(tmp_path / "class", out)
    assert summary.count("graded") == 2
    codes = {p.name: json.loads(p.read_text()) for p in out.glob(f"*{CODE}")}
    assert len(codes) == 2
    a = next(c for name, c in codes.items() if name.startswith("a-"))
    assert set(a) == set(LAB.graded_functions)
    assert a["train_step"].startswith("def train_step(")
    assert "    # forward pass\n" in a["train_step"]  # the student's comments and layout
    assert a["collect_data"] == ""  # not written: nothing to compare
    b = next(c for name, c in codes.items() if name.startswith("b-"))
    assert "def my_batches_x(" in b["train_model"]  # the helper it uses comes with it


def test_recording_a_broken_notebook_records_no_code(tmp_path):
    broken = tmp_path / "broken.ipynb"
    broken.write_text("{ not json")
    record_code(broken, tmp_path / f"broken{CODE}", LAB)
    assert json.loads((tmp_path / f"broken{CODE}").read_text()) == dict.fromkeys(FUNCTIONS, "")


# ---- end to end: `batch --similarity` on the mini lab ---------------------------------------

MINI = Path(__file__).resolve().parent / "labs" / "mini_lab"
OWN_STANDARDISE = """def standardise(x):
    values = np.asarray(x, dtype=float)
    centre = values.sum() / len(values)
    spread = np.sqrt(((values - centre) ** 2).sum() / len(values))
    return (values - centre) / spread
"""

COPIED_STANDARDISE = """def standardise(x):
    # turn the input into floats

    arr = np.asarray(x, dtype=float)
    mean_value = arr.sum() / len(arr)   # the mean

    std_value = np.sqrt(((arr - mean_value) ** 2).sum() / len(arr))
    return (arr - mean_value) / std_value
"""


@pytest.mark.kernel
def test_batch_with_similarity_grades_then_writes_the_page(tmp_path):
    import os
    import subprocess
    import sys

    folder, out = tmp_path / "class", tmp_path / "graded"
    solution = nbformat.read(MINI / "mini_solution.ipynb", as_version=4)
    for name, code in {
        "ann": None,
        "ben": OWN_STANDARDISE,
        "cat": COPIED_STANDARDISE,
    }.items():
        nb = nbformat.from_dict(json.loads(json.dumps(solution)))
        for cell in nb.cells:
            if code and cell.cell_type == "code" and cell.source.startswith("def standardise("):
                cell.source = code
        (folder / name).mkdir(parents=True)
        nbformat.write(nb, folder / name / "mini.ipynb")
    environ = {k: v for k, v in os.environ.items() if k != "GRADER_LAB"}
    done = subprocess.run(
        [sys.executable, "-m", "grader", "--lab", str(MINI), "batch", str(folder)]
        + ["--out", str(out), "-j", "2", "--similarity"],
        capture_output=True,
        text=True,
        timeout=600,
        env=environ,
    )
    assert done.returncode == 0, done.stdout + done.stderr
    assert "1 pairs sharing code of their own" in done.stdout
    assert len(list(out.glob(f"*{CODE}"))) == 3
    rows = rows_of(out)
    assert [(r["shared_functions"], r["a_file"], r["b_file"]) for r in rows] == [
        ("standardise", "ben/mini.ipynb", "cat/mini.ipynb")
    ]
    page = (out / "similarity.html").read_text(encoding="utf-8")
    assert "# the mean" in page  # cat's own code, as written
    for r in rows:
        assert f'href="{r["a_page"]}"' in page and (out / r["a_page"]).is_file()
        assert (out / r["b_page"]).is_file()
    # Sharded: each task records the code, `merge` carries it, `similarity` runs after the merge.
    sharded = tmp_path / "sharded"

    def grader(*args: str) -> subprocess.CompletedProcess:
        command = [sys.executable, "-m", "grader", "--lab", str(MINI), *args]
        return subprocess.run(command, capture_output=True, text=True, timeout=600, env=environ)

    done = grader(
        "batch", str(folder), "--out", str(sharded), "--shard", "0/1", "--similarity", "--anonymous"
    )
    assert done.returncode == 0, done.stdout + done.stderr
    assert f"python -m grader similarity {sharded} --anonymous" in done.stdout
    assert not (sharded / "similarity.html").exists()
    assert grader("merge", str(sharded)).returncode == 0
    done = grader("similarity", str(sharded), "--anonymous")
    assert done.returncode == 0 and "1 pairs sharing" in done.stdout, done.stdout + done.stderr
    assert "ben/mini" not in (sharded / "similarity.html").read_text(encoding="utf-8")
