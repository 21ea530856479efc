"""Q5, hidden: the model the student's train_model trained predicts held-out transitions well."""

from __future__ import annotations

from dataclasses import replace
from typing import TYPE_CHECKING, Any

import numpy as np

from grader.checks import JUDGING, judging
from grader.checks.common import Judges, Verdict
from grader.kernel_side.artefact_io import as_data, as_record
from grader.labs.lab3.cartpole import transitions
from grader.labs.lab3.probes.records import Q5Inputs, Q5Judging, Q5Outputs
from grader.labs.lab3.questions.q5 import (
    NUM_TEST,
    PREDICTS_WELL,
    STATE_RANGE,
    close,
)

if TYPE_CHECKING:
    from grader.reference import Reference

GOOD_MODEL = 0.25  # a trained model's held-out MSE is below this fraction of "predict no change"


def make_inputs(
    rng: np.random.Generator, reference: Reference | None, public: dict[str, Any]
) -> dict[str, Any]:
    test_x, test_y = transitions(rng, NUM_TEST, STATE_RANGE)
    held_out = replace(as_record(Q5Judging, judging(public)), test_x=test_x, test_y=test_y)
    return {JUDGING: as_data(held_out)}


def predicts_well_verdict(inputs: Q5Inputs, held_out: Q5Judging, outputs: Q5Outputs) -> Verdict:
    from grader.labs.lab3.probes import models  # torch, when first used: see lab3/sgd.py

    test = held_out.test_x, held_out.test_y
    trained = models.mse(models.model_of(outputs.trained or {}), *test)
    untrained = models.mse(models.model_of(inputs.model_init), *test)
    baseline = float(np.mean((test[0][:, :4] - test[1]) ** 2))
    if trained <= GOOD_MODEL * baseline:
        return Verdict.passed(PREDICTS_WELL)
    text = (
        f"after train_model the held-out MSE is {trained:.2e} (untrained {untrained:.2e}; "
        f"predicting no change {baseline:.2e}); a trained model gets below {GOOD_MODEL * baseline:.2e}"
    )
    if close(outputs.trained or {}, inputs.model_init):
        text += ": the model's weights did not change (train the model you are given, in place)"
    return Verdict.failed(PREDICTS_WELL, text)


def judges(inputs: dict[str, Any]) -> Judges:
    asked, held_out = as_record(Q5Inputs, inputs), as_record(Q5Judging, judging(inputs))
    return {
        "train_model": lambda outputs: [
            predicts_well_verdict(asked, held_out, as_record(Q5Outputs, outputs))
        ]
    }
