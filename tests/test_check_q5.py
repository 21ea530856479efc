"""Q5 train_step and train_model.

Unit tests run the kernel-side probe in this process on a namespace of functions (the reference
with one function swapped), pass its outputs through the artefact files as the kernel would, and
check the verdicts: each mistake quickly, without a kernel. The corpus tests then grade whole
notebooks: each mistake loses exactly its own test's points, differently written answers get full
marks. They grade in this process too (tests/in_process.py: the notebook's functions, the
pipeline's inputs and seed, shown to grade as a kernel does by tests/test_in_process.py, which
also grades a differently written answer in a real kernel)."""

from __future__ import annotations

import linecache
import tempfile
import textwrap
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from corpus import lost, make_submission, without_body
from in_process import grade_in_process
from lab3 import LAB, namespace_of, probe, question

from grader import checks
from grader.kernel_side import artefact_io
from grader.kernel_side.artefact_io import as_record
from grader.labs.lab3 import sgd
from grader.labs.lab3.hidden import q5 as hidden_q5
from grader.labs.lab3.probes import models
from grader.labs.lab3.probes.records import Q5Inputs
from grader.labs.lab3.questions import q5
from grader.model.runs import ProbeRun
from grader.reference import load_reference

probe_q5 = probe("q5")

Q5 = "Q5: "
# Submissions that call float(loss) make PyTorch warn; that is theirs to hear, not the test's.
pytestmark = pytest.mark.filterwarnings("ignore:Converting a tensor with requires_grad")
REFERENCE = load_reference(LAB)
INPUTS = checks.make_inputs(question("Q5"), np.random.default_rng(5), REFERENCE)

# ---- the submissions: each mistake, and answers written differently -----------------------------

NO_ZERO_GRAD = """
    def train_step(model, optimiser, loss_fn, inputs, targets):
        predictions = model(inputs)
        loss = loss_fn(predictions, targets)
        loss.backward()
        optimiser.step()
        return loss.item()
    """
NO_STEP = """
    def train_step(model, optimiser, loss_fn, inputs, targets):
        optimiser.zero_grad()
        loss = loss_fn(model(inputs), targets)
        loss.backward()
        return loss.item()
    """
NO_BACKWARD = """
    def train_step(model, optimiser, loss_fn, inputs, targets):
        optimiser.zero_grad()
        loss = loss_fn(model(inputs), targets)
        optimiser.step()
        return loss.item()
    """
NO_BODY = without_body("train_step")
ZERO_GRAD_BEFORE_STEP = """
    def train_step(model, optimiser, loss_fn, inputs, targets):
        loss = loss_fn(model(inputs), targets)
        loss.backward()
        optimiser.zero_grad()
        optimiser.step()
        return loss.item()
    """
RETURNS_TENSOR = """
    def train_step(model, optimiser, loss_fn, inputs, targets):
        optimiser.zero_grad()
        loss = loss_fn(model(inputs), targets)
        loss.backward()
        optimiser.step()
        return loss
    """
RETURNS_LOSS_AFTER_STEP = """
    def train_step(model, optimiser, loss_fn, inputs, targets):
        optimiser.zero_grad()
        loss = loss_fn(model(inputs), targets)
        loss.backward()
        optimiser.step()
        with torch.no_grad():
            return loss_fn(model(inputs), targets).item()
    """
NO_SHUFFLE = """
    def train_model(model, optimiser, loss_fn, inputs, targets, num_epochs, batch_size):
        epoch_losses = []
        for _ in range(num_epochs):
            batch_losses = []
            for start in range(0, len(inputs), batch_size):
                batch = slice(start, start + batch_size)
                batch_losses.append(train_step(model, optimiser, loss_fn, inputs[batch], targets[batch]))
            epoch_losses.append(float(np.mean(batch_losses)))
        return epoch_losses
    """
DROPS_LAST_BATCH = """
    def train_model(model, optimiser, loss_fn, inputs, targets, num_epochs, batch_size):
        epoch_losses = []
        for _ in range(num_epochs):
            order = torch.randperm(len(inputs))
            batch_losses = []
            for start in range(0, len(inputs) - batch_size + 1, batch_size):
                batch = order[start : start + batch_size]
                batch_losses.append(train_step(model, optimiser, loss_fn, inputs[batch], targets[batch]))
            epoch_losses.append(float(np.mean(batch_losses)))
        return epoch_losses
    """
