"""Q2 in the kernel: call moving_average (with the reference standardise, when lent)."""

from __future__ import annotations

from typing import Any

import numpy as np

from ..calls import lent_callee, timeout_of
from .q1 import returned_values


def probe(namespace: dict[str, Any], inputs: dict[str, Any]) -> dict[str, Any]:
    timeout = timeout_of(inputs, "moving_average")
    outputs: dict[str, Any] = {"errors": {}}
    with lent_callee(namespace, inputs, "standardise"):
        for key, cases in (("returned", "cases"), ("long_returned", "long_cases")):
            calls = [(np.asarray(x), k) for x, k in inputs.get(cases, [])]
            outputs[key], error = returned_values(namespace, "moving_average", calls, timeout)
            if error:
                outputs["errors"]["moving_average"] = error
                break
    return outputs
