"""Q6, hidden: a short training run with the student's custom_loss (through the reference
train_model, in the kernel) lowers the held-out MSE."""

from __future__ import annotations

from dataclasses import replace
from typing import TYPE_CHECKING, Any

import numpy as np

from grader.checks.common import Judges, Verdict
from grader.kernel_side.artefact_io import as_data, as_record
from grader.labs.lab3.probes import models
from grader.labs.lab3.probes.records import Q6Inputs, Q6Outputs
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
    asked = replace(
        as_record(Q6Inputs, public),
        model_init=models.initial_weights(int(rng.integers(2**31))),
        model_lr=MODEL_LR,
        num_epochs=NUM_EPOCHS,
        batch_size=BATCH_SIZE,
        train_x=x[:NUM_TRAIN],
        train_y=y[:NUM_TRAIN],
        test_x=x[NUM_TRAIN:],
        test_y=y[NUM_TRAIN:],
        train_model_source=reference.source_of("train_step", "train_model"),
    )
    return as_data(asked)


def custom_trains_verdict(inputs: Q6Inputs, outputs: Q6Outputs) -> Verdict:
    if outputs.training_error is not None:
        error = outputs.training_error
        if error.get("kind") == "timeout":  # (no excerpt: it would show the reference's lines)
            return Verdict(CUSTOM_TRAINS, 0.0, error["message"], "timeout")
        return Verdict.failed(
            CUSTOM_TRAINS,
            f"training with custom_loss failed: {error['kind']}: {error['message']}",
        )
    test = inputs.test_x, inputs.test_y
    trained = models.mse(models.model_of(outputs.trained or {}), *test)
    untrained = models.mse(models.model_of(inputs.model_init or {}), *test)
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
    asked = as_record(Q6Inputs, inputs)
    return {
        "custom_loss": lambda outputs: [custom_trains_verdict(asked, as_record(Q6Outputs, outputs))]
    }
