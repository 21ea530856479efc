"""Grading results as values, and the ways they render themselves (JSON, Gradescope, Markdown, table)."""

from grader.reports.results import (
    ExecutionError,
    ExecutionResult,
    GradingResults,
    QuestionResult,
    TestResult,
)

__all__ = ["ExecutionError", "ExecutionResult", "GradingResults", "QuestionResult", "TestResult"]
