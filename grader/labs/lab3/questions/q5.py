"""Q5 train_step and train_model.

train_step is run twice from the grader's weights with plain SGD (no momentum), so that stale
gradients change the second step; what each call should give is one SGD step on the batch's mean
squared error, worked out here with autograd. train_model trains the grader's model on CartPole
transitions (with the reference train_step lent to it when the grader has one); the kernel records
the targets of its batches, and which rows they are is worked out here. How well the trained model
predicts is a hidden test (hidden/q5.py).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from grader.checks import JUDGING, judging
from grader.checks.common import Judges, Verdict
from grader.kernel_side.artefact_io import as_data, as_record
from grader.labs.lab3.cartpole import episode, labelled_variables, transitions
from grader.labs.lab3.probes.records import Q5Inputs, Q5Judging, Q5Outputs
from grader.labs.lab3.sgd import (
    Step,
    Weights,
    batch_loss,
    cleared,
    close,
    expected_step,
    largest_difference,
    plus,
)
from grader.model.lab import Lend, Mistake, Question, Test
from grader.model.results import Rollout
from grader.model.runs import ProbeRun

if TYPE_CHECKING:
    from grader.reference import Reference

STATE_RANGE = np.array([2.4, 2.0, 0.21, 2.0])  # |x|, |x_dot|, |theta|, |theta_dot| of the states
NUM_TRAIN, NUM_TEST = 1000, 500
STEP_BATCH = 32
STEP_LR = 0.1  # plain SGD: a missing zero_grad visibly changes the second step
MODEL_LR = 1e-2  # Adam
NUM_EPOCHS, BATCH_SIZE = 3, 64  # 1000 rows: 15 batches of 64 and a last one of 40
ROLLOUT_STEPS, ROLLOUT_P_RANDOM = 60, 0.25  # the episode the feedback page's plot replays
LOSS_TOL = {"rtol": 1e-4, "atol": 1e-8}
UNKNOWN_ROW = -1  # a batch row that is not a row of the grader's targets
# The kernel records the targets of at most this many training rows (10 times what is asked for:
# 30000 rows, 480 KB); a train_model that trains on more is told so from the batch sizes alone.
MAX_RECORDED_ROWS = 10 * NUM_EPOCHS * NUM_TRAIN
# Seconds for one call: a correct train_step takes milliseconds, a correct train_model (48 steps)
# well under a second. A hang in train_step (which ends its calls) and one in train_model must fit
# in the question's probe budget (60 s) together, so that each costs its own tests only.
CALL_TIMEOUT = {"train_step": 20.0, "train_model": 30.0}

FIRST_STEP = "train_step: first step matches the reference"
SECOND_STEP = "train_step: second step matches (gradients reset)"
RETURNS_LOSS = "train_step: returns the batch loss"
EPOCH_LOSSES = "train_model: returns one mean loss per epoch"
VISITS_ROWS = "train_model: each epoch visits every row once, shuffled"
PREDICTS_WELL = "train_model: the trained model predicts well"  # hidden

# train_model calls train_step: the grader lends it the reference's (the self-check cannot).
LENT = Lend("train_model", "train_step")


def make_inputs(rng: np.random.Generator, reference: Reference | None) -> dict[str, Any]:
    from grader.labs.lab3.probes import models  # torch, when first used: see lab3/sgd.py

    x, y = transitions(rng, NUM_TRAIN + 2 * STEP_BATCH, STATE_RANGE)
    rollout_states, rollout_actions = episode(rng, ROLLOUT_STEPS, ROLLOUT_P_RANDOM)
    seed = int(rng.integers(2**31))
    step_init = models.initial_weights(int(rng.integers(2**31)))
    model_init = models.initial_weights(int(rng.integers(2**31)))
    inputs = Q5Inputs(
        seed=seed,
        call_timeout=dict(CALL_TIMEOUT),
        step_init=step_init,
        step_lr=STEP_LR,
        step_x1=x[NUM_TRAIN : NUM_TRAIN + STEP_BATCH],
        step_y1=y[NUM_TRAIN : NUM_TRAIN + STEP_BATCH],
        step_x2=x[NUM_TRAIN + STEP_BATCH :],
        step_y2=y[NUM_TRAIN + STEP_BATCH :],
        model_init=model_init,
        model_lr=MODEL_LR,
        train_x=x[:NUM_TRAIN],
        train_y=y[:NUM_TRAIN],
        num_epochs=NUM_EPOCHS,
        batch_size=BATCH_SIZE,
        max_recorded_rows=MAX_RECORDED_ROWS,
    )
    judged_only = Q5Judging(rollout_states=rollout_states, rollout_actions=rollout_actions)
    return {**as_data(inputs), JUDGING: as_data(judged_only)}


# ---- train_step ------------------------------------------------------------------------------


@dataclass(frozen=True)
class StepCall:
    """What one call of train_step did, as the kernel saw it: the weights and gradients after it,
    and how many losses it computed with loss_fn and back-propagated (None: not recorded)."""

    after: Weights
    grads: Weights
    loss_calls: int | None = None
    backwards: int | None = None

    def did_nothing(self, start: Weights) -> bool:
        """No parameter changed, no gradient is left and loss_fn was never called: the body is
        gone (or returns before its work)."""
        return self.loss_calls == 0 and cleared(self.grads) and close(self.after, start)


def first_step_verdict(start: Weights, call: StepCall, expected: Step) -> Verdict:
    after, grads = call.after, call.grads
    if close(after, expected.weights):
        return Verdict.passed(FIRST_STEP)
    if close(after, start):
        if not cleared(grads):  # back-propagated, not stepped
            why = "call optimiser.step() after loss.backward()"
        elif call.loss_calls == 0:
            why = (
                "it never called loss_fn. Compute loss = loss_fn(model(inputs), targets), then "
                "loss.backward() and optimiser.step()"
            )
        elif call.backwards == 0:
            why = (
                "it computed the loss but never back-propagated it, so there were no gradients "
                "to step with: call loss.backward() before optimiser.step()"
            )
        else:
            return Verdict.failed(
                FIRST_STEP,
                "train_step did not change the model's parameters and left no gradients: "
                "optimiser.zero_grad() seems to run between loss.backward() and optimiser.step(), "
                "which erases the gradients before the step can use them; call it first",
            )
        return Verdict.failed(
            FIRST_STEP, f"train_step did not change the model's parameters: {why}"
        )
    return Verdict.failed(
        FIRST_STEP,
        "after one call of train_step the parameters differ from one optimiser step on the batch "
        f"(largest difference {largest_difference(after, expected.weights):.1e}); follow the five "
        "steps: zero_grad, predict, loss, backward, step",
    )


def second_step_verdict(
    start: Weights, call: StepCall, old_grads: Weights, expected: Step
) -> Verdict:
    """From the student's own first-step weights: did the second call use only its own batch? A
    call that does not step at all passes (the first test has that mistake), unless it did
    nothing whatever: a body that is gone passes no test."""
    after, grads = call.after, call.grads
    fresh = cleared(grads) or close(grads, expected.grads)
    moved = not close(after, start)
    if call.did_nothing(start):
        return Verdict.failed(
            SECOND_STEP,
            "the second call of train_step did nothing: it called no loss_fn, left no gradients "
            "and changed no parameter",
        )
    if fresh and (not moved or close(after, expected.weights)):
        return Verdict.passed(SECOND_STEP)
    if close(grads, plus(old_grads, expected.grads)):
        return Verdict.failed(
            SECOND_STEP,
            "in the second call of train_step the first batch's gradients were still there "
            "(PyTorch adds new gradients to the old ones): call optimiser.zero_grad() at the start "
            "of train_step",
        )
    return Verdict.failed(
        SECOND_STEP,
        "the second call of train_step does not match one optimiser step on its batch from the "
        f"parameters the first call left (largest difference "
        f"{largest_difference(after, expected.weights):.1e})",
    )


def returned_loss_feedback(returned: dict[str, Any], before: float, after: float) -> str:
    """'' when train_step returned the batch loss before the step as a float, else why not."""
    value = returned["value"]
    if returned["is_tensor"]:
        shown = "" if value is None else f" ({value:.6g})"
        return (
            f"train_step returned a tensor{shown}: return loss.item(), a plain Python float "
            "(a tensor keeps the whole computation graph alive)"
        )
    if value is None:
        return (
            f"train_step returned {returned['type']} {returned.get('repr', '')}: return the "
            "batch loss as a float (loss.item())"
        )
    if np.isclose(value, before, **LOSS_TOL):
        return ""
    if np.isclose(value, after, **LOSS_TOL):
        return (
            f"train_step returned {value:.6g}, the loss after the step; return the loss of the "
            f"batch before the step ({before:.6g}), the one you back-propagated"
        )
    return f"train_step returned {value:.6g}; the batch loss before the step was {before:.6g}"


def check_train_step(inputs: Q5Inputs, outputs: Q5Outputs) -> list[Verdict]:
    start = inputs.step_init
    after1, after2 = outputs.step1 or {}, outputs.step2 or {}
    grads1, grads2 = outputs.grad1 or {}, outputs.grad2 or {}
    batch1 = inputs.step_x1, inputs.step_y1
    batch2 = inputs.step_x2, inputs.step_y2
    # The first call from the grader's weights; the second from wherever the first call left them.
    lr = float(inputs.step_lr)
    expected1 = expected_step(start, *batch1, lr)
    expected2 = expected_step(after1, *batch2, lr)
    call1 = StepCall(after1, grads1, outputs.loss_calls1, outputs.backwards1)
    call2 = StepCall(after2, grads2, outputs.loss_calls2, outputs.backwards2)
    verdicts = [
        first_step_verdict(start, call1, expected1),
        second_step_verdict(after1, call2, grads1, expected2),
    ]
    problems = [
        returned_loss_feedback(outputs.returned1, expected1.loss, batch_loss(after1, *batch1)),
        returned_loss_feedback(outputs.returned2, expected2.loss, batch_loss(after2, *batch2)),
    ]
    problem = next((p for p in problems if p), "")
    verdicts.append(
        Verdict.failed(RETURNS_LOSS, problem) if problem else Verdict.passed(RETURNS_LOSS)
    )
    return verdicts


# ---- train_model -----------------------------------------------------------------------------


def epoch_spans(sizes: np.ndarray, num_rows: int, num_epochs: int) -> list[slice] | None:
    """The batches of each epoch (slices of the batch list): cut where a multiple of num_rows rows
    has been seen, else into num_epochs equal numbers of batches; None when neither fits."""
    seen = np.concatenate([[0], np.cumsum(sizes)])
    cuts = [int(np.searchsorted(seen, e * num_rows)) for e in range(num_epochs + 1)]
    if seen[-1] == num_epochs * num_rows and all(
        seen[c] == e * num_rows for e, c in enumerate(cuts)
    ):
        return [slice(cuts[e], cuts[e + 1]) for e in range(num_epochs)]
    if len(sizes) and len(sizes) % num_epochs == 0:
        per_epoch = len(sizes) // num_epochs
        return [slice(e * per_epoch, (e + 1) * per_epoch) for e in range(num_epochs)]
    return None


def count(n: int, one: str, many: str) -> str:
    return f"{n} {one if n == 1 else many}"


def epoch_loss_problem(returned: float, losses: np.ndarray, sizes: np.ndarray) -> str:
    """'' when `returned` is the mean (plain or row-weighted) of the epoch's batch losses."""
    means = (losses.mean(), float(np.sum(losses * sizes) / np.sum(sizes)))
    if any(np.isclose(returned, m, **LOSS_TOL) for m in means):
        return ""
    text = (
        f"you returned {returned:.6g}; the mean of its {len(losses)} batch losses is {means[0]:.6g}"
    )
    if np.isclose(returned, losses[-1], **LOSS_TOL):
        return text + " (yours is the loss of its last batch)"
    if np.isclose(returned, losses.sum(), **LOSS_TOL):
        return text + " (yours is their sum: divide by the number of batches)"
    return text


