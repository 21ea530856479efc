"""The TA's reading pages of written answers: model answer and notes on top, every submission's
answer, shuffled and keyed, names hidden with --anonymous, and nothing a student types runs."""

from __future__ import annotations

import re
from html.parser import HTMLParser

import pytest
from answer_fakes import IDS, a_class, results, run, submission
from lab3 import LAB

from grader.answers import pages
from grader.answers.declared import solution_answers
from grader.answers.pages import Graded, answer_key, answer_pages, keys_for, page_name
from grader.cli import batch as batch_cli

ATTACK = (
    "I think so. <script>alert(1)</script> and <img src=x onerror=alert(1)> and "
    "[see here](javascript:alert(1)) and $x < y$."
)


@pytest.fixture(scope="module")
def specs():
    return solution_answers(LAB.solution_path)[0]


def order_on(page: str) -> list[str]:
    """The keys of the answers on a question's page, top to bottom."""
    return re.findall(r'<article id="([^"]+)">', page)


def test_each_page_has_the_model_answer_and_notes_then_every_answer(specs):
    graded = a_class(5)
    site = answer_pages(specs, graded, False, LAB)
    assert set(site) == {"index.html", *(page_name(s.id) for s in specs)}
    for spec in specs:
        page = site[page_name(spec.id)]
        assert spec.model_answer and spec.notes
        # the first words of each, as rendered (Markdown turns ** into <strong>)
        for text in (spec.model_answer, spec.notes):
            words = re.sub(r"[*`_]", "", text).split(".")[0][:30]
            assert words in re.sub(r"<[^>]+>", "", page), (spec.id, words)
        top = page.index("Model answer") < page.index("Marking notes") < page.index("<article")
        assert top
        for n in range(5):
            assert f"answer of student {n:02d} to {spec.id}" in page
        assert len(order_on(page)) == 5


def test_the_index_links_every_question_with_its_counts(specs):
    graded = [
        Graded("a.ipynb", results("a.ipynb", {"Q5.believable": "yes"})),
        Graded("b.ipynb", results("b.ipynb", {"Q5.believable": ""})),
        Graded("c.ipynb", results("c.ipynb", {"Q5.believable": "no"})),
    ]
    index = answer_pages(specs, graded, False, LAB)["index.html"]
    for spec in specs:
        assert f'href="{page_name(spec.id)}"' in index
    row = re.search(r"<tr><td><a href=\"Q5.believable.html\">.*?</tr>", index).group(0)
    assert re.findall(r"<td>(\d+)</td>", row) == ["2", "1", "0"]  # answered, unanswered, not found
    row = re.search(r"<tr><td><a href=\"Q5.uses.html\">.*?</tr>", index).group(0)
    assert re.findall(r"<td>(\d+)</td>", row) == ["0", "0", "3"]


def test_unanswered_and_not_found_are_shown_as_such(specs):
    graded = [
        Graded("empty.ipynb", results("empty.ipynb", {"Q5.believable": ""})),
        Graded("gone.ipynb", results("gone.ipynb", {})),
    ]
    page = answer_pages(specs, graded, False, LAB)[page_name("Q5.believable")]
    empty = page.split(f'id="{answer_key("empty.ipynb", LAB)}"')[1].split("</article>")[0]
    gone = page.split(f'id="{answer_key("gone.ipynb", LAB)}"')[1].split("</article>")[0]
    assert "unanswered" in empty and "not found" not in empty
    assert "not found" in gone and "No answer cell was found" in gone


def test_the_order_is_shuffled_per_question_and_the_same_for_the_same_class(specs):
    graded = a_class(12)
    keys = keys_for((g.relative for g in graded), LAB)
    site = answer_pages(specs, graded, False, LAB)
    orders = {s.id: order_on(site[page_name(s.id)]) for s in specs}
    by_file = [keys[g.relative] for g in graded]  # the order the reports came in (sorted)
    assert all(sorted(order) == sorted(by_file) for order in orders.values())
    assert all(order != by_file for order in orders.values())  # shuffled
    assert len({tuple(order) for order in orders.values()}) == len(orders)  # per question
    # deterministic: the same class in another order, or graded again, reads the same
    again = answer_pages(specs, list(reversed(graded)), False, LAB)
    assert all(order_on(again[page_name(i)]) == orders[i] for i in orders)
    # a late submission does not reshuffle the others
    late = answer_pages(specs, [*graded, *a_class(13)[12:]], False, LAB)
    for i, order in orders.items():
        assert [k for k in order_on(late[page_name(i)]) if k in order] == order


