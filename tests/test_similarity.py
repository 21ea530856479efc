"""The similarity check (issue 23, item 2): disguised copies of a function are found, twelve
independently written implementations of each of Lab 3's graded functions are not flagged, the
starter code and what the whole class writes alike count for nothing, the page is inert whatever
the code holds, and the `similarity` verb on a graded folder (made here, no kernel)."""

from __future__ import annotations

import csv
import itertools
import json
import random
import re
from pathlib import Path

import nbformat
import numpy as np
import pytest
from answer_fakes import run as fake_batch
from similarity_corpus import FUNCTIONS, copy_of, independent, renamed, split_cells, variant

from grader.batch import similarity
from grader.batch.similarity import (
    CODE,
    MIN_SHARED,
    Entry,
    graded_sources,
    pair_counts,
    record_code,
    similar_pairs,
    starter_code,
)
from grader.cli import main as grader_main
from grader.model.lab import load_lab

LAB = load_lab()
STARTER = starter_code(LAB)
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


def class_of(function: str, with_copies: bool) -> list[Entry]:
    """The corpus's independent implementations of `function`, and a disguised copy of each
    (every name renamed, comments and blank lines added, its cells in reverse order)."""
    students = independent(function)
    entries = [entry(s, [code]) for s, code in students.items()]
    if with_copies:
        entries += [entry(f"{s}-copy", split_cells(copy_of(c))) for s, c in students.items()]
    return entries


def flagged(entries: list[Entry], functions=FUNCTIONS, **options) -> set[tuple[str, str, str]]:
    pairs = similar_pairs(entries, functions, STARTER, **options)
    return {(p.function, p.a, p.b) for p in pairs}


# ---- the corpus -------------------------------------------------------------------------------


@pytest.mark.parametrize("function", FUNCTIONS)
def test_the_corpus_has_ten_or_more_independent_implementations_of_each_function(function):
    students = independent(function)
    assert len(students) >= 10
    defined = [graded_sources([c], FUNCTIONS)[function] for c in students.values()]
    assert all(f"def {function}(" in d for d in defined)
    assert len({renamed(d) for d in defined}) == len(defined)  # no two alike but for names


@pytest.mark.parametrize("function", FUNCTIONS)
def test_independent_implementations_are_not_flagged_at_the_default_threshold(function):
    assert flagged(class_of(function, with_copies=False), [function]) == set()
    # nor when the class also holds copies (which change how rare each fingerprint is)
    pairs = flagged(class_of(function, with_copies=True), [function])
    assert {p for p in pairs if not p[1].endswith("-copy") and not p[2].endswith("-copy")} == set()


@pytest.mark.parametrize("function", ["simple_policy", "collect_data", "train_step", "train_model"])
def test_every_disguised_copy_of_a_function_with_some_code_is_found(function):
    pairs = flagged(class_of(function, with_copies=True), [function])
    students = independent(function)
    assert {(function, s, f"{s}-copy") for s in students} <= pairs
    assert len(pairs) == len(students)  # and nothing else


def test_copies_of_custom_loss_are_found_unless_it_is_a_one_line_call():
    pairs = flagged(class_of("custom_loss", with_copies=True), ["custom_loss"])
    found = {a for _, a, b in pairs if b == f"{a}-copy"}
    # bilal: torch.log(torch.cosh(...)).mean(); farah: F.smooth_l1_loss(...): nothing to tell
    # a copy from the same idea written twice. hana: two short terms.
    assert found == set(independent("custom_loss")) - {"bilal", "farah", "hana"}


def test_one_line_answers_every_student_writes_alike_are_never_flagged():
    """A copy of a one-line mse_loss is the same text as an independent one: not flagged; the
    one written with a loop over the shape has enough code of its own to be."""
    pairs = flagged(class_of("mse_loss", with_copies=True), ["mse_loss"])
    assert pairs == {("mse_loss", "goran", "goran-copy")}
    twice = [
        entry(n, ["def mse_loss(pred, target):\n    return ((pred - target) ** 2).mean()"])
        for n in ("a", "b", "c")
    ]
    assert flagged(twice, ["mse_loss"]) == set()


def test_a_copy_is_found_however_it_was_disguised():
    original = independent("collect_data")["chen"]  # a helper and the function
    disguises = {
        "renamed": renamed(original, "r"),
        "commented": copy_of(original),
        "cells reversed": "\n\n".join(split_cells(original)),
    }
    for how, code in disguises.items():
        entries = class_of("collect_data", with_copies=False) + [entry(how, [code])]
        assert ("collect_data", "chen", how) in flagged(entries, ["collect_data"]), how


def test_lowering_the_threshold_flags_more_and_raising_it_fewer():
    entries = class_of("train_step", with_copies=True)
    default = flagged(entries, ["train_step"])
    assert flagged(entries, ["train_step"], threshold=0.5, min_shared=5) > default
    assert flagged(entries, ["train_step"], min_shared=1000) == set()


# ---- what does not count: the starter code, what the whole class has -------------------------


