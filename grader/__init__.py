"""The Lab 3 autograder: notebook -> execution -> artefacts -> checks -> report."""

__version__ = "0.1.0"