LAST_BATCH_LOSS = """
    def train_model(model, optimiser, loss_fn, inputs, targets, num_epochs, batch_size):
        epoch_losses = []
        for _ in range(num_epochs):
            order = torch.randperm(len(inputs))
            for start in range(0, len(inputs), batch_size):
                batch = order[start : start + batch_size]
                loss = train_step(model, optimiser, loss_fn, inputs[batch], targets[batch])
            epoch_losses.append(loss)
        return epoch_losses
    """
LOSS_PER_BATCH = """
    def train_model(model, optimiser, loss_fn, inputs, targets, num_epochs, batch_size):
        losses = []
        for _ in range(num_epochs):
            order = torch.randperm(len(inputs))
            for start in range(0, len(inputs), batch_size):
                batch = order[start : start + batch_size]
                losses.append(train_step(model, optimiser, loss_fn, inputs[batch], targets[batch]))
        return losses
    """
SHUFFLED_ONCE = """
    def train_model(model, optimiser, loss_fn, inputs, targets, num_epochs, batch_size):
        order = torch.randperm(len(inputs))
        epoch_losses = []
        for _ in range(num_epochs):
            batch_losses = []
            for start in range(0, len(inputs), batch_size):
                batch = order[start : start + batch_size]
                batch_losses.append(train_step(model, optimiser, loss_fn, inputs[batch], targets[batch]))
            epoch_losses.append(float(np.mean(batch_losses)))
        return epoch_losses
    """
SUMS_LOSSES = """
    def train_model(model, optimiser, loss_fn, inputs, targets, num_epochs, batch_size):
        epoch_losses = []
        for _ in range(num_epochs):
            order = torch.randperm(len(inputs))
            total = 0.0
            for start in range(0, len(inputs), batch_size):
                batch = order[start : start + batch_size]
                total += train_step(model, optimiser, loss_fn, inputs[batch], targets[batch])
            epoch_losses.append(total)
        return epoch_losses
    """
TRAINS_A_COPY = """
    def train_model(model, optimiser, loss_fn, inputs, targets, num_epochs, batch_size):
        model = copy.deepcopy(model)
        optimiser = torch.optim.Adam(model.parameters(), lr=1e-2)
        epoch_losses = []
        for _ in range(num_epochs):
            order = torch.randperm(len(inputs))
            batch_losses = []
            for start in range(0, len(inputs), batch_size):
                batch = order[start : start + batch_size]
                batch_losses.append(train_step(model, optimiser, loss_fn, inputs[batch], targets[batch]))
            epoch_losses.append(float(np.mean(batch_losses)))
        return epoch_losses
    """

# The training call removed: no batch is trained on, and each epoch's "mean" is np.mean([]), NaN.
NO_TRAINING = """
    def train_model(model, optimiser, loss_fn, inputs, targets, num_epochs, batch_size):
        epoch_losses = []
        for _ in range(num_epochs):
            order = torch.randperm(len(inputs))
            batch_losses = []
            for start in range(0, len(inputs), batch_size):
                batch = order[start : start + batch_size]
            epoch_losses.append(float(np.mean(batch_losses)))
        return epoch_losses
    """

ZERO_GRAD_LAST = """
    def train_step(model, optimiser, loss_fn, inputs, targets):
        loss = loss_fn(model(inputs), targets)
        loss.backward()
        optimiser.step()
        optimiser.zero_grad()
        return float(loss)
    """
SET_TO_NONE = """
    def train_step(model, optimiser, loss_fn, inputs, targets):
        optimiser.zero_grad(set_to_none=True)
        predictions = model.forward(inputs)
        loss = loss_fn(predictions, targets)
        loss.backward()
        optimiser.step()
        return loss.detach().cpu().numpy()[()]
    """
DATALOADER = """
    def train_model(model, optimiser, loss_fn, inputs, targets, num_epochs, batch_size):
        from torch.utils.data import DataLoader, TensorDataset

        loader = DataLoader(TensorDataset(inputs, targets), batch_size=batch_size, shuffle=True)
        epoch_losses = []
        for epoch in range(num_epochs):
            losses = [train_step(model, optimiser, loss_fn, x, y) for x, y in loader]
            epoch_losses.append(sum(losses) / len(losses))
        return epoch_losses
    """
