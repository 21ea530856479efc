"""Q6 mse_loss and custom_loss.

Unit tests run the kernel-side probe in this process on a namespace of functions (the reference
with one function swapped) and check the verdicts on its outputs, read back through the artefact
files. The corpus tests grade whole notebooks: each mistake loses its own points, differently
written answers get full marks. They grade in this process too (tests/in_process.py, shown to
grade as a kernel does by tests/test_in_process.py, which also grades a differently written
answer in a real kernel)."""

from __future__ import annotations

import linecache
import tempfile
import textwrap
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch.nn.functional as F
from corpus import lost, make_submission, mutated, without_body
from in_process import grade_in_process
from lab3 import LAB, namespace_of, probe, question

from grader import checks
from grader.checks.source import function_source
from grader.kernel_side import artefact_io
from grader.labs.lab3.hidden import q6 as hidden_q6
from grader.labs.lab3.questions import q6
from grader.model.runs import ProbeRun
from grader.reference import load_reference

probe_q6 = probe("q6")

Q6 = "Q6: "
# Submissions that call float(loss) make PyTorch warn; that is theirs to hear, not the test's.
pytestmark = pytest.mark.filterwarnings("ignore:Converting a tensor with requires_grad")
REFERENCE = load_reference(LAB)
INPUTS = checks.make_inputs(question("Q6"), np.random.default_rng(6), REFERENCE)

# ---- the submissions: each mistake, and answers written differently -----------------------------

MSE_LIBRARY = """
    def mse_loss(pred, target):
        return F.mse_loss(pred, target)
    """
MSE_MODULE = """
    def mse_loss(pred, target):
        return nn.MSELoss()(pred, target)
    """
MSE_SUM = mutated("mse_loss", ".mean()", ".sum()")
MSE_NO_BODY = without_body("mse_loss")
MSE_ITEM = """
    def mse_loss(pred, target):
        return ((pred - target) ** 2).mean().item()
    """
MSE_NEW_TENSOR = """
    def mse_loss(pred, target):
        return torch.tensor(((pred - target) ** 2).mean().item())
    """
MSE_KEEPDIM = """
    def mse_loss(pred, target):
        return ((pred - target) ** 2).reshape(1, -1).mean(dim=1)
    """
MSE_ROOT = """
    def mse_loss(pred, target):
        return ((pred - target) ** 2).mean().sqrt()
    """
MSE_ABSOLUTE = """
    def mse_loss(pred, target):
        return (pred - target).abs().mean()
    """
MSE_TORCH_MEAN = """
    def mse_loss(pred, target):
        return torch.mean((pred - target) ** 2)
    """
MSE_SUM_OVER_NUMEL = """
    def mse_loss(pred, target):
        squared = (pred - target) ** 2
        return squared.sum() / pred.numel()
    """
CUSTOM_MEAN_ERROR = """
    def custom_loss(pred, target):
        return (pred - target).mean()
    """
CUSTOM_PLUS_ONE = """
    def custom_loss(pred, target):
        return ((pred - target) ** 2).mean() + 1
    """
CUSTOM_FLOAT = """
    def custom_loss(pred, target):
        return float(((pred - target) ** 2).mean())
    """
CUSTOM_PER_ELEMENT = """
    def custom_loss(pred, target):
        return (pred - target).abs()
    """
CUSTOM_HUBER = """
    def custom_loss(pred, target):
        # Huber: quadratic near 0, linear for large errors.
        return F.huber_loss(pred, target, delta=0.5)
    """
CUSTOM_SMOOTH_L1 = """
    def custom_loss(pred, target):
        return F.smooth_l1_loss(pred, target)
    """
CUSTOM_LOG_COSH = """
    def custom_loss(pred, target):
        return torch.log(torch.cosh(pred - target)).mean()  # inf beyond errors of about 89
    """
CUSTOM_STABLE_LOG_COSH = """
    def custom_loss(pred, target):
        # log(cosh(e)) in a form that cannot overflow: |e| + log(1 + exp(-2|e|)) - log(2)
        e = (pred - target).abs()
        return (e + torch.log1p(torch.exp(-2 * e)) - 0.6931471805599453).mean()
    """

# ---- unit tests: the probe in this process, the checks on its outputs ---------------------------


