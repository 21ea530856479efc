"""Q6 mse_loss and custom_loss.

mse_loss is compared with the mean squared error in value and gradient on tensors of several
shapes; whether it uses PyTorch's own MSE is read from its source in the submission's cells (with
the statements it depends on: an alias bound in another cell is seen) and from whether
`aten::mse_loss` was computed during its calls. custom_loss is checked for the properties of a loss on growing errors;
whether training with it lowers the error is a hidden test (hidden/q6.py).
"""

from __future__ import annotations

import ast
import re
import textwrap
from typing import TYPE_CHECKING, Any

import numpy as np

from grader.checks.common import Judges, Verdict
from grader.checks.source import SUBMITTED, function_source
from grader.kernel_side.artefact_io import as_data, as_record
from grader.labs.lab3.probes.records import Q6Inputs, Q6Outputs, in_order
from grader.model.lab import Declared, Mistake, Question, Test

if TYPE_CHECKING:
    from grader.reference import Reference

MSE_SHAPES = ((8, 4), (1, 4), (3, 5, 2), (7,))
CUSTOM_SCALES = (0.0, 0.25, 0.5, 1.0, 2.0, 4.0)  # the error is multiplied by each in turn
ROUNDING = 1e-7  # float32 rounding allowed below zero, and at zero error
LIBRARY_MSE = {"mse_loss", "MSELoss"}  # names whose call means PyTorch computes the MSE
VALUE_TOL = {"rtol": 1e-4, "atol": 1e-7}
GRADIENT_RTOL = 1e-4  # float32 gradients against float64 ones, relative to the largest
# Seconds: one call of a loss takes microseconds, the hidden test's training (48 steps) well under
# one. A hang in mse_loss, one in custom_loss and one in the training must fit in the question's
# probe budget (60 s) together, so that each costs its own tests only.
CALL_TIMEOUT = {"mse_loss": 10.0, "custom_loss": 10.0, "training": 30.0}

MSE_VALUE = "mse_loss: equals the mean squared error"
MSE_GRADIENT = "mse_loss: its gradient is right"
MSE_TENSOR_OPS = "mse_loss: written with tensor operations"
CUSTOM_VALID = "custom_loss: a valid loss"
CUSTOM_TRAINS = "custom_loss: training with it lowers the error"  # hidden


def custom_cases(rng: np.random.Generator) -> list[tuple[np.ndarray, np.ndarray]]:
    """(target, error) pairs: mixed-sign errors, errors all negative, and large errors."""
    shape = (16, 4)
    target = [rng.normal(size=shape) for _ in range(3)]
    error = [
        rng.normal(scale=0.2, size=shape),
        -np.abs(rng.normal(scale=0.2, size=shape)),
        rng.normal(scale=1.0, size=shape),
    ]
    return [
        (t.astype(np.float32), e.astype(np.float32)) for t, e in zip(target, error, strict=True)
    ]


LARGE_ERRORS = (1.0, 1e3)  # |error| from 1 to 1000: as far as a diverging model's predictions go