WEIGHTED_MEAN = """
    def train_model(model, optimiser, loss_fn, inputs, targets, num_epochs, batch_size):
        history = []
        for _ in range(num_epochs):
            permutation = np.random.permutation(len(inputs))
            total, count = 0.0, 0
            for batch in np.array_split(permutation, range(batch_size, len(inputs), batch_size)):
                total += train_step(model, optimiser, loss_fn, inputs[batch], targets[batch]) * len(batch)
                count += len(batch)
            history.append(total / count)
        return np.array(history)
    """

# ---- unit tests: the probe in this process, the checks on its outputs ---------------------------


def namespace(sources: dict[str, str]) -> dict[str, Any]:
    """The reference functions (and the notebook's imports), then the given sources over them."""
    names = namespace_of(REFERENCE)
    exec("import copy\nimport random\n\nimport numpy as np\nimport torch", names)
    for name, source in sources.items():
        # Kept in linecache, as IPython keeps a cell's source, so that inspect.getsource works.
        filename = f"<submission {name}>"
        lines = textwrap.dedent(source).splitlines(keepends=True)
        linecache.cache[filename] = (sum(map(len, lines)), None, lines, filename)
        exec(compile("".join(lines), filename, "exec"), names)
    return names


def through_files(outputs: dict[str, Any]) -> dict[str, Any]:
    """The outputs as the grader reads them back from the kernel's artefact files."""
    with tempfile.TemporaryDirectory() as tmp:
        artefact_io.save(Path(tmp) / "out", outputs)
        return artefact_io.load(Path(tmp) / "out")


def outputs_of(sources: dict[str, str]) -> dict[str, Any]:
    return through_files(probe_q5.probe(namespace(sources), INPUTS))


def results_of(outputs: dict[str, Any], status: str = "ok") -> dict[str, Any]:
    run = ProbeRun("Q5", status, outputs, "stopped after 60 s" if status == "timeout" else "")
    return {t.name: t for t in checks.check(question("Q5"), INPUTS, run)}


def failing(results: dict[str, Any]) -> dict[str, str]:
    return {name: (t.detail or t.feedback) for name, t in results.items() if t.score < t.max_score}


@pytest.fixture(scope="module")
def solution_outputs() -> dict[str, Any]:
    return outputs_of({})


@pytest.mark.kernel
def test_the_solution_gets_full_marks(solution_outputs):
    assert failing(results_of(solution_outputs)) == {}


UNIT_CASES = {
    "no zero_grad": ({"train_step": NO_ZERO_GRAD}, {q5.SECOND_STEP: "call optimiser.zero_grad()"}),
    "no step": ({"train_step": NO_STEP}, {q5.FIRST_STEP: "call optimiser.step() after"}),
    "no backward": ({"train_step": NO_BACKWARD}, {q5.FIRST_STEP: "call loss.backward() before"}),
    "body gone": (
        {"train_step": NO_BODY},
        {
            q5.FIRST_STEP: "it never called loss_fn",
            q5.SECOND_STEP: "the second call of train_step did nothing",
            q5.RETURNS_LOSS: "returned NoneType None",
        },
    ),
    "zero_grad before step": (
        {"train_step": ZERO_GRAD_BEFORE_STEP},
        {q5.FIRST_STEP: "between loss.backward() and optimiser.step()"},
    ),
    "returns a tensor": ({"train_step": RETURNS_TENSOR}, {q5.RETURNS_LOSS: "return loss.item()"}),
    "returns the loss after the step": (
        {"train_step": RETURNS_LOSS_AFTER_STEP},
        {q5.RETURNS_LOSS: "the loss after the step"},
    ),
    "no shuffle": ({"train_model": NO_SHUFFLE}, {q5.VISITS_ROWS: "batches were not shuffled"}),
    "shuffled once": ({"train_model": SHUFFLED_ONCE}, {q5.VISITS_ROWS: "in the same order"}),
    "drops the last batch": (
        {"train_model": DROPS_LAST_BATCH},
        {q5.VISITS_ROWS: "epoch 1 visited 960 of 1000 rows: the last, smaller batch of 40 rows"},
    ),
    "last batch loss": (
        {"train_model": LAST_BATCH_LOSS},
        {q5.EPOCH_LOSSES: "(yours is the loss of its last batch)"},
    ),
    "one loss per batch": (
        {"train_model": LOSS_PER_BATCH},
        {q5.EPOCH_LOSSES: "your losses list has 48 entries for 3 epochs (one per batch)"},
    ),
    "sum of the batch losses": ({"train_model": SUMS_LOSSES}, {q5.EPOCH_LOSSES: "their sum"}),
    "trains on nothing": (
        {"train_model": NO_TRAINING},
        {
            q5.EPOCH_LOSSES: "your losses list is [nan, nan, nan], not the mean loss of each "
            "epoch: train_model trained on no batch, and the mean of no losses is nan",
            q5.VISITS_ROWS: "train_model trained on no batch",
            hidden_q5.PREDICTS_WELL: "the model's weights did not change",
        },
    ),
    "trains a copy": (
        {"train_model": TRAINS_A_COPY},
        {hidden_q5.PREDICTS_WELL: "the model's weights did not change"},
    ),
}


