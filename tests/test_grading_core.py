"""The grading's core (grader/execution/run.py) with a fake kernel (tests/fake_kernel.py): the
restarts, the budget, the crash and probe re-runs, the timeouts, a hang's single deadline and the
output bound, in milliseconds. The same logic with real kernels: tests/test_hostile.py."""

from __future__ import annotations

from dataclasses import replace

import nbformat
import pytest
from fake_kernel import Script, fake_boundary

from grader.execution.config import ExecutionConfig
from grader.execution.messages import over_memory_text
from grader.execution.run import CRASHED, HUNG, run_in
from grader.execution.scratch import Scratch
from grader.model.runs import ProbeRequest

FUNCTIONS = (
    ("Q2", ("simple_policy",)),
    ("Q4", ("collect_data",)),
    ("Q7", ("simple_policy", "other")),
)
CONFIG = ExecutionConfig(cell_timeout=60.0, budget=300.0, question_functions=FUNCTIONS)
POLICY = "def simple_policy(state, p_random):\n    return 1"
COLLECT = "def collect_data(env, n, p):\n    return [simple_policy(s, p) for s in range(n)]"


def notebook(*cells) -> nbformat.NotebookNode:
    """Code cells: a source, or (source, its cue for the fake kernel)."""
    nb = nbformat.v4.new_notebook()
    for cell in cells:
        source, cue = (cell, {"do": "ok"}) if isinstance(cell, str) else cell
        nb.cells.append(nbformat.v4.new_code_cell(source, metadata={"fake": cue}))
    return nb


def grade(
    tmp_path, nb, script=None, questions=("Q2", "Q4"), config=CONFIG, on_run=None, on_start=None
):
    script = script or Script()
    for question in questions:
        script.probes.setdefault(question, {"do": "ok", "outputs": {"answer": 1}})
    requests = [ProbeRequest(q, "probe", {}) for q in questions]
    result, runs = run_in(
        nb,
        Scratch(tmp_path),
        fake_boundary(),
        (tmp_path, "submission.ipynb"),
        lambda: requests,
        config,
        script.start_kernel,
        clock=script.clock,
        on_run=on_run,
        on_start=on_start,
    )
    return result, runs, script


def test_a_notebook_that_runs_is_run_once_and_every_question_probed(tmp_path):
    result, runs, script = grade(tmp_path, notebook("import numpy", POLICY, "simple_policy(1, 0)"))
    assert result.status == "ok" and result.message == "The notebook ran without errors."
    assert script.started == 1 and [n for _, n in script.ran] == [1, 2, 3]
    assert {q: r.status for q, r in runs.items()} == {"Q2": "ok", "Q4": "ok"}
    assert runs["Q2"].outputs == {"answer": 1}


def test_a_cell_that_kills_the_kernel_is_skipped_and_the_notebook_run_again(tmp_path):
    nb = notebook("import numpy", ("boom()", {"do": "die"}), POLICY)
    result, runs, script = grade(tmp_path, nb)
    assert result.status == "kernel_died"
    assert [(c.cell, c.why) for c in result.skipped_cells] == [(2, CRASHED)]
    assert script.ran == [(1, 1), (1, 2), (2, 1), (2, 3)]  # again from the top, without it
    assert "Cell 2 killed the kernel" in result.message
    assert all(r.status == "ok" for r in runs.values())


def test_a_cell_over_the_memory_limit_is_skipped_saying_so(tmp_path):
    result, _, _ = grade(tmp_path, notebook("x = 1", ("hog()", {"do": "oom"})))
    assert [(c.cell, c.why) for c in result.skipped_cells] == [(2, over_memory_text(CONFIG))]
    assert "went over the memory limit" in result.message


def test_restarts_are_bounded(tmp_path):
    nb = notebook(*[(f"die{i}()", {"do": "die"}) for i in range(6)])
    result, runs, script = grade(tmp_path, nb)
    assert script.started == CONFIG.max_restarts + 1 + 0  # then no kernel is left for the probes
    assert [c.cell for c in result.skipped_cells] == [1, 2, 3, 4]
    assert {r.status for r in runs.values()} == {"kernel_died"}


