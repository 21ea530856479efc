"""Q1 in the kernel: call standardise on each of the grader's arrays; keep what it returned."""

from __future__ import annotations

from typing import Any

import numpy as np

from ..artefact_io import as_data, as_record
from ..calls import call
from .records import Q1Inputs, Returned


def returned_values(
    namespace: dict[str, Any], name: str, calls: list[tuple], timeout: float | None
) -> tuple[list, dict | None]:
    """Each call's return value as a list of floats (None where it is not numbers); the first
    call that fails ends the calls, with its error."""
    values: list = []
    for args in calls:
        result = call(namespace, name, *args, timeout=timeout)
        if not result.ok:
            return values, result.error
        try:
            values.append(np.asarray(result.value, dtype=float).tolist())
        except Exception:  # noqa: BLE001 - not an array of numbers: nothing to compare
            values.append(None)
    return values, None


def probe(namespace: dict[str, Any], data: dict[str, Any]) -> dict[str, Any]:
    inputs = as_record(Q1Inputs, data)
    calls = [(np.asarray(case),) for case in inputs.cases]
    timeout = inputs.call_timeout.get("standardise")
    values, error = returned_values(namespace, "standardise", calls, timeout)
    return as_data(Returned({"standardise": error} if error else {}, values))