@dataclass(frozen=True)
class Batches:
    """The training calls of the loss during train_model, in order: each one's number of rows and
    loss, and the targets of all (fewer rows than sizes.sum() when the kernel stopped recording)."""

    sizes: np.ndarray
    losses: np.ndarray
    targets: np.ndarray


def training_batches(outputs: Q5Outputs) -> Batches:
    """The loss's calls that trained (gradients on, and a loss that requires one), not those that
    only evaluated."""
    sizes = np.asarray(outputs.batch_sizes, np.int64)
    losses = np.asarray(outputs.batch_losses, np.float64)
    targets = np.asarray(outputs.batch_targets, np.float32).reshape(-1, 4)
    training = np.ones(len(sizes), bool)
    for recorded in (outputs.batch_grad_enabled, outputs.batch_requires_grad):
        flags = np.asarray(training if recorded is None else recorded, bool)
        training &= flags if flags.shape == training.shape else True
    starts = np.concatenate([[0], np.cumsum(sizes)])
    rows = np.concatenate(
        [np.arange(starts[i], starts[i + 1]) for i in np.flatnonzero(training)]
        or [np.zeros(0, int)]
    )
    return Batches(sizes[training], losses[training], targets[rows[rows < len(targets)]])


def epoch_losses_verdict(inputs: Q5Inputs, outputs: Q5Outputs) -> Verdict:
    batches = training_batches(outputs)
    num_epochs, sizes = int(inputs.num_epochs), batches.sizes
    if not outputs.losses_readable:
        return Verdict.failed(
            EPOCH_LOSSES,
            f"train_model returned {outputs.returned_type}: return a list with the mean loss of "
            "each epoch",
        )
    losses = np.asarray(outputs.losses)
    if len(losses) != num_epochs:
        text = (
            f"your losses list has {count(len(losses), 'entry', 'entries')} for {num_epochs} epochs"
        )
        if len(losses) == len(sizes):
            text += " (one per batch)"
        return Verdict.failed(EPOCH_LOSSES, text + ": return one mean loss per epoch")
    if not np.isfinite(losses).all():  # e.g. np.mean([]) of an epoch that trained on nothing
        shown = ", ".join(f"{v:.6g}" for v in losses)
        why = (
            ": train_model trained on no batch, and the mean of no losses is nan; call "
            "train_step on each minibatch and average the losses it returns"
            if len(sizes) == 0
            else ""
        )
        return Verdict.failed(
            EPOCH_LOSSES,
            f"your losses list is [{shown}], not the mean loss of each epoch{why}",
        )
    spans = epoch_spans(sizes, len(inputs.train_y), num_epochs)
    if spans is None:
        return Verdict.passed(EPOCH_LOSSES)  # the batches are judged by the next test
    for epoch, span in enumerate(spans, start=1):
        problem = epoch_loss_problem(losses[epoch - 1], batches.losses[span], sizes[span])
        if problem:
            return Verdict.failed(EPOCH_LOSSES, f"epoch {epoch}: {problem}")
    return Verdict.passed(EPOCH_LOSSES)


