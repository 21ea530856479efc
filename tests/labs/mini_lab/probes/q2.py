"""Q2 in the kernel: call moving_average (with the reference standardise, when lent)."""

from __future__ import annotations

from typing import Any

import numpy as np

from ..artefact_io import as_data, as_record
from ..calls import lent_callee
from .q1 import returned_values
from .records import Q2Inputs, Returned


def probe(namespace: dict[str, Any], data: dict[str, Any]) -> dict[str, Any]:
    inputs = as_record(Q2Inputs, data)
    timeout = inputs.call_timeout.get("moving_average")
    outputs = Returned()
    with lent_callee(namespace, data, "standardise"):
        calls = [(np.asarray(x), k) for x, k in inputs.cases]
        outputs.returned, error = returned_values(namespace, "moving_average", calls, timeout)
        if not error and inputs.long_cases is not None:
            calls = [(np.asarray(x), k) for x, k in inputs.long_cases]
            outputs.long_returned, error = returned_values(
                namespace, "moving_average", calls, timeout
            )
        if error:
            outputs.errors["moving_average"] = error
    return as_data(outputs)
