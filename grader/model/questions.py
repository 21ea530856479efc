"""What a lab declares of one question: its tests (name, points, visibility, the graded function
each exercises), how its inputs are made and its probe's observations judged (`Judges`, each
giving `Verdict`s), the helpers it lends, and for the lab's author its mistakes and declared
mutants. `grader.model.lab` gathers the questions into a lab; `grader.model.declarations` checks
they fit together. Nothing here imports the rest of the grader.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import ModuleType
from typing import Any

from grader.model.results import TestStatus


@dataclass(frozen=True)
class Verdict:
    """How one test went: `fraction` of its points (0..1) and feedback in the student's terms."""

    name: str
    fraction: float
    feedback: str = ""
    status: TestStatus | None = None  # derived from fraction unless given
    public: str = ""  # what a student may read when the test is hidden ("": by its status)

    @classmethod
    def passed(cls, name: str, feedback: str = "") -> Verdict:
        return cls(name, 1.0, feedback)

    @classmethod
    def failed(cls, name: str, feedback: str) -> Verdict:
        return cls(name, 0.0, feedback)


# A graded function's name -> how to judge what its probe observed (a list of verdicts).
Judges = Mapping[str, Callable[[dict[str, Any]], list[Verdict]]]


@dataclass(frozen=True)
class Test:
    """One test of a question: what the student reads, what it is worth, whether it is hidden (its
    inputs never shown, pass/fail only), and the graded function it exercises."""

    name: str
    function: str
    points: float
    hidden: bool = False


@dataclass(frozen=True)
class Lend:
    """While `caller` is probed, it calls the reference's `callee`, not the student's: one mistake
    is not counted twice. The self-check has no reference and lends nothing."""

    caller: str
    callee: str


# A change of a graded function's source: the text it replaces and its replacement (literal, the
# first occurrence), or a function from the function's source to the changed source.
Rewrite = tuple[str, str] | Callable[[str], str]
# Which mutants a declaration is about: (the changed lines before, after), each stripped and
# joined with " / " (as the mutants tool shows a change), where `before` with one occurrence of
# its first text replaced by the second gives `after`; or a predicate of the function's source
# and the mutant's.
Change = tuple[str, str] | Callable[[str, str], bool]


@dataclass(frozen=True)
class Mistake:
    """A mistake students make in this lab, declared beside its question (the engine's general
    operators know nothing of the lab): `python -m grader mutants` makes it from the solution's
    `function` with `rewrite`, grades it and expects it to lose points. `about` names the tests
    that must fail it: one that passes it is a defect of the rubric. Where only a hidden test can
    catch it, `why_hidden` says why (a mistake the self-check cannot show the student)."""

    name: str
    function: str
    rewrite: Rewrite
    about: tuple[str, ...] = ()
    why_hidden: str = ""


@dataclass(frozen=True)
class Declared:
    """A mutant of `function` its question's author has judged, and `reason` why: an equivalent
    one (it loses no points, rightly), or one only a hidden test can catch."""

    function: str
    change: Change
    reason: str


@dataclass(frozen=True)
class Question:
    """One automatically graded question, declared once.

    `make_inputs(rng, reference)` chooses what the kernel is asked; `judges(inputs)` says, for each
    graded function, how to judge what the probe observed. `probe` is the kernel-side module (in
    the lab's `probes` folder) that calls the student's functions. The hidden tests' inputs and
    judges live in the module named by `hidden_checks`, which the student kit leaves out: it has
    the same two functions (its `make_inputs` also gets the public inputs). `illustrate(inputs,
    run)` may draw a picture for the feedback page.

    For the lab's author (`python -m grader mutants`): `mistakes` are the mistakes students make
    here, each a rewrite of the solution's function; `equivalent` the mutants that rightly lose no
    points, and `hidden_only` those that only a hidden test catches, each with its reason.
    """

    id: str
    tests: tuple[Test, ...]
    make_inputs: Callable[..., dict[str, Any]]
    judges: Callable[[dict[str, Any]], Judges]
    probe: str
    lends: tuple[Lend, ...] = ()
    hidden_checks: str | None = None
    illustrate: Callable[..., Any] | None = None
    mistakes: tuple[Mistake, ...] = ()
    equivalent: tuple[Declared, ...] = ()
    hidden_only: tuple[Declared, ...] = ()

    @property
    def functions(self) -> tuple[str, ...]:
        """The graded functions, in the order the tests name them."""
        return tuple(dict.fromkeys(test.function for test in self.tests))

    @property
    def max_score(self) -> float:
        return sum(test.points for test in self.tests)

    def hidden_module(self) -> ModuleType | None:
        """The hidden tests' module (imported only when asked: the student kit lacks it)."""
        return importlib.import_module(self.hidden_checks) if self.hidden_checks else None

    def test_named(self, name: str) -> Test | None:
        return next((test for test in self.tests if test.name == name), None)