def coverage_problem(epoch: int, batches: list[np.ndarray], num_rows: int, batch_size: int) -> str:
    """'' when the epoch's batches hold every row once, all of batch_size rows but a smaller last."""
    rows = np.concatenate(batches)
    unique = len(np.unique(rows))
    if len(rows) != num_rows or unique != num_rows:
        text = f"epoch {epoch} visited {unique} of {num_rows} rows"
        if len(rows) > unique:
            text += f" ({len(rows)} in all: some twice)"
        remainder = num_rows % batch_size
        if unique == len(rows) == num_rows - remainder and all(
            len(b) == batch_size for b in batches
        ):
            text += f": the last, smaller batch of {remainder} rows is missing; keep it"
        return text
    sizes = [len(b) for b in batches]
    if any(s != batch_size for s in sizes[:-1]) or sizes[-1] > batch_size:
        shown = ", ".join(map(str, sizes[:4])) + (", ..." if len(sizes) > 4 else "")
        return (
            f"epoch {epoch}'s batches had {shown} rows: with batch_size={batch_size} all but the "
            f"last should have {batch_size} rows"
        )
    return ""


def shuffling_problem(orders: list[np.ndarray]) -> str:
    """'' when each epoch's row order is shuffled and differs from the other epochs'."""
    if all(np.all(np.diff(order) > 0) for order in orders):
        return (
            "batches were not shuffled: every epoch visited the rows in their original order; "
            "shuffle them (torch.randperm) at the start of each epoch"
        )
    if len(orders) > 1 and all(np.array_equal(orders[0], o) for o in orders[1:]):
        return (
            "every epoch visited the rows in the same order: draw a fresh permutation in each "
            "epoch, not once before the loop"
        )
    return ""