def large_error_case(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """(target, error) with errors of every size from 1 to 1000, of both signs."""
    shape = (16, 4)
    low, high = np.log10(LARGE_ERRORS)
    size = 10 ** rng.uniform(low, high, size=shape)
    error = np.where(rng.random(shape) < 0.5, -1.0, 1.0) * size
    return rng.normal(size=shape).astype(np.float32), error.astype(np.float32)


def make_inputs(rng: np.random.Generator, reference: Reference | None) -> dict[str, Any]:
    seed = int(rng.integers(2**31))
    preds, targets = {}, {}
    for i, shape in enumerate(MSE_SHAPES):
        preds[str(i)] = rng.normal(size=shape).astype(np.float32)
        targets[str(i)] = rng.normal(size=shape).astype(np.float32)
    cases = custom_cases(rng)
    large_target, large_error = large_error_case(rng)
    inputs = Q6Inputs(
        seed=seed,
        call_timeout=dict(CALL_TIMEOUT),
        mse_preds=preds,
        mse_targets=targets,
        custom_targets={str(j): target for j, (target, _) in enumerate(cases)},
        custom_errors={str(j): error for j, (_, error) in enumerate(cases)},
        custom_scales=list(CUSTOM_SCALES),
        custom_large_target=large_target,
        custom_large_error=large_error,
    )
    return as_data(inputs)


# ---- mse_loss --------------------------------------------------------------------------------


def shape_text(shape: tuple[int, ...]) -> str:
    return str(tuple(shape))


def grad_problem(returned: dict[str, Any], grad: np.ndarray) -> str:
    """Why no usable gradient came back to pred from a returned loss ("" when one did), from what the
    kernel saw when it back-propagated it and the gradient pred then had."""
    if not returned["is_tensor"]:
        return "not a tensor"
    if returned.get("backward_error"):
        return returned["backward_error"]
    if not returned.get("has_grad"):
        return "no gradient reached pred"
    if not np.isfinite(np.asarray(grad, np.float64)).all():
        return "the gradient is not finite"
    return ""


def mse_value_problem(returned: dict[str, Any], pred: np.ndarray, target: np.ndarray) -> str:
    expected = float(np.mean((pred.astype(np.float64) - target) ** 2))
    where = f"for pred and target of shape {shape_text(pred.shape)}"
    if returned["is_tensor"] and returned["shape"] != []:
        return (
            f"mse_loss returned a tensor of shape {shape_text(returned['shape'])} {where}: "
            "return a 0-dim tensor (one number, shape ())"
        )
    value = returned["value"]
    if returned["type"] == "NoneType":
        return (
            f"mse_loss returned None {where}: return the loss, a 0-dim tensor (a function whose "
            "return statement is missing returns None)"
        )
    if value is None:
        return f"mse_loss returned {returned['type']} {where}: return a 0-dim tensor"
    if np.isclose(value, expected, **VALUE_TOL):
        return ""
    text = f"mse_loss gave {value:.6g} {where}; the mean squared error is {expected:.6g}"
    if pred.size > 1 and np.isclose(value, expected * pred.size, **VALUE_TOL):
        text += ": yours is the sum, divide by the number of elements (or use .mean())"
    return text


def mse_gradient_problem(
    returned: dict[str, Any], grad: np.ndarray, pred: np.ndarray, target: np.ndarray
) -> str:
    """'' when the result is a tensor whose gradient with respect to pred is the MSE's."""
    if returned["type"] == "NoneType":
        return "mse_loss returned None: there is no loss to back-propagate (see the value test)"
    if not returned["is_tensor"]:
        return (
            f"mse_loss returned a {returned['type']}, not a tensor: no gradient can flow back "
            "through it; keep the result a tensor (no .item() or float())"
        )
    if problem := grad_problem(returned, grad):
        return (
            f"mse_loss's result has no gradient with respect to pred ({problem}): "
            "build it from pred with tensor operations; torch.tensor(...), .detach() or .item() "
            "cut it off from pred"
        )
    expected = 2 * (pred.astype(np.float64) - target) / pred.size
    # The gradient's value, not only its direction: a sum's gradient points the same way as the
    # mean's, pred.numel() times as long, and a step with it is that many times too large.
    if np.allclose(grad, expected, rtol=GRADIENT_RTOL, atol=GRADIENT_RTOL * np.abs(expected).max()):
        return ""
    where = f"for pred of shape {shape_text(pred.shape)}"
    c = float(np.sum(grad * expected) / np.sum(expected**2))
    if c > 0 and np.allclose(
        grad, c * expected, rtol=GRADIENT_RTOL, atol=GRADIENT_RTOL * c * np.abs(expected).max()
    ):
        if pred.size > 1 and np.isclose(c, pred.size, rtol=GRADIENT_RTOL):
            return (
                f"{where} the gradient of mse_loss with respect to pred is {pred.size} times that "
                "of the mean squared error, 2 * (pred - target) / pred.numel(): it is the sum's "
                "gradient; divide by the number of elements (or use .mean())"
            )
        return (
            f"{where} the gradient of mse_loss with respect to pred is {c:.3g} times that of the "
            "mean squared error, 2 * (pred - target) / pred.numel(): it points the right way, but "
            "a training step with it would be that many times too large or too small"
        )
    return (
        f"{where} the gradient of mse_loss with respect to pred is not that of the mean squared "
        "error, 2 * (pred - target) / pred.numel()"
    )


def library_uses_in(source: str) -> list[str]:
    """Where a function's source (with the statements it depends on) names PyTorch's MSE:
    `F.mse_loss`, `nn.MSELoss`, an import of either, or the name as a string (`getattr`)."""
    try:
        tree = ast.parse(textwrap.dedent(source))
    except SyntaxError:
        return []
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and node.attr in LIBRARY_MSE:
            found.append(ast.unparse(node))
        elif isinstance(node, ast.ImportFrom) and any(a.name in LIBRARY_MSE for a in node.names):
            found.append(ast.unparse(node))
        elif isinstance(node, ast.Name) and node.id == "MSELoss":
            found.append(node.id)
        elif isinstance(node, ast.Constant) and node.value in LIBRARY_MSE:
            found.append(repr(node.value))
    return found


def mse_verdicts(inputs: Q6Inputs, outputs: Q6Outputs, source: str) -> list[Verdict]:
    """`source`: mse_loss as the grader read it in the submission's cells ("" where it has none
    to read: the self-check)."""
    cases = list(
        zip(
            outputs.mse_returned or [],
            in_order(outputs.mse_grads),
            in_order(inputs.mse_preds),
            in_order(inputs.mse_targets),
            strict=True,
        )
    )
    value = next((p for r, _, x, y in cases if (p := mse_value_problem(r, x, y))), "")
    gradient = next((p for r, g, x, y in cases if (p := mse_gradient_problem(r, g, x, y))), "")
    names = library_uses_in(source)
    nothing = next((r for r, _, _, _ in cases if r["value"] is None and not r["is_tensor"]), None)
    if nothing is not None:
        # A function that returns nothing (its body gone, a missing return) is not written yet:
        # there are no tensor operations to credit.
        library = (
            f"mse_loss returned {nothing.get('repr', nothing['type'])}, not a loss: compute the "
            "mean squared error of pred and target with tensor operations and return it"
        )
    elif names:
        library = f"mse_loss uses {names[0]}: write it yourself with tensor operations"
    elif outputs.mse_library_calls:
        library = (
            "mse_loss computes PyTorch's own MSE (torch.nn.functional.mse_loss ran during its "
            "calls): write it yourself with tensor operations"
        )
    else:
        library = ""
    return [
        Verdict(name, 0.0, problem) if problem else Verdict.passed(name)
        for name, problem in (
            (MSE_VALUE, value),
            (MSE_GRADIENT, gradient),
            (MSE_TENSOR_OPS, library),
        )
    ]


# ---- custom_loss -----------------------------------------------------------------------------


def differentiable_problem(returned: dict[str, Any], grad: np.ndarray) -> str:
    if not returned["is_tensor"]:
        return (
            f"custom_loss returned a {returned['type']}: return a tensor, so that it can be "
            "differentiated (no .item() or float())"
        )
    if returned["shape"] != []:
        return (
            f"custom_loss returned a tensor of shape {shape_text(returned['shape'])}: reduce it to "
            "one number, a 0-dim tensor (for instance with .mean())"
        )
    if problem := grad_problem(returned, grad):
        return f"custom_loss cannot be differentiated with respect to pred ({problem})"
    return ""


def overflow_problem(outputs: Q6Outputs) -> str:
    """Why custom_loss is no use for errors as large as a diverging model's ("" when it stays
    finite there, value and gradient)."""
    if outputs.custom_large_value is None:  # not asked (an older self-check's inputs)
        return ""
    value = outputs.custom_large_value
    grad = np.asarray(outputs.custom_large_grad, np.float64)
    if np.isfinite(value) and np.isfinite(grad).all():
        return ""
    what = f"returned {value:g}" if not np.isfinite(value) else "returned a finite value"
    if not np.isfinite(grad).all():
        what += " and a gradient that is not finite"
    return (
        f"custom_loss overflows for large errors (with errors up to {LARGE_ERRORS[1]:g}, as a "
        f"diverging model makes, it {what}): a loss must stay finite for large errors. "
        "torch.cosh overflows beyond about 89 in float32; write it in a stable form, for "
        "log(cosh(e)): |e| + log1p(exp(-2|e|)) - log(2), or use F.huber_loss or F.smooth_l1_loss"
    )


def custom_problems(outputs: Q6Outputs) -> tuple[int, list[str]]:
    """How many of the four properties of a loss custom_loss lacks, and what is wrong with it:
    a differentiable 0-dim tensor that stays finite for large errors, never negative, 0 at zero
    error, growing with the error."""
    values = np.asarray(outputs.custom_values)
    returned, grad = outputs.custom_returned or {}, np.asarray(outputs.custom_grad)
    usable = differentiable_problem(returned, grad) or overflow_problem(outputs)
    problems = [p for p in [usable] if p]
    if np.isnan(values).any():
        text = "custom_loss did not return a single number, so its values could not be checked"
        return 4, [*problems, text]
    if values.min() < -ROUNDING:
        problems.append(
            f"custom_loss can be negative ({values.min():.3g}): a loss is never below 0 "
            "(square the error or take its absolute value before averaging)"
        )
    at_zero = values[:, 0]
    if np.abs(at_zero).max() > ROUNDING:
        problems.append(
            f"custom_loss is {at_zero[np.argmax(np.abs(at_zero))]:.3g}, not 0, when pred == target"
        )
    growing = np.all(np.diff(values, axis=1) > 0, axis=1)
    if not growing.all():
        j = int(np.argmin(growing))
        shown = ", ".join(f"{v:.3g}" for v in values[j])
        scales = ", ".join(f"{k:g}" for k in CUSTOM_SCALES)
        problems.append(
            f"custom_loss does not grow with the error: with the error multiplied by {scales} "
            f"it gave {shown}"
        )
    return len(problems), problems


def custom_valid_verdict(outputs: Q6Outputs) -> Verdict:
    """A quarter of the points for each property of a loss that custom_loss has."""
    failed, problems = custom_problems(outputs)
    return Verdict(CUSTOM_VALID, 1.0 - failed / 4, "; ".join(problems))


def judges(inputs: dict[str, Any]) -> Judges:
    asked = as_record(Q6Inputs, inputs)
    source = function_source(inputs.get(SUBMITTED, []), "mse_loss")
    return {
        "mse_loss": lambda outputs: mse_verdicts(asked, as_record(Q6Outputs, outputs), source),
        "custom_loss": lambda outputs: [custom_valid_verdict(as_record(Q6Outputs, outputs))],
    }


# ---- For the lab's author: `python -m grader mutants` (docs/lab-authors.md) ----
# The mistakes students make in mse_loss and custom_loss, and the mutants that rightly lose no
# points, for `python -m grader mutants`. This module ships in the student kit: a rewrite never
# spells a line of the solution (a short fragment, or a function that finds the line by its shape).


def _library_loss(source: str) -> str:
    return re.sub(
        r"return .*", "return torch.nn.functional.mse_loss(pred, target)", source, count=1
    )


def _not_squared(source: str) -> str:
    """The error's absolute value where its square was."""
    return re.sub(r"\s*\*\*\s*2", ".abs()", source, count=1)


def _returns_a_float(source: str) -> str:
    return re.sub(r"return (.*)", r"return float(\1)", source, count=1)


MISTAKES = (
    Mistake(
        "summed: .mean() -> .sum()",
        "mse_loss",
        (".mean()", ".sum()"),
        about=(MSE_VALUE, MSE_GRADIENT),
    ),
    Mistake(
        "a float returned (.item())", "mse_loss", (".mean()", ".mean().item()"), (MSE_GRADIENT,)
    ),
    Mistake("the library's loss", "mse_loss", _library_loss, about=(MSE_TENSOR_OPS,)),
    Mistake("the error not squared", "mse_loss", _not_squared, about=(MSE_VALUE,)),
    Mistake("a float returned", "custom_loss", _returns_a_float, about=(CUSTOM_VALID,)),
)
# custom_loss is the student's own: the solution's loss with another scale, or times another
# positive factor, is still a valid loss that trains.
OWN_LOSS = (
    "another scale or positive factor of the solution's loss: still a valid loss of one's own"
)
EQUIVALENT = (
    Declared("custom_loss", ("0.1", "1.1"), OWN_LOSS),
    Declared("custom_loss", ("0.1", "-0.9"), OWN_LOSS),
    Declared("custom_loss", ("/ scale", "* scale"), OWN_LOSS),
    Declared("custom_loss", ("scale**2", "scale*2"), OWN_LOSS),
    Declared("custom_loss", ("scale**2", "scale**3"), OWN_LOSS),
    Declared("custom_loss", ("scale**2", "scale**1"), OWN_LOSS),
)
# ---- (end of the mutants declarations) ----

QUESTION = Question(
    id="Q6",
    tests=(
        Test(MSE_VALUE, "mse_loss", 0.5),
        Test(MSE_GRADIENT, "mse_loss", 0.25),
        Test(MSE_TENSOR_OPS, "mse_loss", 0.25),
        Test(CUSTOM_VALID, "custom_loss", 0.5),
        Test(CUSTOM_TRAINS, "custom_loss", 0.5, hidden=True),
    ),
    make_inputs=make_inputs,
    judges=judges,
    probe="q6",
    hidden_checks="grader.labs.lab3.hidden.q6",
    mistakes=MISTAKES,
    equivalent=EQUIVALENT,
)
