"""grader.answers: every written answer is found in an edited notebook, or reported "not_found",
never silently blank. Each scenario edits the student notebook the way students do."""

from __future__ import annotations

import copy

import nbformat
import pytest
from lab3 import DEFAULT_SOLUTION, LAB, REPO_ROOT

from grader.answers import extract_answers, solution_answers
from grader.answers.declared import declared_answers, specs_from_index

STUDENT = REPO_ROOT / "notebooks" / "lab3.ipynb"
SPECS, OWN = solution_answers(DEFAULT_SOLUTION)
IDS = [spec.id for spec in SPECS]


@pytest.fixture
def nb() -> nbformat.NotebookNode:
    return copy.deepcopy(nbformat.read(STUDENT, as_version=4))


def index(nb: nbformat.NotebookNode, answer_id: str) -> int:
    return next(
        i for i, c in enumerate(nb.cells) if c.metadata.get("lab", {}).get("answer") == answer_id
    )


def question_index(nb: nbformat.NotebookNode, answer_id: str) -> int:
    return index(nb, answer_id) - 1


def answers(nb: nbformat.NotebookNode) -> dict[str, tuple[str, str]]:
    return {a.id: (a.status, a.text) for a in extract_answers(nb, SPECS, OWN)}


def test_the_solution_declares_seven_written_questions_with_model_answers_and_notes():
    assert IDS == [
        "Q5.believable",
        "Q5.p_random",
        "Q5.uses",
        "Q6.best_loss",
        "Ext.untrained",
        "Ext.beyond_end",
        "Ext.retrained",
    ]
    assert all(spec.question and spec.model_answer and spec.notes for spec in SPECS)
    assert "BEGIN SOLUTION" not in "".join(spec.model_answer for spec in SPECS)


def test_the_untouched_notebook_is_all_unanswered(nb):
    assert answers(nb) == dict.fromkeys(IDS, ("unanswered", ""))


def test_an_answer_typed_over_the_placeholder(nb):
    nb.cells[index(nb, "Q5.believable")].source = "Yes, it **tracks** the true episode."
    assert answers(nb)["Q5.believable"] == ("answered", "Yes, it **tracks** the true episode.")


def test_the_placeholder_kept_above_the_answer_is_dropped(nb):
    cell = nb.cells[index(nb, "Q5.uses")]
    cell.source += "\n\nFor planning (MPC)."
    assert answers(nb)["Q5.uses"] == ("answered", "For planning (MPC).")


def test_a_deleted_placeholder_and_nothing_else_is_unanswered(nb):
    nb.cells[index(nb, "Q6.best_loss")].source = "   \n"
    assert answers(nb)["Q6.best_loss"] == ("unanswered", "")


def test_a_moved_answer_cell_is_found_by_its_id(nb):
    cell = nb.cells.pop(index(nb, "Q5.p_random"))
    cell.source = "More random actions cover more of the state space."
    nb.cells.append(cell)
    assert answers(nb)["Q5.p_random"][0] == "answered"


def test_an_answer_split_over_two_cells_is_joined(nb):
    at = index(nb, "Q5.believable")
    nb.cells[at].source = "First part."
    nb.cells.insert(at + 1, nbformat.v4.new_markdown_cell("Second part, in a cell of my own."))
    status, text = answers(nb)["Q5.believable"]
    assert status == "answered" and text == "First part.\n\nSecond part, in a cell of my own."
    # and the next question's answer is not swallowed by it
    assert answers(nb)["Q5.p_random"] == ("unanswered", "")


def test_an_answer_typed_into_a_code_cell_as_comments(nb):
    at = index(nb, "Q6.best_loss")
    del nb.cells[at]  # the answer cell deleted, a code cell of comments in its place
    nb.cells.insert(at, nbformat.v4.new_code_cell("# L1 wins here:\n# the targets are exact."))
    assert answers(nb)["Q6.best_loss"] == ("answered", "L1 wins here:\nthe targets are exact.")


