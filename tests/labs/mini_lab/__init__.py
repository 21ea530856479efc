"""A second, small lab: two questions on plain numpy, to prove that the engine is a kit. Nothing
of it is in the grader: `python -m grader --lab tests/labs/mini_lab VERB ...` builds, grades,
batches, zips and hands out this lab with the engine unchanged (tests/test_second_lab.py)."""

from __future__ import annotations

from pathlib import Path

from grader.model.lab import Lab, WrittenItem

LAB = Lab(
    name="mini",
    title="Mini lab",
    root=Path(__file__).resolve().parent,
    notebook_name="mini.ipynb",
    solution=Path("mini_solution.ipynb"),
    student=Path("student") / "mini.ipynb",
    written=(WrittenItem("Q2.window", 1.0),),
    docs=(Path("README.md"),),
)