def namespace(sources: dict[str, str]) -> dict[str, Any]:
    """The reference functions (and the notebook's imports), then the given sources over them."""
    names = namespace_of(REFERENCE)
    exec("import torch\nimport torch.nn.functional as F\nfrom torch import nn", names)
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
    return through_files(probe_q6.probe(namespace(sources), INPUTS))


def results_of(outputs: dict[str, Any], sources: dict[str, str] | None = None) -> dict[str, Any]:
    """The verdicts on `outputs`; the grader reads the functions' `sources` as the submission's
    cells (none given: it reads none, as in the self-check without a history)."""
    cells = [textwrap.dedent(source) for source in (sources or {}).values()]
    inputs = {**INPUTS, checks.SUBMITTED: cells}
    return {t.name: t for t in checks.check(question("Q6"), inputs, ProbeRun("Q6", "ok", outputs))}


def failing(results: dict[str, Any]) -> dict[str, str]:
    return {name: (t.detail or t.feedback) for name, t in results.items() if t.score < t.max_score}


def test_the_solution_gets_full_marks():
    assert failing(results_of(outputs_of({}))) == {}


UNIT_CASES = {
    "mse with F.mse_loss": ({"mse_loss": MSE_LIBRARY}, {q6.MSE_TENSOR_OPS: "uses F.mse_loss"}),
    "mse with nn.MSELoss": ({"mse_loss": MSE_MODULE}, {q6.MSE_TENSOR_OPS: "uses nn.MSELoss"}),
    "mse sums": (
        {"mse_loss": MSE_SUM},
        # its gradient points the MSE's way, pred.numel() times as long: judged by its value
        {q6.MSE_VALUE: "yours is the sum", q6.MSE_GRADIENT: "32 times that of the mean squared"},
    ),
    "mse body gone": (
        {"mse_loss": MSE_NO_BODY},
        {
            q6.MSE_VALUE: "mse_loss returned None",
            q6.MSE_GRADIENT: "mse_loss returned None",
            q6.MSE_TENSOR_OPS: "mse_loss returned None, not a loss",
        },
    ),
    "mse .item()": ({"mse_loss": MSE_ITEM}, {q6.MSE_GRADIENT: "returned a float, not a tensor"}),
    "mse torch.tensor": (
        {"mse_loss": MSE_NEW_TENSOR},
        {q6.MSE_GRADIENT: "has no gradient with respect to pred"},
    ),
    "mse with a square root": (
        {"mse_loss": MSE_ROOT},
        {q6.MSE_VALUE: "the mean squared error is", q6.MSE_GRADIENT: "it points the right way"},
    ),
    "mse of absolute errors": (
        {"mse_loss": MSE_ABSOLUTE},
        {q6.MSE_VALUE: "the mean squared error is", q6.MSE_GRADIENT: "2 * (pred - target)"},
    ),
    "mse of shape (1,)": ({"mse_loss": MSE_KEEPDIM}, {q6.MSE_VALUE: "shape (1,)"}),
    "custom mean error": (
        {"custom_loss": CUSTOM_MEAN_ERROR},
        {q6.CUSTOM_VALID: "can be negative", hidden_q6.CUSTOM_TRAINS: "held-out MSE"},
    ),
    "custom plus one": ({"custom_loss": CUSTOM_PLUS_ONE}, {q6.CUSTOM_VALID: "is 1, not 0"}),
    "custom log-cosh overflows": (
        {"custom_loss": CUSTOM_LOG_COSH},
        {q6.CUSTOM_VALID: "a loss must stay finite for large errors"},
    ),
    "custom float": (
        {"custom_loss": CUSTOM_FLOAT},
        {
            q6.CUSTOM_VALID: "returned a float",
            hidden_q6.CUSTOM_TRAINS: "training with custom_loss failed",
        },
    ),
    "custom per element": (
        {"custom_loss": CUSTOM_PER_ELEMENT},
        {q6.CUSTOM_VALID: "shape (16, 4)", hidden_q6.CUSTOM_TRAINS: "failed: RuntimeError"},
    ),
}


@pytest.mark.parametrize("case", sorted(UNIT_CASES))
@pytest.mark.kernel
def test_each_mistake_fails_its_own_test(case):
    sources, expected = UNIT_CASES[case]
    problems = failing(results_of(outputs_of(sources), sources))
    assert set(problems) == set(expected), problems
    for name, words in expected.items():
        assert words in problems[name]