def test_a_recreated_answer_cell_after_an_edited_question_is_found_by_position(nb):
    at = index(nb, "Q5.uses")
    nb.cells[at - 1].source = nb.cells[at - 1].source.replace("**Question.**", "**Q5, my notes:**")
    nb.cells[at] = nbformat.v4.new_markdown_cell("In robotics, where trials are costly.")  # new id
    assert answers(nb)["Q5.uses"] == ("answered", "In robotics, where trials are costly.")


def test_an_answer_written_into_the_question_cell(nb):
    at = index(nb, "Ext.retrained")
    del nb.cells[at]
    nb.cells[at - 1].source += "\n\nMuch better: the data now covers those states."
    assert answers(nb)["Ext.retrained"] == (
        "answered",
        "Much better: the data now covers those states.",
    )


def test_an_answer_cell_found_by_metadata_when_its_id_changed(nb):
    cell = nb.cells[index(nb, "Ext.beyond_end")]
    cell.id = "renamed-by-a-front-end"
    cell.source = "It drifts."
    assert answers(nb)["Ext.beyond_end"] == ("answered", "It drifts.")


def test_a_deleted_answer_cell_is_not_found_never_blank(nb):
    del nb.cells[index(nb, "Q5.p_random")]
    assert answers(nb)["Q5.p_random"] == ("not_found", "")
    del nb.cells[question_index(nb, "Q5.uses") : index(nb, "Q5.uses") + 1]
    assert answers(nb)["Q5.uses"] == ("not_found", "")


def test_an_answer_after_the_notebooks_own_code_when_its_question_came_before_it(nb):
    at = index(nb, "Ext.untrained")
    nb.cells[at] = nbformat.v4.new_markdown_cell("It ignores the actions.")  # id and metadata lost
    assert answers(nb)["Ext.untrained"] == ("answered", "It ignores the actions.")


def test_a_notebook_without_any_cell_ids_or_metadata(nb):
    # as an old front end would save it: nbformat 4.4, no ids, no cell metadata
    for cell in nb.cells:
        cell.pop("id", None)
        cell.metadata = {}
    nb.nbformat_minor = 4
    nb.cells[index_by_source(nb, "Does the video")].source = "Believable, yes."
    assert answers(nb)["Q5.believable"] == ("answered", "Believable, yes.")
    assert answers(nb)["Q6.best_loss"] == ("unanswered", "")


def index_by_source(nb: nbformat.NotebookNode, words: str) -> int:
    return next(i for i, c in enumerate(nb.cells) if words in c.source) + 1


def test_the_student_notebook_carries_the_declarations_without_answers_or_notes(nb):
    specs, own = specs_from_index(nb.metadata)
    assert [s.id for s in specs] == IDS
    assert own == {mark for mark in OWN if not mark.startswith("text:")}  # the cells' ids
    assert all(not s.model_answer and not s.notes for s in declared_answers(nb))
    text = nbformat.writes(nb)
    for spec in SPECS:
        assert spec.model_answer[:40] not in text and spec.notes[:40] not in text
    # the self-check's way (no solution) finds what the grader's way finds
    nb.cells[index(nb, "Q5.believable")].source = "Yes."
    assert extract_answers(nb, specs, own) == extract_answers(nb, SPECS, OWN)


def test_every_report_lists_every_written_question(tmp_path, nb):
    from grader.pipeline import not_graded, written_answers

    nb.cells[index(nb, "Q5.believable")].source = "Yes."
    found = written_answers(LAB, nb)
    assert [a.id for a in found] == IDS and found[0].status == "answered"
    unreadable = not_graded(LAB, "broken.ipynb", "invalid_notebook", "not JSON", 0.0)
    assert [(a.id, a.status) for a in unreadable.answers] == [(i, "not_found") for i in IDS]
    assert unreadable.to_dict()["answers"][0]["question"].startswith("**Question.**")
    assert unreadable.to_dict()["environment"]["python"]  # in every report, graded or not