def test_keys_are_short_stable_and_unique(monkeypatch):
    key = answer_key("alice/lab3.ipynb", LAB)
    assert re.fullmatch(r"[2-9a-z]{6}", key) and not set(key) & set("01ilo")
    assert answer_key("alice/lab3.ipynb", LAB) == key != answer_key("bob/lab3.ipynb", LAB)
    assert keys_for(["alice/lab3.ipynb", "bob/lab3.ipynb"], LAB)["alice/lab3.ipynb"] == key
    # two paths whose keys collide get longer ones; the others keep theirs
    real = pages.answer_key
    monkeypatch.setattr(
        pages,
        "answer_key",
        lambda r, lab, length=6: (
            "aaaaaa" if length == 6 and r in ("x", "y") else real(r, lab, length)
        ),
    )
    keys = keys_for(["x", "y", "z"], LAB)
    assert len(set(keys.values())) == 3 and keys["z"] == real("z", LAB)
    assert len(keys["x"]) == len(keys["y"]) == 8


def test_anonymous_pages_show_keys_and_never_a_file_name(specs):
    graded = [
        Graded(f"{name}/lab3.ipynb", results(f"{name}-lab3.ipynb", {i: "words" for i in IDS}))
        for name in ("alice_smith", "bob_jones", "carol_wu")
    ]
    named = answer_pages(specs, graded, False, LAB)
    anonymous = answer_pages(specs, graded, True, LAB)
    keys = keys_for((g.relative for g in graded), LAB)
    for name, page in anonymous.items():
        for who in ("alice", "bob", "carol", "lab3.ipynb"):
            assert who not in page, (name, who)
        if name != "index.html":
            assert all(f'<span class="key">{k}</span>' in page for k in keys.values())
            assert all(g.relative in named[name] for g in graded)