# A fake student's np.mean([]) (the "trains on nothing" mistake) warns here as it would in a kernel
STUDENT_WARNINGS = pytest.mark.filterwarnings(
    "ignore:Mean of empty slice:RuntimeWarning", "ignore:invalid value encountered:RuntimeWarning"
)


@pytest.mark.parametrize("case", sorted(UNIT_CASES))
@pytest.mark.kernel
@STUDENT_WARNINGS
def test_each_mistake_fails_its_own_test(case):
    sources, expected = UNIT_CASES[case]
    problems = failing(results_of(outputs_of(sources)))
    assert set(problems) == set(expected), problems
    for name, words in expected.items():
        assert words in problems[name]


@pytest.mark.parametrize(
    "sources",
    [
        {"train_step": ZERO_GRAD_LAST, "train_model": DATALOADER},
        {"train_step": SET_TO_NONE, "train_model": WEIGHTED_MEAN},
    ],
    ids=["zero-grad-last+dataloader", "set-to-none+weighted-mean"],
)
def test_differently_written_answers_pass(sources):
    assert failing(results_of(outputs_of(sources))) == {}


def test_the_expected_step_is_what_the_reference_train_step_does():
    # The check works out one SGD step by definition (it ships to students without the solution);
    # the solution's train_step must agree with it, twice in a row.
    train_step = namespace_of(REFERENCE, "train_step")["train_step"]
    asked = as_record(Q5Inputs, INPUTS)
    model = models.model_of(asked.step_init)
    optimiser = torch.optim.SGD(model.parameters(), lr=float(asked.step_lr))
    weights = dict(asked.step_init)
    for step in (1, 2):
        x, y = INPUTS[f"step_x{step}"], INPUTS[f"step_y{step}"]
        expected = sgd.expected_step(weights, x, y, float(asked.step_lr))
        loss = train_step(model, optimiser, F.mse_loss, torch.as_tensor(x), torch.as_tensor(y))
        weights = models.parameters(model)
        assert sgd.close(weights, expected.weights)
        assert sgd.close(models.gradients(model), expected.grads)
        assert np.isclose(loss, expected.loss, **q5.LOSS_TOL)
        assert not sgd.close(weights, asked.step_init)  # it did move


def test_unshuffled_and_incomplete_epochs_lose_both_halves(solution_outputs):
    # Hand-built: every epoch takes the rows in their original order and stops 40 rows short.
    targets = INPUTS["train_y"][np.tile(np.arange(960), 3)]
    outputs = dict(solution_outputs, batch_targets=targets)
    outputs.update(
        batch_sizes=np.full(45, 64), batch_losses=np.full(45, 0.5), losses=np.full(3, 0.5)
    )
    outputs.update(batch_grad_enabled=np.ones(45, bool), batch_requires_grad=np.ones(45, bool))
    result = results_of(outputs)[q5.VISITS_ROWS]
    assert result.score == 0.0
    assert "960 of 1000" in result.feedback and "not shuffled" in result.feedback
    assert q5.EPOCH_LOSSES not in failing(results_of(outputs))


