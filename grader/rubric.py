"""Points for every test, in one place. Checks say how well a test went (a fraction); this says what
it is worth. Hidden tests show pass/fail only, never their inputs, in the student's feedback."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Item:
    question: str
    name: str
    function: str  # the graded function the test exercises
    points: float
    hidden: bool = False


RUBRIC: tuple[Item, ...] = (
    Item("Q2", "returns an action, 0 or 1", "simple_policy", 0.25),
    Item("Q2", "sensible action when p_random = 0", "simple_policy", 1.0),
    Item("Q2", "uniformly random when p_random = 1", "simple_policy", 0.5),
    Item("Q2", "random with probability p_random", "simple_policy", 0.25, hidden=True),
    Item("Q4", "returns arrays of the right shapes", "collect_data", 0.25),
    Item("Q4", "each next state follows from its state and action", "collect_data", 0.5),
    Item("Q4", "rows chain within an episode", "collect_data", 0.25),
    Item("Q4", "runs num_episodes episodes on env, from reset to end", "collect_data", 0.5),
    Item("Q4", "actions follow simple_policy at the given p_random", "collect_data", 0.5),
    Item("Q5", "train_step: first step matches the reference", "train_step", 1.0),
    Item("Q5", "train_step: second step matches (gradients reset)", "train_step", 0.5),
    Item("Q5", "train_step: returns the batch loss", "train_step", 0.25),
    Item("Q5", "train_model: returns one mean loss per epoch", "train_model", 0.5),
    Item("Q5", "train_model: each epoch visits every row once, shuffled", "train_model", 1.0),
    Item("Q5", "train_model: the trained model predicts well", "train_model", 0.75, hidden=True),
    Item("Q6", "mse_loss: equals the mean squared error", "mse_loss", 0.5),
    Item("Q6", "mse_loss: its gradient is right", "mse_loss", 0.25),
    Item("Q6", "mse_loss: written with tensor operations", "mse_loss", 0.25),
    Item("Q6", "custom_loss: a valid loss", "custom_loss", 0.5),
    Item("Q6", "custom_loss: training with it lowers the error", "custom_loss", 0.5, hidden=True),
)

QUESTIONS: tuple[str, ...] = ("Q2", "Q4", "Q5", "Q6")


@dataclass(frozen=True)
class WrittenItem:
    """A written question, scored by hand by a TA (manual-scores.csv): never part of the automatic
    score. `id` is its answer cell's id in the solution notebook (cell metadata `lab.answer`)."""

    id: str
    points: float  # the most a TA may give it by hand; 0: read, commented, not scored


# Written answers earn no automatic points (the automatic total stays max_score()); a TA scores them
# by hand up to these points, and the gradebook adds those scores beside the automatic total. The
# optional extensions' questions are read and commented, not scored. A course changes them here.
WRITTEN: tuple[WrittenItem, ...] = (
    WrittenItem("Q5.believable", 1.0),
    WrittenItem("Q5.p_random", 1.0),
    WrittenItem("Q5.uses", 1.0),
    WrittenItem("Q6.best_loss", 1.0),
    WrittenItem("Ext.untrained", 0.0),
    WrittenItem("Ext.beyond_end", 0.0),
    WrittenItem("Ext.retrained", 0.0),
)


def written_points(answer_id: str) -> float:
    """The points a TA may give the written answer `answer_id` (0 for one the rubric lacks)."""
    return next((w.points for w in WRITTEN if w.id == answer_id), 0.0)


def items_of(question: str) -> tuple[Item, ...]:
    return tuple(item for item in RUBRIC if item.question == question)


def max_score() -> float:
    return sum(item.points for item in RUBRIC)
