"""Q6, hidden: a short training run with the student's custom_loss (through the reference
train_model, in the kernel) lowers the held-out MSE."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from grader.checks.common import Judges, Verdict
from grader.labs.lab3.probes import models
from grader.labs.lab3.questions.q5 import BATCH_SIZE, MODEL_LR, NUM_EPOCHS, cartpole_transitions
from grader.labs.lab3.questions.q6 import CUSTOM_TRAINS

if TYPE_CHECKING:
    from grader.reference import Reference

NUM_TRAIN, NUM_TEST = 1000, 500
LOWERS_ERROR = 0.5  # training must at least halve the error of the untrained model and baseline


def make_inputs(
    rng: np.random.Generator, reference: Reference | None, public: dict[str, Any]
) -> dict[str, Any]:
    if reference is None:
        raise ValueError("the custom_loss training test needs the reference train_model")
    x, y = cartpole_transitions(rng, NUM_TRAIN + NUM_TEST)
    return {
        **models.initial_weights(int(rng.integers(2**31)), "model_init"),
        "model_lr": MODEL_LR,
        "num_epochs": NUM_EPOCHS,
        "batch_size": BATCH_SIZE,
        "train_x": x[:NUM_TRAIN],
        "train_y": y[:NUM_TRAIN],
        "test_x": x[NUM_TRAIN:],
        "test_y": y[NUM_TRAIN:],
        "train_model_source": reference.source_of("train_step", "train_model"),
    }


def custom_trains_verdict(inputs: dict[str, Any], outputs: dict[str, Any]) -> Verdict:
    if "training_error" in outputs:
        error = outputs["training_error"]
        if error.get("kind") == "timeout":  # (no excerpt: it would show the reference's lines)
            return Verdict(CUSTOM_TRAINS, 0.0, error["message"], "timeout")
        return Verdict.failed(
            CUSTOM_TRAINS,
            f"training with custom_loss failed: {error['kind']}: {error['message']}",
        )
    test = inputs["test_x"], inputs["test_y"]
    trained = models.mse(models.model_from(outputs, "trained"), *test)
    untrained = models.mse(models.model_from(inputs, "model_init"), *test)
    baseline = float(np.mean((test[0][:, :4] - test[1]) ** 2))
    target = LOWERS_ERROR * min(untrained, baseline)
    if trained <= target:
        return Verdict.passed(CUSTOM_TRAINS)
    return Verdict.failed(
        CUSTOM_TRAINS,
        f"after a short training with custom_loss the held-out MSE is {trained:.2e} (untrained "
        f"{untrained:.2e}; predicting no change {baseline:.2e}); it should get below {target:.2e}",
    )


def judges(inputs: dict[str, Any]) -> Judges:
    return {"custom_loss": lambda outputs: [custom_trains_verdict(inputs, outputs)]}
