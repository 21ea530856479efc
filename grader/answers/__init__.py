"""Written answers: which questions a notebook asks (`declared`), and what a submission answered
(`extract`). Pure functions of notebooks: no kernel is involved, and nothing here runs student code.

An answer cell is declared in the solution notebook by its cell metadata, `{"lab": {"answer": ID,
"notes": "marking notes", "prompt": "its question, when the cell before it is not"}}`, and its model
answer sits between `<!-- BEGIN SOLUTION -->` markers. `build` keeps the id, gives the student a
placeholder, and leaves the model answer and the notes out.
"""

from grader.answers.declared import AnswerSpec, declared_answers, solution_answers
from grader.answers.extract import extract_answers

__all__ = ["AnswerSpec", "declared_answers", "extract_answers", "solution_answers"]
