"""Question 6's written question is one the student's own numbers answer: which loss gave the
lowest held-out MSE in their run, and why that can happen. (It asked why one would *expect* a loss
to win, and a student's run contradicted the expectation.) The comparison, run over several seeds,
gives different winners; the line the notebook prints names the winner of the numbers it printed,
the model answer covers every winner seen, and what it says of the notebook's own run holds."""

from __future__ import annotations

import re
from pathlib import Path

import nbformat
import pytest
from lab3 import DEFAULT_SOLUTION
from notebook_runner import errors_of, execute

from grader.answers.declared import declared_answers

pytestmark = pytest.mark.kernel  # every test here starts a kernel

SETUP = (  # what the comparison needs, in the notebook's order, up to the loss functions
    "5b769de0",  # setup
    "052a8aac",  # imports, SEED
    "bf820195",  # make_env
    "68830add",  # MLP
    "c537a826",  # simple_policy
    "1b09c8f7",  # collect_data
    "55c67630",  # train_step, train_model
    "4561e1f1",  # mse_loss, custom_loss
)
TRAINING = "c1627b0a"  # evaluate, train_with_schedule: its definitions only, not its training
PER_SEED = ("7902cec2", "3153ade7", "40b86577")  # the data, the model's inputs, the comparison
COMPARISON = "40b86577"
GRADING_SEEDS = (0, 1, 2, 3, 4)
LOSSES = {"mse_loss": "MSE", "L1 (provided)": "L1", "custom_loss": "custom_loss"}
LINE = re.compile(r"(?m)^lowest held-out MSE in this run: (.+)$")
RESULT = re.compile(r"(?m)^(.+?)\s+held-out MSE after \d+ epochs: (\S+)$")


def comparison_notebook(seeds: tuple[int, ...]) -> nbformat.NotebookNode:
    """The notebook's own cells, the comparison run once for each seed in one kernel."""
    nb = nbformat.read(DEFAULT_SOLUTION, as_version=4)
    cells = {c.get("id"): c for c in nb.cells}
    training = cells[TRAINING].source
    run = [nbformat.v4.new_code_cell(cells[i].source) for i in SETUP]
    run.append(nbformat.v4.new_code_cell(training[: training.index("seed_everything(SEED)")]))
    for seed in seeds:
        run.append(nbformat.v4.new_code_cell(f"SEED = {seed}"))
        run.extend(nbformat.v4.new_code_cell(cells[i].source) for i in PER_SEED)
        run[-1].metadata["seed"] = seed
    nb.cells = run
    return nb


def outcomes(folder: Path, seeds: tuple[int, ...], grading: bool) -> dict[int, tuple[dict, str]]:
    """Per seed: the held-out MSE each loss reached, as printed, and the loss said lowest."""
    path = folder / "comparison.ipynb"
    nbformat.write(comparison_notebook(seeds), path)
    ran, _ = execute(path, folder, grading=grading)
    assert errors_of(ran) == []
    found = {}
    for cell in ran.cells:
        if "seed" not in cell.metadata:
            continue
        text = "".join(o.get("text", "") for o in cell.outputs if o.get("output_type") == "stream")
        printed = {name.strip(): float(value) for name, value in RESULT.findall(text)}
        (said,) = LINE.findall(text)
        found[cell.metadata["seed"]] = (printed, said.strip())
    assert sorted(found) == sorted(seeds)
    return found


def question_and_answer() -> tuple[str, str]:
    (spec,) = [
        s for s in declared_answers(nbformat.read(DEFAULT_SOLUTION, 4)) if s.id == "Q6.best_loss"
    ]
    return spec.question, spec.model_answer


def test_the_question_asks_what_the_students_run_shows_not_what_to_expect():
    question, _ = question_and_answer()
    assert "in your run" in question and "printed" in question
    assert "expect" not in question


def test_over_several_seeds_the_line_names_the_lowest_and_the_answer_covers_every_winner(
    tmp_path,
):
    found = outcomes(tmp_path, GRADING_SEEDS, grading=True)
    winners = set()
    for seed, (printed, said) in found.items():
        assert set(printed) == set(LOSSES), (seed, printed)
        assert said == min(printed, key=printed.get), (seed, printed, said)
        winners.add(said)
    # The grader's short training gives more than one winner: the question cannot presume one.
    assert len(winners) >= 2, found
    _, answer = question_and_answer()
    for winner in winners:
        assert f"**{LOSSES[winner]}**" in answer or LOSSES[winner] == "custom_loss", winner
    assert "custom_loss" in answer and "your own loss" in answer


@pytest.mark.slow
def test_what_the_model_answer_says_of_the_notebooks_own_run_holds(tmp_path):
    # The notebook as a student runs it (full mode, its own SEED): the answer names the lowest.
    ((printed, said),) = outcomes(tmp_path, (0,), grading=False).values()
    _, answer = question_and_answer()
    claimed = re.search(r"In this notebook's own run the \*\*(.+?)\*\* loss", answer)
    assert claimed and claimed[1] == LOSSES[said], (claimed, printed)
    # "the MSE and the pseudo-Huber custom_loss ended within a factor of a few of each other,
    # both an order of magnitude above it"
    mse, custom, lowest = printed["mse_loss"], printed["custom_loss"], printed[said]
    assert max(mse, custom) / min(mse, custom) < 5, printed
    assert min(mse, custom) > 10 * lowest, printed