def test_cells_share_the_budget_and_the_probes_still_run(tmp_path):
    slow = ("train()", {"do": "ok", "seconds": 50.0})
    config = replace(CONFIG, budget=120.0)
    result, runs, script = grade(tmp_path, notebook(slow, slow, slow, slow), config=config)
    assert result.status == "timeout"
    assert [n for _, n in script.ran] == [1, 2, 3]  # the third got 20 s, the fourth none
    assert [(e.cell, e.message) for e in result.errors] == [(3, "ran over 20 s")]
    assert all(r.status == "ok" for r in runs.values())  # the probes' time is their own


def test_a_cell_that_runs_over_is_interrupted_and_the_next_cells_run(tmp_path):
    nb = notebook(("while True: pass", {"do": "hang"}), POLICY, "simple_policy(1, 0)")
    result, runs, script = grade(tmp_path, nb)
    assert result.status == "timeout"
    assert [(e.cell, e.kind) for e in result.errors] == [(1, "Timeout")]
    assert [n for _, n in script.ran] == [1, 2, 3] and not result.skipped_cells


def test_a_graded_function_that_hangs_is_waited_on_once(tmp_path):
    nb = notebook(
        POLICY,
        ("simple_policy(1, 0)", {"do": "hang", "frames": ["simple_policy"]}),
        "simple_policy(2, 0)",
        COLLECT + "\n\ndata = collect_data(1, 2, 3)",  # a caller of it: passed over, but defined
        "print('unrelated')",
    )
    result, runs, script = grade(tmp_path, nb, questions=("Q2", "Q4", "Q7"))
    assert [n for _, n in script.ran] == [1, 2, 5]
    assert [(c.cell, c.why) for c in result.skipped_cells] == [
        (3, "calls simple_policy, which hung in cell 2"),
        (4, "calls simple_policy, which hung in cell 2"),
    ]
    assert any("def collect_data" in e and "data =" not in e for e in script.extras)
    assert "simple_policy hung in cell 2: the grader did not wait on it again" in result.message
    # its question is not probed; its tests say why; a question with another function is, with a
    # stub in its place; the others as ever
    assert [q for _, q in script.probed] == ["Q4", "Q7"]
    error = runs["Q2"].outputs["errors"]["simple_policy"]
    assert error["kind"] == "timeout" and "was not called: it hung in cell 2" in error["message"]
    assert runs["Q7"].outputs["errors"]["simple_policy"]["kind"] == "timeout"
    assert any(e.startswith("def simple_policy(*args") for e in script.extras)
    assert runs["Q4"].status == "ok" and "errors" not in runs["Q4"].outputs


def test_a_hang_that_never_answers_costs_one_deadline_and_one_restart(tmp_path):
    nb = notebook(
        POLICY,
        ("simple_policy(1, 0)", {"do": "hang-dead"}),
        "simple_policy(2, 0)",
        "x = 1",
    )
    result, runs, script = grade(tmp_path, nb)
    assert script.started == 2
    assert script.ran == [(1, 1), (1, 2), (2, 1), (2, 4)]  # neither it nor its callers again
    assert [(c.cell, c.why) for c in result.skipped_cells] == [
        (2, HUNG),
        (3, "calls simple_policy, which hung in cell 2"),
    ]
    assert [q for _, q in script.probed] == ["Q4"]
    # one cell's deadline and the wait for its answer: nothing else waited
    assert result.seconds == pytest.approx(60.0 + script.responsive_after + 0.01 * 3)


def test_a_probe_that_kills_the_kernel_costs_only_its_question(tmp_path):
    script = Script(probes={"Q2": {"do": "die"}})
    result, runs, _ = grade(tmp_path, notebook(POLICY, "x = 1"), script)
    assert runs["Q2"].status == "kernel_died" and runs["Q4"].status == "ok"
    assert script.probed == [(1, "Q2"), (2, "Q4")]  # the next in a fresh kernel
    assert [n for k, n in script.ran if k == 2] == [1, 2]  # which ran the notebook again
    assert "The kernel died while checking Q2" in result.message


