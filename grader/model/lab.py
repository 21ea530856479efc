"""What a lab declares: its questions (each one object: tests, points, visibility, judges, how its
inputs are made), its written questions, and its files. The engine takes a `Lab` and derives the
rest from it: the rubric, the graded functions, the helpers it lends, the report's questions.

A lab is a Python package whose `LAB` attribute is a `Lab` (`grader.labs.lab3` is Lab 3). The
command line loads the one `--lab` names (Lab 3 without it) and passes it down as a value; a
process the grader starts is handed it by name (`GRADER_LAB`, read by `lab_of_environment`
only). Nothing here imports the rest of the grader. A question's declaration is
`grader.model.questions`; whether a lab's questions fit together, `grader.model.declarations`.
"""

from __future__ import annotations

import functools
import importlib
import importlib.util
import pkgutil
import re
import sys
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from types import ModuleType

from grader.model.declarations import LabError, check_judges, check_questions
from grader.model.questions import Change, Declared, Judges, Lend, Mistake, Question, Rewrite, Test

# What a lab declares of each question (grader/model/questions.py) and LabError, imported by labs
# from here too.
__all__ = [
    "DEFAULT_LAB",
    "LAB_VARIABLE",
    "Change",
    "Declared",
    "Judges",
    "Lab",
    "LabError",
    "LabNotFound",
    "Lend",
    "Mistake",
    "Question",
    "Rewrite",
    "Test",
    "WrittenItem",
    "discovered_questions",
    "lab_of_environment",
    "load_lab",
]

DEFAULT_LAB = "grader.labs.lab3"
LAB_VARIABLE = "GRADER_LAB"  # a lab's module name, or the path of its package's folder


@dataclass(frozen=True)
class WrittenItem:
    """A written question, scored by hand by a TA (manual-scores.csv), never part of the automatic
    score. `id` is its answer cell's id in the solution notebook (cell metadata `lab.answer`)."""

    id: str
    points: float  # the most a TA may give it by hand; 0: read, commented, not scored


@dataclass(frozen=True)
class Lab:
    """Everything that is one lab's; the engine holds nothing of it.

    `root` is the lab package's folder; `solution`, `student`, `probes`, `kit_readme` and `docs`
    are relative to it unless absolute. `name` names the lab's files (scratch folders, the answer pages'
    salt); `title` heads the pages students and TAs read; `notebook_name` is what students submit.
    The questions are the `QUESTION`s of the modules of the lab's `questions` package (in the
    order of their ids), unless `load_questions` returns them. They are imported when first asked
    for, because the engine starts the kernel before it needs them, and checked then
    (`check_questions`): a lab whose declarations do not fit together does not load, and the error
    names what is wrong. Whether their judges cover their tests is checked when inputs are first
    made (`judged_questions`): a lab's checks may import its heavy libraries (torch) only there,
    so that the verbs that only read the declarations never pay for them.

    Adding a question takes three files: its module in `questions/` (its tests, inputs, judges),
    its probe in `probes/` (with the records it exchanges, if it has its own), and its cell in
    the solution notebook; every verb, the self-check, the student kit and the generated lists of
    the docs take it from there.
    """

    name: str
    title: str
    root: Path
    notebook_name: str
    solution: Path
    student: Path
    load_questions: Callable[[], tuple[Question, ...]] | None = None
    written: tuple[WrittenItem, ...] = ()
    probes: Path = Path("probes")
    kit_readme: Path = Path("student-kit-README.md")  # a template: authoring/lists.py
    docs: tuple[Path, ...] = ()  # docs with generated lists of the questions (authoring/lists.py)
    package: str = field(default="")  # the lab's importable package (set by load_lab)
    # Modules a batch's kernels find imported already (execution/zygote.py): the lab's heavy
    # libraries, imported once by the batch instead of once per kernel.
    preload: tuple[str, ...] = ()
    # The libraries the lab's notebook imports (distribution names): every report and
    # check("env") give their versions, and a Gradescope zip pins them.
    packages: tuple[str, ...] = ()
    # Modules every grading's kernel imports in the background as it starts, while the first
    # cells run (Lab 3: torch._dynamo, which its first optimiser would otherwise wait for).
    kernel_imports: tuple[str, ...] = ()
    # Modules whose import fills a per-user cache that each kernel's fresh home would otherwise
    # make again (Lab 3: matplotlib's font list): imported once by the grader into a template
    # home that every kernel's home starts as a copy of (execution/home.py).
    home_caches: tuple[str, ...] = ()
    source: str = ""  # what load_lab was given: its module, or its folder

    def path(self, relative: Path) -> Path:
        return relative if relative.is_absolute() else self.root / relative

    @property
    def spec(self) -> str:
        """How another process names this lab (`--lab`): what it was loaded from, else its
        package."""
        return self.source or self.package

    @property
    def solution_path(self) -> Path:
        return self.path(self.solution)

    @property
    def student_path(self) -> Path:
        return self.path(self.student)

    @property
    def probes_path(self) -> Path:
        return self.path(self.probes)

    @functools.cached_property
    def questions(self) -> tuple[Question, ...]:
        found = self.load_questions() if self.load_questions else discovered_questions(self)
        questions = tuple(found)
        check_questions(self.name, self.probes_path, questions)
        return questions

    @functools.cached_property
    def judged_questions(self) -> tuple[Question, ...]:
        """The questions, their judges checked too (`check_judges`): what makes inputs asks for
        these (a grading, the self-check, the mutants). The check makes each question's inputs,
        which may import the lab's heavy libraries: `questions` alone does not."""
        check_judges(self.name, self.questions)
        return self.questions

    @property
    def question_ids(self) -> tuple[str, ...]:
        return tuple(q.id for q in self.questions)

    def question(self, question_id: str) -> Question:
        for question in self.questions:
            if question.id == question_id:
                return question
        raise KeyError(f"{self.title} has no question {question_id!r}")

    @property
    def tests(self) -> tuple[tuple[Question, Test], ...]:
        return tuple((q, t) for q in self.questions for t in q.tests)

    @property
    def graded_functions(self) -> tuple[str, ...]:
        return tuple(dict.fromkeys(f for q in self.questions for f in q.functions))

    @property
    def max_score(self) -> float:
        return sum(q.max_score for q in self.questions)

    def written_points(self, answer_id: str) -> float:
        """The points a TA may give the written answer `answer_id` (0 for one not declared)."""
        return next((w.points for w in self.written if w.id == answer_id), 0.0)

    def question_of(self, function: str) -> Question | None:
        """The question whose tests exercise `function`."""
        return next((q for q in self.questions if function in q.functions), None)