def batch_rows(inputs: Q5Inputs, targets: np.ndarray) -> np.ndarray:
    """Which row of the grader's targets each batch row is (UNKNOWN_ROW for none)."""
    row_of = {row.tobytes(): i for i, row in enumerate(np.asarray(inputs.train_y, np.float32))}
    return np.array([row_of.get(row.tobytes(), UNKNOWN_ROW) for row in targets], np.int64)


def visits_verdict(inputs: Q5Inputs, outputs: Q5Outputs) -> Verdict:
    batches = training_batches(outputs)
    sizes, rows = batches.sizes, batch_rows(inputs, batches.targets)
    num_rows, num_epochs = len(inputs.train_y), int(inputs.num_epochs)
    batch_size = int(inputs.batch_size)
    if len(sizes) == 0:
        return Verdict.failed(
            VISITS_ROWS,
            "train_model trained on no batch: call train_step(model, optimiser, loss_fn, "
            "batch_inputs, batch_targets) for each minibatch",
        )
    if np.any(rows == UNKNOWN_ROW):
        return Verdict.failed(
            VISITS_ROWS,
            "some batches held targets that are not rows of `targets`: pass rows of the given "
            "inputs and targets to train_step, unchanged",
        )
    spans = epoch_spans(sizes, num_rows, num_epochs)
    if spans is None or len(rows) < int(sizes.sum()):  # (not all recorded: far too many rows)
        return Verdict.failed(
            VISITS_ROWS,
            f"train_model trained on {int(sizes.sum())} rows in {count(len(sizes), 'batch', 'batches')}; "
            f"{num_epochs} epochs of {num_rows} rows make {num_epochs * num_rows} rows",
        )
    batches = np.split(rows, np.cumsum(sizes)[:-1])
    epochs = [batches[span] for span in spans]
    coverage = next(
        (p for e, b in enumerate(epochs, 1) if (p := coverage_problem(e, b, num_rows, batch_size))),
        "",
    )
    shuffling = shuffling_problem([np.concatenate(b) for b in epochs])
    problems = [p for p in (coverage, shuffling) if p]
    return Verdict(VISITS_ROWS, 1.0 - 0.5 * len(problems), "; ".join(problems))


