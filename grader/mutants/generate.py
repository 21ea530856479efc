"""The mutants of a lab's solution: for each graded function of the questions asked, the lab's
declared mistakes (first, under their names) and the general operators' changes, each mutant once
(two that compile to the same code are one), each with the one-line change it makes and what its
question declared of it (an equivalent mutant, one only a hidden test catches, the tests it is
about). A declaration that fits no mutant is a problem of the declaration, named."""

from __future__ import annotations

import ast
import difflib
from dataclasses import dataclass

from grader.model.lab import Declared, Lab, Mistake, Question
from grader.mutants import operators

SEPARATOR = " / "
WHOLE_BODY = "(the whole body)"


@dataclass(frozen=True)
class Change:
    """What a mutant changes in its function: the lines it removes and those it adds (stripped),
    and the first changed line's number in the function's source (from 1)."""

    line: int
    removed: tuple[str, ...]
    added: tuple[str, ...]
    moved_after: str = ""  # a line moved, not changed: the line it now follows

    @property
    def before(self) -> str:
        return SEPARATOR.join(self.removed)

    @property
    def after(self) -> str:
        return SEPARATOR.join(self.added)

    def one_line(self) -> str:
        """The change as one line: `before -> after` (`(nothing)` for a side with no line), or
        `line -> moved after: other line`."""
        if self.moved_after:
            return f"{self.before} -> moved after: {self.moved_after}"
        return f"{self.before or '(nothing)'} -> {self.after or '(nothing)'}"


def change_of(original: str, mutated: str) -> Change:
    old, new = original.splitlines(), mutated.splitlines()
    removed, added, first = [], [], None
    for tag, i1, i2, j1, j2 in difflib.SequenceMatcher(
        None, old, new, autojunk=False
    ).get_opcodes():
        if tag == "equal":
            continue
        first = i1 + 1 if first is None else first
        removed += [line.strip() for line in old[i1:i2] if line.strip()]
        added += [line.strip() for line in new[j1:j2] if line.strip()]
    if len(removed) == 1 and removed == added:  # one line moved: where to
        stripped = [line.strip() for line in new]
        at = max(i for i, line in enumerate(stripped) if line == removed[0])
        before = next((x for x in reversed(stripped[:at]) if x), "(the start)")
        return Change(first or 1, tuple(removed), tuple(added), before)
    return Change(first or 1, tuple(removed), tuple(added))


@dataclass(frozen=True)
class Mutant:
    """One mutant of a solution's function, to be graded."""

    number: int
    question: str
    function: str
    operator: str  # a general operator's name, or the declared mistake's
    original: str  # the function's source in the solution
    source: str  # the mutant's
    change: Change
    mistake: Mistake | None = None
    equivalent: Declared | None = None
    hidden_only: str = ""  # why only a hidden test can catch it, where declared
    # The tests that must fail it: those its mistake names; every test of the function when its
    # body is gone. One that passes it is a defect of the rubric.
    about: tuple[str, ...] = ()


def matches(declared: Declared, function: str, original: str, mutated: str, change: Change) -> bool:
    if declared.function != function:
        return False
    if callable(declared.change):
        return bool(declared.change(original, mutated))
    before, after = declared.change
    return before in change.before and change.before.replace(before, after, 1) == change.after


def _code(source: str) -> str | None:
    """What `source` compiles to, for telling mutants apart (None: it does not parse)."""
    try:
        return ast.dump(ast.parse(source))
    except SyntaxError:
        return None


def _first(declarations: tuple[Declared, ...], *key) -> Declared | None:
    return next((d for d in declarations if matches(d, *key)), None)


@dataclass(frozen=True)
class Mutants:
    mutants: tuple[Mutant, ...]
    problems: tuple[str, ...]  # declarations that fit no mutant, mistakes that change nothing


def function_mutants(
    question: Question, function: str, original: str, start: int
) -> tuple[list[Mutant], list[str]]:
    """The mutants of one function, numbered from `start`, and the problems of its question's
    declarations about it."""
    problems, made, seen = [], [], {_code(original)}
    candidates: list[tuple[str, str, Mistake | None]] = []
    for mistake in question.mistakes:
        if mistake.function != function:
            continue
        try:
            changed = operators.rewritten(original, mistake.rewrite)
        except Exception as error:  # noqa: BLE001 - the declaration's bug, named
            problems.append(f"{question.id}: the mistake {mistake.name!r} failed: {error!r}")
            continue
        if _code(changed) in seen:
            problems.append(
                f"{question.id}: the mistake {mistake.name!r} changes nothing of {function}"
            )
            continue
        candidates.append((mistake.name, changed, mistake))
    candidates += [(m.operator, m.source, None) for m in operators.mutations(original)]
    for operator, source, mistake in candidates:
        code = _code(source)
        if code is None:
            problems.append(f"{question.id}: the mistake {operator!r} does not parse")
            continue
        if code in seen:
            continue
        seen.add(code)
        change = change_of(original, source)
        if operator == operators.BODY:  # its every line: said in two words
            change = Change(change.line, (WHOLE_BODY,), ("pass",))
        key = (function, original, source, change)
        equivalent = _first(question.equivalent, *key)
        hidden = _first(question.hidden_only, *key)
        why_hidden = (mistake.why_hidden if mistake else "") or (hidden.reason if hidden else "")
        about = mistake.about if mistake else ()
        if operator == operators.BODY:
            about = tuple(t.name for t in question.tests if t.function == function)
        made.append(
            Mutant(
                start + len(made),
                question.id,
                function,
                operator,
                original,
                source,
                change,
                mistake,
                equivalent,
                why_hidden,
                about,
            )
        )
    for declared in (*question.equivalent, *question.hidden_only):
        if declared.function == function and not any(
            matches(declared, m.function, m.original, m.source, m.change) for m in made
        ):
            problems.append(
                f"{question.id}: a declaration about {function} fits no mutant ({declared.reason})"
            )
    return made, problems


def generate(lab: Lab, functions: dict[str, str], question: str | None = None) -> Mutants:
    """The mutants of the graded functions (their solution's `functions`, by name) of every
    question, or of `question` only."""
    mutants: list[Mutant] = []
    problems: list[str] = []
    for q in lab.questions:
        if question not in (None, q.id):
            continue
        for function in q.functions:
            made, found = function_mutants(q, function, functions[function], len(mutants) + 1)
            mutants += made
            problems += found
    return Mutants(tuple(mutants), tuple(problems))