@pytest.mark.kernel
def test_custom_loss_partial_credit():
    results = {
        case: results_of(outputs_of(UNIT_CASES[case][0]))[q6.CUSTOM_VALID].score
        for case in ("custom mean error", "custom plus one", "custom float", "custom per element")
    }
    # negative and not growing; not 0 at zero error; not a tensor; not a single number at all
    assert results == {
        "custom mean error": 0.25,
        "custom plus one": 0.375,
        "custom float": 0.375,
        "custom per element": 0.0,
    }


@pytest.mark.parametrize(
    "sources",
    [
        {"mse_loss": MSE_TORCH_MEAN, "custom_loss": CUSTOM_HUBER},
        {"mse_loss": MSE_SUM_OVER_NUMEL, "custom_loss": CUSTOM_STABLE_LOG_COSH},
        {"custom_loss": CUSTOM_SMOOTH_L1},
    ],
    ids=["torch-mean+huber", "sum-over-numel+stable-log-cosh", "smooth-l1"],
)
def test_differently_written_answers_pass(sources):
    assert failing(results_of(outputs_of(sources))) == {}


def test_the_library_mse_is_restored_and_caught_at_run_time():
    # Called through a helper, the static check cannot see it; the count of calls does.
    helper = """
        def average_square(pred, target):
            return F.mse_loss(pred, target)


        def mse_loss(pred, target):
            return average_square(pred, target)
        """
    original = F.mse_loss
    problems = failing(results_of(outputs_of({"mse_loss": helper})))
    assert F.mse_loss is original
    assert problems == {
        q6.MSE_TENSOR_OPS: "mse_loss computes PyTorch's own MSE (torch.nn.functional.mse_loss ran "
        "during its calls): write it yourself with tensor operations"
    }


ALIASED_CELLS = [
    "import torch\nimport torch.nn.functional as F",
    "_mse = F.mse_loss  # bound in a cell of its own",
    "def mse_loss(pred, target):\n    return _mse(pred, target)",
]


def test_an_alias_bound_in_another_cell_is_read_by_the_grader_whatever_the_kernel_counted():
    # What the kernel observed is the student's code's to steer: here it reports no library MSE
    # computed at all, and the grader still reads the alias in the submission's cells.
    outputs = outputs_of({})
    steered = {**outputs, "mse_library_calls": 0}
    inputs = {**INPUTS, checks.SUBMITTED: ALIASED_CELLS}
    results = {
        t.name: t for t in checks.check(question("Q6"), inputs, ProbeRun("Q6", "ok", steered))
    }
    assert results[q6.MSE_TENSOR_OPS].score == 0
    assert "mse_loss uses F.mse_loss" in results[q6.MSE_TENSOR_OPS].feedback


def test_the_source_read_follows_helpers_imports_and_aliases_across_cells():
    source = function_source(ALIASED_CELLS, "mse_loss")
    assert "_mse = F.mse_loss" in source and "import torch.nn.functional as F" in source
    imported = ["from torch.nn.functional import mse_loss as average_square"]
    used = imported + ["def mse_loss(p, t):\n    return average_square(p, t)"]
    assert q6.library_uses_in(function_source(used, "mse_loss"))
    looked_up = ["def mse_loss(p, t):\n    return getattr(torch.nn.functional, 'mse_loss')(p, t)"]
    assert q6.library_uses_in(function_source(looked_up, "mse_loss"))
    # a loss written out, with a library MSE elsewhere in the notebook that it does not use
    elsewhere = ["loss_fn = F.mse_loss", "def mse_loss(p, t):\n    return ((p - t) ** 2).mean()"]
    assert q6.library_uses_in(function_source(elsewhere, "mse_loss")) == []
    # the last definition is the one that counts; magics do not stop the reading
    redefined = ["%matplotlib inline\ndef mse_loss(p, t):\n    return F.mse_loss(p, t)"]
    redefined.append("def mse_loss(p, t):\n    return (p - t).pow(2).mean()")
    assert q6.library_uses_in(function_source(redefined, "mse_loss")) == []


