"""A hang costs one deadline (grader/execution/hangs.py): which graded function a cell that ran over
hung in, and which later cells would wait on it again. No kernel: cells' sources and tracebacks."""

from __future__ import annotations

from grader.execution import hangs

GRADED = ("simple_policy", "collect_data", "train_step")
NOTEBOOK = [
    "import numpy as np",
    "def simple_policy(state, p_random):\n    while True:\n        pass",
    "def collect_data(env, n, p):\n    return [simple_policy(s, p) for s in range(n)]",
    "def run_episode(env, policy):\n    return policy(env, 0.0)\n\nlength = 3",
    "run_episode(env, simple_policy)",  # passes it on: waits on it too
    "data = collect_data(env, 10, 0.1)",  # calls a caller of it
    "def helper(x):\n    return collect_data(x, 1, 0)\n\nprint('defines a caller')",
    "%timeit helper(env)",  # a magic: read by its words
    "model = train_step(1, 2, 3, 4, 5)",
]
CELLS = [hangs.cell_names(source) for source in NOTEBOOK]


def test_the_function_a_cell_hung_in_is_the_innermost_graded_frame_of_its_traceback():
    frames = ["<module>", "collect_data", "<listcomp>", "simple_policy", "random"]
    assert hangs.innermost(frames, GRADED) == "simple_policy"
    assert hangs.innermost(["<module>"], GRADED) is None  # a loop of the cell's own


def test_without_a_traceback_the_cells_source_names_the_innermost_graded_function():
    assert hangs.hung_in_source(CELLS[5], CELLS, GRADED) == "simple_policy"  # via collect_data
    assert hangs.hung_in_source(CELLS[8], CELLS, GRADED) == "train_step"
    assert hangs.hung_in_source(CELLS[0], CELLS, GRADED) is None


def test_later_cells_that_call_the_hung_function_however_indirectly_are_found():
    calling = [i for i, cell in enumerate(CELLS) if hangs.calls(cell, "simple_policy", CELLS)]
    assert calling == [4, 5, 7]  # not the definitions (1, 2, 3, 6): they call nothing yet
    assert [i for i, c in enumerate(CELLS) if hangs.calls(c, "train_step", CELLS)] == [8]


def test_a_cell_passed_over_still_defines_its_functions():
    source = hangs.definitions(NOTEBOOK[3])
    assert source is not None and "def run_episode" in source and "length = 3" not in source
    assert hangs.definitions(NOTEBOOK[4]) is None  # nothing to define
    assert hangs.definitions(NOTEBOOK[7]) is None  # a magic: not parsed, not run
    assert hangs.passed_over(hangs.PASSED_OVER.format(function="simple_policy", cell=12))
    assert not hangs.passed_over("crashed the kernel")