def test_each_probe_s_run_is_told_as_it_ends_with_the_cells_skipped_so_far(tmp_path):
    """So the grader judges a question while the next one's probe runs (pipeline.py); a later
    rerun of the notebook that skips another cell shows in the later runs' skipped cells."""
    told = []
    script = Script(probes={"Q2": {"do": "die"}})  # Q4's probe then reruns the notebook ...
    nb = notebook(POLICY, ("x = 1", {"do": "die", "kernels": [2]}))  # ... where cell 2 dies
    result, runs, _ = grade(tmp_path, nb, script, on_run=lambda r, s: told.append((r, s)))
    assert [(r.question, [c.cell for c in s]) for r, s in told] == [("Q2", []), ("Q4", [2])]
    assert [r for r, _ in told] == [runs["Q2"], runs["Q4"]]
    assert told[-1][1] == result.skipped_cells


def test_the_kernel_s_start_is_told_once_before_the_first_cell_runs(tmp_path):
    """So the grader's preparation can leave what holds up a starting kernel (importing torch)
    until the notebook runs (pipeline.py): once, even when a crash restarts the kernel."""
    told = []
    script = Script()
    nb = notebook("import numpy", ("boom()", {"do": "die"}), POLICY)
    result, _, _ = grade(tmp_path, nb, script, on_start=lambda: told.append(list(script.ran)))
    assert told == [[]]  # before any cell, and not again for the second kernel
    assert script.started == 2 and result.status == "kernel_died"


def test_a_question_whose_functions_all_hung_costs_no_rerun(tmp_path):
    # Q2's probe stops simple_policy (the kernel is killed); Q2bis, all of whose functions hung,
    # is answered without a kernel; Q4 then has the notebook run again for it
    script = Script(probes={"Q2": {"do": "defeat", "function": "simple_policy"}})
    config = replace(CONFIG, question_functions=(*FUNCTIONS, ("Q2bis", ("simple_policy",))))
    _, runs, _ = grade(tmp_path, notebook(POLICY), script, ("Q2", "Q2bis", "Q4"), config)
    assert script.probed == [(1, "Q2"), (2, "Q4")] and script.started == 2
    assert runs["Q2bis"].outputs["errors"]["simple_policy"]["kind"] == "timeout"


def test_a_probe_that_runs_over_its_time_is_a_timeout(tmp_path):
    script = Script(probes={"Q2": {"do": "timeout"}})
    _, runs, _ = grade(tmp_path, notebook(POLICY), script)
    assert runs["Q2"].status == "timeout" and runs["Q4"].status == "ok"


def test_a_call_that_defeats_its_timer_is_stopped_and_not_waited_on_again(tmp_path):
    script = Script(probes={"Q2": {"do": "defeat", "function": "simple_policy"}})
    result, runs, _ = grade(tmp_path, notebook(POLICY), script, questions=("Q2", "Q7", "Q4"))
    assert runs["Q2"].status == "timeout" and runs["Q2"].culprit == "simple_policy"
    assert result.message.startswith("The grader stopped the kernel while checking Q2")
    # Q7 also calls it: probed in a fresh kernel, with it stubbed, and its tests say why
    assert runs["Q7"].outputs["errors"]["simple_policy"]["kind"] == "timeout"
    assert "while Q2 was checked" in runs["Q7"].outputs["errors"]["simple_policy"]["message"]
    assert runs["Q4"].status == "ok"


def test_a_flood_of_output_is_bounded_and_the_report_says_so(tmp_path):
    nb = notebook(("print(x * 10**8)", {"do": "flood", "bytes": 3 * 2**20}), POLICY)
    result, _, _ = grade(tmp_path, nb)
    assert result.status == "ok"
    assert "cell 1 wrote more output than the grader keeps (1 MiB a cell" in result.message
    assert "2 MiB of it was counted and dropped" in result.message