class Tags(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.tags: list[tuple[str, dict[str, str | None]]] = []

    def handle_starttag(self, tag, attrs):
        self.tags.append((tag, dict(attrs)))


def test_an_attack_in_an_answer_renders_inert(specs):
    graded = [Graded("mallory.ipynb", results("mallory.ipynb", {"Q5.believable": ATTACK}))]
    page = answer_pages(specs, graded, False, LAB)[page_name("Q5.believable")]
    assert "<script" not in page.lower()
    assert 'href="javascript:' not in page.lower()
    parser = Tags()
    parser.feed(page)
    for tag, attrs in parser.tags:
        assert tag not in ("script", "img", "iframe"), tag
        assert not any(a.startswith("on") for a in attrs), (tag, attrs)
        assert not (attrs.get("href") or "").lower().startswith("javascript:"), attrs
    # and the words are still there, as text
    assert "&lt;script&gt;alert(1)&lt;/script&gt;" in page
    assert "&lt;img src=x onerror=alert(1)&gt;" in page
    assert '<span class="math">$x &lt; y$</span>' in page


def test_the_inert_check_can_fail():
    """The same checks catch the attack when it is not escaped."""
    parser = Tags()
    parser.feed("<p><img src=x onerror=alert(1)></p>")
    assert any(a.startswith("on") for _, attrs in parser.tags for a in attrs)


@pytest.mark.kernel
def test_batch_writes_the_pages_from_its_reports(tmp_path, specs):
    folder, out = tmp_path / "in", tmp_path / "out"
    submission(folder / "alice/lab3.ipynb", {"Q5.believable": "alice says yes", "Q5.uses": ""})
    submission(folder / "bob/lab3.ipynb", {"Q5.believable": "bob says no"})
    summary = run(folder, out, jobs=2)
    assert summary.count("graded") == 2 and not summary.notes
    index = (out / "answers" / "index.html").read_text(encoding="utf-8")
    assert "Q5.believable.html" in index
    page = (out / "answers" / "Q5.believable.html").read_text(encoding="utf-8")
    assert "alice says yes" in page and "bob says no" in page
    assert "alice/lab3.ipynb" in page and specs[0].notes[:20] in page
    assert answer_key("alice/lab3.ipynb", LAB) in page
    # --anonymous: the same pages, keys only
    run(folder, out, anonymous=True)
    page = (out / "answers" / "Q5.believable.html").read_text(encoding="utf-8")
    assert "alice says yes" in page and "alice/lab3.ipynb" not in page
    assert answer_key("alice/lab3.ipynb", LAB) in page


def test_the_cli_takes_anonymous(tmp_path, monkeypatch):
    submission(tmp_path / "in" / "one.ipynb", {})
    seen = {}

    def fake_run(subs, config):
        seen["anonymous"] = config.anonymous
        from grader.batch import BatchSummary

        return BatchSummary({"one.ipynb": "graded"})

    monkeypatch.setattr(batch_cli, "run_batch", fake_run)
    args = [str(tmp_path / "in"), "--out", str(tmp_path / "out"), "--isolation", "none"]
    assert batch_cli.main(args) == 0 and seen["anonymous"] is False
    assert batch_cli.main([*args, "--anonymous"]) == 0 and seen["anonymous"] is True


def combined_q5(answer: str):
    """The student notebook with Q5's three questions merged into one cell and one answer under
    it (the answer cells deleted, as a student tidying up would)."""
    import copy

    import nbformat
    from lab3 import REPO_ROOT

    nb = copy.deepcopy(nbformat.read(REPO_ROOT / "notebooks" / "lab3.ipynb", as_version=4))
    at = [
        i
        for i, c in enumerate(nb.cells)
        if c.metadata.get("lab", {}).get("answer", "")[:3] == "Q5."
    ]
    questions = [nb.cells[i - 1].source for i in at]
    for i in reversed(at):
        del nb.cells[i - 1 : i + 1]
    nb.cells.insert(at[0] - 1, nbformat.v4.new_markdown_cell("\n\n".join(questions)))
    nb.cells.insert(at[0], nbformat.v4.new_markdown_cell(answer))
    return nb


def test_one_answer_under_a_combined_question_says_on_each_page_that_it_is_shared(specs):
    from grader.answers import extract_answers

    own = solution_answers(LAB.solution_path)[1]
    found = extract_answers(combined_q5("It tracks; more random helps; MPC."), specs, own)
    texts = {a.id: a.text for a in found if a.id.startswith("Q5.")}
    assert set(texts.values()) == {"It tracks; more random helps; MPC."}  # no question text in it
    shared = results("combined.ipynb", texts)
    graded = [
        Graded("combined.ipynb", shared),
        Graded("apart.ipynb", results("apart.ipynb", {i: f"own words for {i}" for i in texts})),
    ]
    site = answer_pages(specs, graded, False, LAB)
    for answer_id in texts:
        page = site[page_name(answer_id)]
        mine = page.split(f'id="{answer_key("combined.ipynb", LAB)}"')[1].split("</article>")[0]
        other = page.split(f'id="{answer_key("apart.ipynb", LAB)}"')[1].split("</article>")[0]
        assert 'class="shared"' in mine and 'class="shared"' not in other
        assert "Q5.believable, Q5.p_random and Q5.uses" in mine
        assert "under a question cell that asks them together" in mine


def test_a_markdown_table_in_an_answer_is_a_table_and_still_inert(specs):
    answer = (
        "| loss | error |\n|---|---:|\n| MSE | 0.12 |\n"
        "| <script>alert(1)</script> | <img src=x onerror=alert(1)> |\n"
    )
    graded = [Graded("tables.ipynb", results("tables.ipynb", {"Q6.best_loss": answer}))]
    page = answer_pages(specs, graded, False, LAB)[page_name("Q6.best_loss")]
    body = page.split("<article")[1]
    assert "|---|" not in body
    assert "<th>loss</th>" in body and "<td>MSE</td>" in body
    assert "<td>&lt;script&gt;alert(1)&lt;/script&gt;</td>" in body
    parser = Tags()
    parser.feed(page)
    assert not [t for t, _ in parser.tags if t in ("script", "img")]
    assert not [a for _, attrs in parser.tags for a in attrs if a.startswith("on")]


def test_a_stale_score_is_marked_on_its_answer_only(specs):
    graded = a_class(2)
    stale = {"s01/lab3.ipynb": ("Q5.uses",)}
    site = answer_pages(specs, graded, False, LAB, stale)

    def article(answer_id: str, relative: str) -> str:
        page = site[page_name(answer_id)]
        return page.split(f'id="{answer_key(relative, LAB)}"')[1].split("</article>")[0]

    assert "score stale" in article("Q5.uses", "s01/lab3.ipynb")
    assert "score stale" not in article("Q5.uses", "s00/lab3.ipynb")
    assert "score stale" not in article("Q5.believable", "s01/lab3.ipynb")