def test_unknown_rows_and_no_batches(solution_outputs):
    outputs = dict(solution_outputs)
    outputs["batch_targets"] = outputs["batch_targets"].copy()
    outputs["batch_targets"][3] += 1.0  # a row that is not one of the grader's targets
    assert "not rows of `targets`" in failing(results_of(outputs))[q5.VISITS_ROWS]
    outputs.update(batch_sizes=np.zeros(0, np.int64), batch_targets=np.zeros((0, 4), np.float32))
    outputs.update(batch_grad_enabled=np.zeros(0, bool), batch_requires_grad=np.zeros(0, bool))
    outputs["batch_losses"] = np.zeros(0)
    problems = failing(results_of(outputs))
    assert set(problems) == {q5.VISITS_ROWS}  # the losses cannot be split into epochs: not judged
    assert "trained on no batch" in problems[q5.VISITS_ROWS]


def test_wrong_number_of_rows_and_unreadable_losses(solution_outputs):
    outputs = dict(solution_outputs)
    outputs.update(
        {
            name: outputs[name][:-1]
            for name in outputs
            if name.startswith("batch_") and "target" not in name
        }
    )
    outputs["batch_targets"] = outputs["batch_targets"][: int(outputs["batch_sizes"].sum())]
    assert "make 3000 rows" in failing(results_of(outputs))[q5.VISITS_ROWS]
    outputs = dict(solution_outputs, losses_readable=False, returned_type="NoneType")
    assert "returned NoneType" in failing(results_of(outputs))[q5.EPOCH_LOSSES]


def test_a_function_that_cannot_run_scores_zero_for_its_own_tests_only(solution_outputs):
    error = {"kind": "NotImplementedError", "message": "", "excerpt": ""}
    outputs = {k: v for k, v in solution_outputs.items() if not k.startswith("step")}
    outputs["errors"] = {"train_step": error}
    problems = failing(results_of(outputs))
    assert set(problems) == {q5.FIRST_STEP, q5.SECOND_STEP, q5.RETURNS_LOSS}
    assert all("not implemented yet" in text for text in problems.values())
    timed_out = results_of({}, status="timeout")
    assert all(t.score == 0 and t.status == "timeout" for t in timed_out.values())


def rollout_error(rollout, steps: int = 20) -> float:
    return float(np.abs(rollout.predicted_states - rollout.true_states)[:steps].max())


def test_the_feedback_page_rollout_shows_the_trained_model(solution_outputs):
    trained = q5.illustrate(INPUTS, ProbeRun("Q5", "ok", solution_outputs))
    steps = len(checks.judging(INPUTS)["rollout_actions"])
    assert trained.true_states.shape == trained.predicted_states.shape == (steps + 1, 4)
    assert np.array_equal(trained.predicted_states[0], trained.true_states[0])
    assert trained.variables[2] == "pole angle (rad)"  # the page titles CartPole's variables
    untrained = q5.illustrate(
        INPUTS, ProbeRun("Q5", "ok", outputs_of({"train_model": TRAINS_A_COPY}))
    )
    # the picture is of the model train_model left: the trained one follows the truth far closer
    assert rollout_error(trained) < 0.2 * rollout_error(untrained)


def test_no_rollout_when_train_model_did_not_run(solution_outputs):
    error = {"kind": "NotImplementedError", "message": "", "excerpt": ""}
    failed = dict(solution_outputs, errors={"train_model": error})
    assert q5.illustrate(INPUTS, ProbeRun("Q5", "ok", failed)) is None
    assert q5.illustrate(INPUTS, ProbeRun("Q5", "timeout", {})) is None


def test_weights_that_make_no_model_cost_the_picture_only(solution_outputs):
    from grader.checks import grading

    broken = dict(solution_outputs, **{"trained/net.0.weight": np.zeros((2, 2), np.float32)})
    result = grading.judge(question("Q5"), INPUTS, ProbeRun("Q5", "ok", broken))
    assert result.rollout is None and result.tests


def test_the_probe_is_reproducible(solution_outputs):
    # (how long it takes is measured by benchmarks/grading.py)
    again = outputs_of({})
    assert np.array_equal(again["batch_targets"], solution_outputs["batch_targets"])


# ---- corpus tests: whole notebooks through the grader -------------------------------------------

