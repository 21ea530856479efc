"""The reference answers, taken from the solution notebook (the one source), never a second copy."""

from grader.reference.solution import GRADED_FUNCTIONS, Reference, load_reference

__all__ = ["GRADED_FUNCTIONS", "Reference", "load_reference"]