def check_train_model(inputs: Q5Inputs, outputs: Q5Outputs) -> list[Verdict]:
    return [
        epoch_losses_verdict(inputs, outputs),
        visits_verdict(inputs, outputs),
    ]


def judges(inputs: dict[str, Any]) -> Judges:
    asked = as_record(Q5Inputs, inputs)
    return {
        "train_step": lambda outputs: check_train_step(asked, as_record(Q5Outputs, outputs)),
        "train_model": lambda outputs: check_train_model(asked, as_record(Q5Outputs, outputs)),
    }


def illustrate(inputs: dict[str, Any], run: ProbeRun) -> Rollout | None:
    """For the feedback page: the model the student's train_model trained, predicting the grader's
    episode open-loop (each prediction fed back as the next input); None when it did not train."""
    from grader.labs.lab3.probes import models  # torch, when first used: see lab3/sgd.py

    outputs, episode = as_record(Q5Outputs, run.outputs), as_record(Q5Judging, judging(inputs))
    if run.status != "ok" or "train_model" in (outputs.errors or {}) or outputs.trained is None:
        return None
    states, actions = episode.rollout_states, episode.rollout_actions
    predicted = models.rollout(models.model_of(outputs.trained), states[0], actions)
    caption = (
        f"The grader's model after your train_model trained it ({NUM_EPOCHS} epochs on "
        f"{NUM_TRAIN} transitions), predicting a {len(actions)}-step episode from its first state, "
        "each prediction fed back as the next input. After so short a training some drift is "
        "expected; a model that has not learnt leaves the true curves within a few steps."
    )
    return Rollout(np.asarray(states), predicted, caption, labelled_variables())


