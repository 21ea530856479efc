"""The Gradescope autograder: `setup.sh` and `run_autograder` (the zip's root) and `autograde`, the
Python side of `run_autograder`. `python -m grader gradescope-zip` packs them with the kit."""

from pathlib import Path

TEMPLATES = Path(__file__).parent
SCRIPTS = ("setup.sh", "run_autograder")  # at the root of the zip, executable
