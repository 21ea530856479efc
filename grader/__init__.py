"""The Lab 3 autograder: notebook -> execution -> artefacts -> checks -> report."""

__version__ = "0.2.0"  # 0.2.0: bounded gradings, hidden tests without the submission's text
