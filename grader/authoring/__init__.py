"""Authoring: the student notebook from the solution notebook (`python -m grader build`), and the
student kit that carries it to students with the self-check (`python -m grader student-kit`)."""

from grader.authoring.build import (
    MarkerError,
    build_student_notebook,
    is_up_to_date,
    read_notebook,
    student_notebook_text,
    write_student_notebook,
)

__all__ = [
    "MarkerError",
    "build_student_notebook",
    "is_up_to_date",
    "read_notebook",
    "student_notebook_text",
    "write_student_notebook",
]
