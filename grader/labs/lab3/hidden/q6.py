"""Q6, hidden: a short training run with the student's custom_loss (through the reference
train_model, in the kernel) lowers the held-out MSE."""

from __future__ import annotations

from dataclasses import replace
from typing import TYPE_CHECKING, Any

import numpy as np

from grader.checks import JUDGING, judging
from grader.checks.common import BUILTIN_EXCEPTIONS, ON_HIDDEN, Judges, Verdict
from grader.kernel_side.artefact_io import as_data, as_record
from grader.labs.lab3.cartpole import transitions
from grader.labs.lab3.probes.records import Q6Inputs, Q6Judging, Q6Outputs
from grader.labs.lab3.questions.q5 import BATCH_SIZE, MODEL_LR, NUM_EPOCHS, STATE_RANGE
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
    from grader.labs.lab3.probes import models  # torch, when first used: see lab3/sgd.py

    x, y = transitions(rng, NUM_TRAIN + NUM_TEST, STATE_RANGE)
    asked = replace(
        as_record(Q6Inputs, public),
        model_init=models.initial_weights(int(rng.integers(2**31))),
        model_lr=MODEL_LR,
        num_epochs=NUM_EPOCHS,
        batch_size=BATCH_SIZE,
        train_x=x[:NUM_TRAIN],
        train_y=y[:NUM_TRAIN],
        train_model_source=reference.source_of("train_step", "train_model"),
    )
    held_out = Q6Judging(test_x=x[NUM_TRAIN:], test_y=y[NUM_TRAIN:])
    return {**as_data(asked), JUDGING: as_data(held_out)}


def custom_trains_verdict(inputs: Q6Inputs, held_out: Q6Judging, outputs: Q6Outputs) -> Verdict:
    from grader.labs.lab3.probes import models  # torch, when first used: see lab3/sgd.py

    if outputs.training_error is not None:
        error = outputs.training_error
        kind = error.get("kind", "error")
        if kind == "timeout":  # (no excerpt: it would show the reference's lines)
            public = f"a short training with custom_loss did not finish in time {ON_HIDDEN}"
            return Verdict(CUSTOM_TRAINS, 0.0, error["message"], "timeout", public)
        shown = kind if kind in BUILTIN_EXCEPTIONS else "an exception"
        return Verdict(
            CUSTOM_TRAINS,
            0.0,
            f"training with custom_loss failed: {kind}: {error['message']}",
            "failed",
            f"training with custom_loss failed ({shown}) {ON_HIDDEN}",
        )
    test = held_out.test_x, held_out.test_y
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
    asked, held_out = as_record(Q6Inputs, inputs), as_record(Q6Judging, judging(inputs))
    return {
        "custom_loss": lambda outputs: [
            custom_trains_verdict(asked, held_out, as_record(Q6Outputs, outputs))
        ]
    }