def test_a_helper_spelled_with_compatibility_characters_is_still_found():
    # Python reads identifiers NFKC-normalised: a fullwidth "ｍ" is an "m". The source reader looks
    # only at the cells whose text holds a name, and must compare as Python does.
    cells = [
        "import torch.nn.functional as F\nｍy_mse = F.mse_loss",
        "def mse_loss(p, t):\n    return my_mse(p, t)",
    ]
    assert q6.library_uses_in(function_source(cells, "mse_loss"))
    cells[1] = "def ｍse_loss(p, t):\n    return F.mse_loss(p, t)"  # the function itself, too
    assert q6.library_uses_in(function_source(cells, "mse_loss"))


def test_library_calls_are_found_in_the_source():
    source = (
        "def mse_loss(p, t):\n    return torch.nn.functional.mse_loss(p, t) + nn.MSELoss()(p, t)"
    )
    assert q6.library_uses_in(source) == ["torch.nn.functional.mse_loss", "nn.MSELoss"]
    assert q6.library_uses_in("def mse_loss(p, t):\n    return ((p - t) ** 2).mean()") == []
    assert q6.library_uses_in("not python (") == []


# ---- corpus tests: whole notebooks through the grader -------------------------------------------

WRONG = {
    "mse-uses-f-mse-loss.ipynb": ({"mse_loss": MSE_LIBRARY}, {q6.MSE_TENSOR_OPS: "F.mse_loss"}),
    "mse-sum-not-mean.ipynb": (
        {"mse_loss": MSE_SUM},
        {q6.MSE_VALUE: "the sum", q6.MSE_GRADIENT: "it is the sum's gradient"},
    ),
    # A body that is gone passes no test of the function, "written with tensor operations" neither.
    "mse-no-body.ipynb": (
        {"mse_loss": MSE_NO_BODY},
        {
            q6.MSE_VALUE: "returned None",
            q6.MSE_GRADIENT: "returned None",
            q6.MSE_TENSOR_OPS: "mse_loss returned None, not a loss",
        },
    ),
    "mse-item-no-gradient.ipynb": ({"mse_loss": MSE_ITEM}, {q6.MSE_GRADIENT: "no gradient"}),
    "custom-loss-negative.ipynb": (
        {"custom_loss": CUSTOM_MEAN_ERROR},
        # A loss that is minimised by pushing predictions away cannot lower the error either.
        {q6.CUSTOM_VALID: "can be negative", hidden_q6.CUSTOM_TRAINS: "hidden"},
    ),
    "custom-loss-not-zero.ipynb": ({"custom_loss": CUSTOM_PLUS_ONE}, {q6.CUSTOM_VALID: "not 0"}),
    "custom-loss-overflows.ipynb": (
        {"custom_loss": CUSTOM_LOG_COSH},
        {q6.CUSTOM_VALID: "overflows for large errors"},
    ),
    "custom-loss-float.ipynb": (
        {"custom_loss": CUSTOM_FLOAT},
        # A float cannot be back-propagated: training with it fails too.
        {q6.CUSTOM_VALID: "returned a float", hidden_q6.CUSTOM_TRAINS: "hidden"},
    ),
}


def q6_lost(results) -> dict[str, str]:
    return {k[len(Q6) :]: v for k, v in lost(results).items() if k.startswith(Q6)}


@pytest.mark.parametrize("filename", sorted(WRONG))
@pytest.mark.kernel
def test_each_mistake_loses_its_own_points(tmp_path, filename):
    sources, expected = WRONG[filename]
    problems = q6_lost(grade_in_process(make_submission(tmp_path, filename, sources), only="Q6"))
    assert set(problems) == set(expected), problems
    for name, words in expected.items():
        if words != "hidden":
            assert words in problems[name]


RIGHT = {
    "mse-torch-mean-and-huber.ipynb": {"mse_loss": MSE_TORCH_MEAN, "custom_loss": CUSTOM_HUBER},
    "mse-sum-over-numel-and-log-cosh.ipynb": {
        "mse_loss": MSE_SUM_OVER_NUMEL,
        "custom_loss": CUSTOM_STABLE_LOG_COSH,
    },
}


@pytest.mark.parametrize("filename", sorted(RIGHT))
@pytest.mark.kernel
def test_differently_written_answers_get_full_marks(tmp_path, filename):
    results = grade_in_process(make_submission(tmp_path, filename, RIGHT[filename]), only="Q6")
    assert results.question("Q6").score == results.question("Q6").max_score, q6_lost(results)
