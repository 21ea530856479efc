"""The reference answers, taken from the solution notebook (the one source), never a second copy."""

from grader.reference.solution import Reference, load_reference

__all__ = ["Reference", "load_reference"]