# ---- For the lab's author: `python -m grader mutants` (docs/lab-authors.md) ----
# The mistakes students make in train_step and train_model, for `python -m grader mutants`. This
# module ships in the student kit: a rewrite never spells a line of the solution (a short
# fragment, or a function that finds the line by its shape).


def _line_with(lines: list[str], text: str) -> int:
    return next(i for i, line in enumerate(lines) if text in line)


def _zero_grad_dropped(source: str) -> str:
    lines = source.splitlines(keepends=True)
    del lines[_line_with(lines, ".zero_grad(")]
    return "".join(lines)


def _zero_grad_after_backward(source: str) -> str:
    """The gradients zeroed after back-propagation: the step sees none."""
    lines = source.splitlines(keepends=True)
    zero = lines.pop(_line_with(lines, ".zero_grad("))
    lines.insert(_line_with(lines, ".backward(") + 1, zero)
    return "".join(lines)


def _loss_after_step(source: str) -> str:
    """The loss returned is the batch's loss computed again after the optimiser's step."""
    return re.sub(r"return .*", "return loss_fn(model(inputs), targets).item()", source, count=1)


MISTAKES = (
    Mistake("zero_grad dropped", "train_step", _zero_grad_dropped, about=(SECOND_STEP,)),
    Mistake(
        "zero_grad moved after backward",
        "train_step",
        _zero_grad_after_backward,
        about=(FIRST_STEP,),
    ),
    Mistake("the loss taken after the step", "train_step", _loss_after_step, about=(RETURNS_LOSS,)),
    Mistake("the loss returned as a tensor", "train_step", (".item()", ""), about=(RETURNS_LOSS,)),
    Mistake(
        "batch slice one row too long",
        "train_model",
        ("+ batch_size]", "+ batch_size + 1]"),
        about=(VISITS_ROWS,),
    ),
    Mistake(
        "batch slice one row short",
        "train_model",
        ("[start", "[start + 1"),
        about=(VISITS_ROWS,),
    ),
    Mistake(
        "the last, smaller batch dropped",
        "train_model",
        ("len(inputs), batch_size)", "len(inputs) - batch_size + 1, batch_size)"),
        about=(VISITS_ROWS,),
    ),
    Mistake("never shuffled", "train_model", ("randperm", "arange"), about=(VISITS_ROWS,)),
    Mistake(
        "epoch losses summed, not averaged",
        "train_model",
        ("mean(", "sum("),
        about=(EPOCH_LOSSES,),
    ),
)
# ---- (end of the mutants declarations) ----

QUESTION = Question(
    id="Q5",
    tests=(
        Test(FIRST_STEP, "train_step", 1.0),
        Test(SECOND_STEP, "train_step", 0.5),
        Test(RETURNS_LOSS, "train_step", 0.25),
        Test(EPOCH_LOSSES, "train_model", 0.5),
        Test(VISITS_ROWS, "train_model", 1.0),
        Test(PREDICTS_WELL, "train_model", 0.75, hidden=True),
    ),
    make_inputs=make_inputs,
    judges=judges,
    probe="q5",
    lends=(LENT,),
    hidden_checks="grader.labs.lab3.hidden.q5",
    illustrate=illustrate,
    mistakes=MISTAKES,
)
