"""Lab 3: Gym and PyTorch. What is Lab 3's and nobody else's: its notebooks, its questions, its
written answers' points, its probes and its student-kit README. The engine takes this `LAB`."""

from __future__ import annotations

from pathlib import Path

from grader.model.lab import Lab, WrittenItem

REPO_ROOT = Path(__file__).resolve().parents[3]
SOLUTION = REPO_ROOT / "solutions" / "lab3_solution.ipynb"
STUDENT = REPO_ROOT / "notebooks" / "lab3.ipynb"


LAB = Lab(
    name="lab3",
    package=__name__,
    title="Lab 3",
    root=Path(__file__).resolve().parent,
    notebook_name="lab3.ipynb",
    solution=SOLUTION,
    student=STUDENT,
    # torch._dynamo: Adam imports it; matplotlib.pyplot: with its font list, built once
    preload=("numpy", "torch", "torch._dynamo", "gymnasium", "matplotlib.pyplot"),
    packages=("torch", "gymnasium", "numpy", "matplotlib", "moviepy", "pygame-ce"),
    kernel_imports=("torch._dynamo",),
    home_caches=("matplotlib.font_manager",),  # its font list, 0.2 s for each kernel to make
    docs=(REPO_ROOT / "README.md", REPO_ROOT / "docs" / "ta-guide.md"),
    # Written answers earn no automatic points (the automatic total stays the tests'); a TA scores
    # them by hand up to these points, and the gradebook adds those scores beside the automatic
    # total. The optional extensions' questions are read and commented, not scored.
    written=(
        WrittenItem("Q5.believable", 1.0),
        WrittenItem("Q5.p_random", 1.0),
        WrittenItem("Q5.uses", 1.0),
        WrittenItem("Q6.best_loss", 1.0),
        WrittenItem("Ext.untrained", 0.0),
        WrittenItem("Ext.beyond_end", 0.0),
        WrittenItem("Ext.retrained", 0.0),
    ),
)