WRONG = {
    "train-step-no-zero-grad.ipynb": ({"train_step": NO_ZERO_GRAD}, {q5.SECOND_STEP: "zero_grad"}),
    "train-step-no-step.ipynb": ({"train_step": NO_STEP}, {q5.FIRST_STEP: "optimiser.step()"}),
    "train-step-no-backward.ipynb": (
        {"train_step": NO_BACKWARD},
        {q5.FIRST_STEP: "computed the loss but never back-propagated it"},
    ),
    # A body that is gone passes no test of the function, "gradients reset" neither.
    "train-step-no-body.ipynb": (
        {"train_step": NO_BODY},
        {
            q5.FIRST_STEP: "never called loss_fn",
            q5.SECOND_STEP: "did nothing",
            q5.RETURNS_LOSS: "returned NoneType None",
        },
    ),
    "train-step-zero-grad-before-step.ipynb": (
        {"train_step": ZERO_GRAD_BEFORE_STEP},
        {q5.FIRST_STEP: "zero_grad() seems to run between loss.backward() and optimiser.step()"},
    ),
    "train-step-returns-tensor.ipynb": (
        {"train_step": RETURNS_TENSOR},
        {q5.RETURNS_LOSS: ".item()"},
    ),
    "train-step-returns-loss-after-step.ipynb": (
        {"train_step": RETURNS_LOSS_AFTER_STEP},
        {q5.RETURNS_LOSS: "the loss after the step"},
    ),
    "train-model-no-shuffle.ipynb": ({"train_model": NO_SHUFFLE}, {q5.VISITS_ROWS: "not shuffled"}),
    "train-model-drops-last-batch.ipynb": (
        {"train_model": DROPS_LAST_BATCH},
        {q5.VISITS_ROWS: "visited 960 of 1000 rows"},
    ),
    "train-model-trains-on-nothing.ipynb": (
        {"train_model": NO_TRAINING},
        {
            q5.EPOCH_LOSSES: "the mean of no losses is nan",
            q5.VISITS_ROWS: "trained on no batch",
            hidden_q5.PREDICTS_WELL: "weights did not change",
        },
    ),
    "train-model-last-batch-loss.ipynb": (
        {"train_model": LAST_BATCH_LOSS},
        {q5.EPOCH_LOSSES: "the loss of its last batch"},
    ),
}


def q5_lost(results) -> dict[str, str]:
    return {k[len(Q5) :]: v for k, v in lost(results).items() if k.startswith(Q5)}


@pytest.mark.parametrize("filename", sorted(WRONG))
@pytest.mark.kernel
@STUDENT_WARNINGS
def test_each_mistake_loses_its_own_points(tmp_path, filename):
    sources, expected = WRONG[filename]
    results = grade_in_process(make_submission(tmp_path, filename, sources), only="Q5")
    problems = q5_lost(results)
    assert set(problems) == set(expected), problems
    for name, words in expected.items():
        assert words in problems[name]


RIGHT = {
    "zero-grad-last-and-dataloader.ipynb": {
        "train_step": ZERO_GRAD_LAST,
        "train_model": DATALOADER,
    },
    "set-to-none-and-weighted-mean.ipynb": {
        "train_step": SET_TO_NONE,
        "train_model": WEIGHTED_MEAN,
    },
}


@pytest.mark.parametrize("filename", sorted(RIGHT))
def test_differently_written_answers_get_full_marks(tmp_path, filename):
    results = grade_in_process(make_submission(tmp_path, filename, RIGHT[filename]), only="Q5")
    assert results.question("Q5").score == results.question("Q5").max_score, q5_lost(results)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_the_feedback_rollout_is_the_model_s_own_predictions_bit_for_bit(seed):
    # models.rollout repeats ProbeModel.forward's operations without a module call a step: were
    # the model to change and the rollout not, this fails.
    rng = np.random.default_rng(seed)
    weights = {
        k: v + rng.normal(0, 0.5, v.shape).astype(np.float32)
        for k, v in models.initial_weights(seed).items()
    }
    model = models.model_of(weights)
    start = rng.normal(0, 0.1, 4).astype(np.float32)
    actions = rng.integers(0, 2, 200)
    expected = [start]
    with torch.no_grad():
        for action in actions:
            x = torch.as_tensor(np.append(expected[-1], np.float32(action)))[None]
            expected.append(model(x)[0].numpy())
    got = models.rollout(model, start, actions)
    assert got.dtype == np.float32 and np.array_equal(got, np.array(expected))