class LabNotFound(RuntimeError):
    """The lab asked for cannot be imported, or holds no `LAB`."""


def _natural(text: str) -> tuple:
    """Q2 before Q10."""
    return tuple(int(p) if p.isdigit() else p for p in re.split(r"(\d+)", text))


def discovered_questions(lab: Lab) -> tuple[Question, ...]:
    """The `QUESTION` of every module of the lab's `questions` package, by id."""
    package = importlib.import_module(f"{lab.package}.questions")
    found = []
    for info in pkgutil.iter_modules(package.__path__):
        module = importlib.import_module(f"{package.__name__}.{info.name}")
        question = getattr(module, "QUESTION", None)
        if isinstance(question, Question):
            found.append(question)
    return tuple(sorted(found, key=lambda q: _natural(q.id)))


def _import_lab_module(spec: str) -> ModuleType:
    folder = Path(spec)
    if folder.is_dir() and (folder / "__init__.py").is_file():  # a lab outside the grader
        folder = folder.resolve()
        if str(folder.parent) not in sys.path:
            sys.path.insert(0, str(folder.parent))
        spec = folder.name
    try:
        return importlib.import_module(spec)
    except ImportError as error:
        raise LabNotFound(f"cannot import the lab {spec!r}: {error}") from None


def load_lab(spec: str | None = None) -> Lab:
    """The lab `spec` names (a module, or a package's folder); Lab 3 without one. The command line
    resolves it once (`--lab`) and hands it down as a value."""
    spec = spec or DEFAULT_LAB
    folder = Path(spec)
    return _load(str(folder.resolve()) if folder.is_dir() else spec)


def lab_of_environment(environ: Mapping[str, str]) -> Lab:
    """The lab handed to this process by the one that started it (`GRADER_LAB`, which `Lab.spec`
    wrote): a batch's worker processes, the self-check in a student's notebook. The one place the
    variable is read."""
    return load_lab(environ.get(LAB_VARIABLE) or None)


@functools.cache
def _load(spec: str) -> Lab:
    module = _import_lab_module(spec)
    lab = getattr(module, "LAB", None)
    if not isinstance(lab, Lab):
        raise LabNotFound(f"the lab module {module.__name__} defines no LAB = Lab(...)")
    return replace(lab, package=lab.package or module.__name__, source=spec)
