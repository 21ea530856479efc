"""Each written question declares the length below which an answer is unlikely to earn its marks
(its answer cell's metadata `lab.min_words`); the student notebook carries it for check("answers"),
and the model answers clear it."""

from __future__ import annotations

import nbformat
import pytest
from lab3 import DEFAULT_SOLUTION, DEFAULT_STUDENT, WRITTEN

from grader.answers.declared import declared_answers, specs_from_index, word_count


def test_every_written_question_declares_a_length_its_model_answer_clears():
    specs = declared_answers(nbformat.read(DEFAULT_SOLUTION, as_version=4))
    assert {spec.id for spec in specs} == {item.id for item in WRITTEN}
    for spec in specs:
        assert spec.min_words >= 10, spec.id
        assert word_count(spec.model_answer) >= 2 * spec.min_words, spec.id


def test_the_student_notebook_carries_the_lengths_and_not_the_answers():
    solution = {s.id: s.min_words for s in declared_answers(nbformat.read(DEFAULT_SOLUTION, 4))}
    student = nbformat.read(DEFAULT_STUDENT, as_version=4)
    specs, _ = specs_from_index(student.metadata)
    assert {s.id: s.min_words for s in specs} == solution
    assert all(s.model_answer == "" for s in specs)


@pytest.mark.parametrize(
    ("text", "words"),
    [
        ("yes", 1),
        ("Yes.", 1),
        ("**Yes**, it does.", 3),
        ("The model's error isn't large: p_random = 0.5 (half).", 10),
        ("", 0),
        ("- L1\n- MSE", 2),
    ],
)
def test_words_are_counted_as_a_reader_counts_them(text, words):
    assert word_count(text) == words


@pytest.mark.parametrize("declared", [None, "20", -3, 2.5, True])
def test_a_length_that_is_not_a_whole_number_declares_none(declared):
    nb = nbformat.v4.new_notebook()
    question = nbformat.v4.new_markdown_cell("**Question.** Why?")
    answer = nbformat.v4.new_markdown_cell(
        "<!-- BEGIN SOLUTION -->\nBecause.\n<!-- END SOLUTION -->"
    )
    answer.metadata["lab"] = {"answer": "Q.why", "min_words": declared}
    nb.cells = [question, answer]
    (spec,) = declared_answers(nb)
    assert spec.min_words == 0