def test_the_starter_code_is_left_out():
    """Two submissions that left the stub as it was, with the student notebook's provided cells:
    the same text, nothing of their own."""
    student = nbformat.read(LAB.student_path, as_version=4)
    cells = [c.source for c in student.cells if c.cell_type == "code"]
    entries = [entry("a", cells), entry("b", cells)]
    assert all(e.code["collect_data"] for e in entries)
    assert flagged(entries) == set()


def test_code_the_whole_class_shares_weighs_nothing_but_two_who_share_it_are_flagged():
    shared = independent("train_model")["dana"]
    others = list(independent("train_model").values())
    everyone = [entry(f"s{i}", [shared]) for i in range(8)]
    assert flagged(everyone, ["train_model"]) == set()
    two = [entry("x", [shared]), entry("y", [renamed(shared)])]
    two += [entry(f"o{i}", [c]) for i, c in enumerate(others) if c != shared]
    assert flagged(two, ["train_model"]) == {("train_model", "x", "y")}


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


# ---- the page and the CSV ---------------------------------------------------------------------


def graded_folder(out: Path, sources: dict[str, str | None]) -> Path:
    """A graded folder as a batch leaves it: meta and report each, code where given."""
    out.mkdir(parents=True, exist_ok=True)
    for relative, code in sources.items():
        stem = re.sub(r"\W+", "_", relative)
        (out / f"{stem}.meta.json").write_text(json.dumps({"source": relative}))
        (out / f"{stem}.json").write_text(json.dumps({"questions": []}))
        if code is not None:
            (out / f"{stem}{CODE}").write_text(json.dumps(graded_sources([code], FUNCTIONS)))
    return out


def hostile_folder(tmp_path: Path) -> Path:
    others = {f"ind/{s}.ipynb": c for s, c in independent("train_model").items()}
    return graded_folder(
        tmp_path / "graded",
        {
            '<script>alert("a")</script>.ipynb': HOSTILE,
            "b'\"&.ipynb": renamed(HOSTILE, "q"),
            **others,
        },
    )


def test_the_verb_writes_a_page_that_is_inert_whatever_the_code_holds(tmp_path, capsys):
    out = hostile_folder(tmp_path)
    assert grader_main(["similarity", str(out)]) == 0
    page = (out / "similarity.html").read_text(encoding="utf-8")
    assert "1 pairs flagged" in capsys.readouterr().out
    assert "<script" not in page.lower() and "javascript:" not in page.lower()
    assert not re.search(r"<[^>]+\son\w+\s*=", page)  # no event handler attribute
    assert "&lt;/pre&gt;&lt;script&gt;alert(1)&lt;/script&gt;" in page
    assert "&quot;quoted&quot;" in page and "&#x27;single&#x27;" in page
    assert "<b>" not in page
    assert page.count("<pre>") == page.count("</pre>") == 2  # the code never closes its <pre>
    assert "<mark>" in page  # the shared parts are marked
    assert "a reason to look, not a verdict" in page
    assert 'href="_script_alert_a_script_ipynb.html"' in page  # each side's feedback page


def test_the_csv_lists_the_flagged_pairs_ranked(tmp_path):
    out = hostile_folder(tmp_path)
    copy = independent("collect_data")["emeka"]
    graded_folder(out, {"c1.ipynb": copy, "c2.ipynb": copy_of(copy)})
    assert grader_main(["similarity", str(out)]) == 0
    with open(out / "similarity.csv", newline="", encoding="utf-8") as f:
        rows = list(csv.DictReader(f))
    assert [r["rank"] for r in rows] == ["1", "2"]
    assert {(r["function"], r["a"], r["b"]) for r in rows} == {
        ("collect_data", "c1.ipynb", "c2.ipynb"),
        ("train_model", '<script>alert("a")</script>.ipynb', "b'\"&.ipynb"),
    }
    for r in rows:
        assert float(r["similarity"]) >= 0.8 and float(r["weighted_shared"]) >= MIN_SHARED
        assert int(r["shared_chars"]) > 0 and r["a_page"].endswith(".html")
    first = rows[0]
    assert float(first["weighted_shared"]) * float(first["similarity"]) >= float(
        rows[1]["weighted_shared"]
    ) * float(rows[1]["similarity"])


def test_a_class_without_similar_pairs_says_so(tmp_path, capsys):
    out = graded_folder(
        tmp_path / "g", {f"{s}.ipynb": c for s, c in independent("train_step").items()}
    )
    assert grader_main(["similarity", str(out)]) == 0
    assert "0 pairs flagged" in capsys.readouterr().out
    assert "No pair of submissions reaches the threshold" in (out / "similarity.html").read_text()


def test_only_the_first_pairs_are_shown_side_by_side(tmp_path):
    code = independent("train_model")["alice"]
    out = graded_folder(
        tmp_path / "g",
        {f"s{i}.ipynb": renamed(code, str(i)) for i in range(2)}
        | {f"t{i}.ipynb": renamed(independent("collect_data")["bilal"], str(i)) for i in range(2)},
    )
    assert grader_main(["similarity", str(out), "--shown", "1"]) == 0
    page = (out / "similarity.html").read_text()
    assert page.count('class="pair"') == 1 and "1 more flagged pairs" in page
    rows = list(csv.DictReader(open(out / "similarity.csv", encoding="utf-8")))
    assert len(rows) == 2 and rows[1]["shared_chars"] == ""


# ---- the verb's errors ------------------------------------------------------------------------


def test_a_folder_that_is_not_a_graded_one_is_a_usage_error(tmp_path, capsys):
    assert grader_main(["similarity", str(tmp_path)]) == 2
    assert "not a graded folder" in capsys.readouterr().err
    assert grader_main(["similarity", str(tmp_path / "missing")]) == 2
    assert "no such folder" in capsys.readouterr().err
    assert grader_main(["similarity", str(tmp_path), "--threshold", "2"]) == 2


def test_a_folder_graded_before_the_code_was_recorded_gets_a_clear_message(tmp_path, capsys):
    out = graded_folder(tmp_path / "old", {"a.ipynb": None, "b.ipynb": None})
    assert grader_main(["similarity", str(out)]) == 2
    err = capsys.readouterr().err
    assert "graded before the batch recorded their code" in err and "Traceback" not in err
    assert "--similarity" in err
    graded_folder(out, {"c.ipynb": HOSTILE})  # some with, some without: those compared, and said
    assert grader_main(["similarity", str(out)]) == 0
    assert "2 submissions were graded before their code was recorded" in capsys.readouterr().err


# ---- the batch records the code ---------------------------------------------------------------


def notebook(path: Path, cells: list[str]) -> Path:
    """A notebook whose first cell the fake worker reads (no answers), then the code cells."""
    nb = nbformat.v4.new_notebook(
        cells=[nbformat.v4.new_code_cell("{}")] + [nbformat.v4.new_code_cell(c) for c in cells]
    )
    path.parent.mkdir(parents=True, exist_ok=True)
    nbformat.write(nb, path)
    return path


def test_the_batch_records_each_submissions_graded_functions_beside_its_report(tmp_path):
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
    assert a["train_step"].startswith("def train_step(") and "# forward pass" not in a["train_step"]
    assert a["collect_data"] == ""  # not written: nothing to compare
    b = next(c for name, c in codes.items() if name.startswith("b-"))
    assert "def my_batches_x(" in b["train_model"]  # the helper it uses comes with it


def test_recording_a_broken_notebook_records_no_code(tmp_path):
    broken = tmp_path / "broken.ipynb"
    broken.write_text("{ not json")
    record_code(broken, tmp_path / f"broken{CODE}", LAB)
    assert json.loads((tmp_path / f"broken{CODE}").read_text()) == dict.fromkeys(FUNCTIONS, "")


def test_variants_with_code_of_their_own_are_not_copies():
    """The benchmark's class is made of variants: the same implementation with statements of
    the student's own between, so that only a share of it is common."""
    code = independent("collect_data")["hana"]
    rng = random.Random(3)
    assert variant(code, rng) != variant(code, rng)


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
    assert "1 pairs flagged" in done.stdout
    assert len(list(out.glob(f"*{CODE}"))) == 3
    rows = list(csv.DictReader(open(out / "similarity.csv", encoding="utf-8")))
    assert [(r["function"], r["a"], r["b"]) for r in rows] == [
        ("standardise", "ben/mini.ipynb", "cat/mini.ipynb")
    ]
    page = (out / "similarity.html").read_text(encoding="utf-8")
    for r in rows:
        assert f'href="{r["a_page"]}"' in page and (out / r["a_page"]).is_file()
        assert (out / r["b_page"]).is_file()
    # Sharded: each task records the code, `merge` carries it, `similarity` runs after the merge.
    sharded = tmp_path / "sharded"

    def grader(*args: str) -> subprocess.CompletedProcess:
        command = [sys.executable, "-m", "grader", "--lab", str(MINI), *args]
        return subprocess.run(command, capture_output=True, text=True, timeout=600, env=environ)

    done = grader("batch", str(folder), "--out", str(sharded), "--shard", "0/1", "--similarity")
    assert done.returncode == 0, done.stdout + done.stderr
    assert f"python -m grader similarity {sharded}" in done.stdout
    assert not (sharded / "similarity.html").exists()
    assert grader("merge", str(sharded)).returncode == 0
    done = grader("similarity", str(sharded))
    assert done.returncode == 0 and "1 pairs flagged" in done.stdout, done.stdout + done.stderr


def test_a_submission_that_left_the_class_is_not_compared(tmp_path):
    code = independent("train_model")["alice"]
    out = graded_folder(tmp_path / "g", {"a.ipynb": code, "b.ipynb": renamed(code)})
    (out / "class.json").write_text(json.dumps({"submissions": ["a.ipynb"]}))
    assert grader_main(["similarity", str(out)]) == 0
    assert list(csv.DictReader(open(out / "similarity.csv", encoding="utf-8"))) == []
    (out / "class.json").write_text(json.dumps({"submissions": ["a.ipynb", "b.ipynb"]}))
    assert grader_main(["similarity", str(out)]) == 0
    assert len(list(csv.DictReader(open(out / "similarity.csv", encoding="utf-8")))) == 1
