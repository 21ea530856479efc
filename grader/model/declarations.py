"""Whether a lab's questions fit together, checked when its questions are first loaded: a lab that
does not fit fails to load, with every problem named, instead of scoring "this test did not run".

Two of the checks read the judging modules' source (a question's module and its hidden module):
the test names a judge gives its verdicts, and the declared tests no judge names. A name is found
where it is written as a string, or as a name bound to one (a module's constant, imported or its
own, or a local variable set from one); a name computed at run time is not seen here, and is
caught when it is judged (`checks.common.JudgingError`).
"""

from __future__ import annotations

import ast
import importlib
import inspect
from pathlib import Path
from types import ModuleType

from grader.model.questions import Question


class LabError(ValueError):
    """A lab's declarations do not fit together; the message names each problem."""


# A verdict is made by Verdict(name, ...), Verdict.passed(name) or Verdict.failed(name, ...), or by a
# function whose first parameter is `name` (checks.common.failed_call, a lab's own helpers).
VERDICT_MAKERS = frozenset({"Verdict", "passed", "failed"})
NAME_PARAMETER = "name"
_FUNCTION_NODES = (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)


def check_questions(lab: str, probes: Path, questions: tuple[Question, ...]) -> None:
    """LabError, naming every problem, unless the lab's questions fit together: unique ids and
    test names, tests with a function and points, hidden tests exactly where a hidden module is
    named, each probe in the lab's probes folder, and verdicts only for declared tests, every test
    named by some judge (judging_problems: read from the judges' source). Whether the judges
    cover the tests' functions is `check_judges`: it makes inputs, which may need the lab's heavy
    libraries."""
    problems = []
    ids = [q.id for q in questions]
    problems += [f"two questions are {i}" for i in sorted({i for i in ids if ids.count(i) > 1})]
    if not questions:
        problems.append("it declares no question")
    for q in questions:
        problems += [f"{q.id}: {problem}" for problem in question_problems(probes, q)]
    if problems:
        raise LabError(f"the lab {lab} does not load: " + "; ".join(problems))


def question_problems(probes: Path, q: Question) -> list[str]:
    problems = []
    names = [t.name for t in q.tests]
    problems += [f"two tests are named {n!r}" for n in sorted(set(names)) if names.count(n) > 1]
    for t in q.tests:
        if not t.function.isidentifier():
            problems.append(f"test {t.name!r} names no function ({t.function!r})")
        if t.points <= 0:
            problems.append(f"test {t.name!r} is worth {t.points:g} points")
    hidden = [t.name for t in q.tests if t.hidden]
    if hidden and not q.hidden_checks:
        problems.append(f"hidden tests ({', '.join(hidden)}) but no hidden module")
    if q.hidden_checks and not hidden:
        problems.append(f"a hidden module ({q.hidden_checks}) but no hidden test")
    if not (probes / f"{q.probe}.py").is_file():
        problems.append(f"no probe {q.probe}.py in {probes}")
    return problems + judging_problems(q) + mutant_problems(q)


def check_judges(lab: str, questions: tuple[Question, ...]) -> None:
    """LabError, naming every problem, unless each question's judges are for exactly the functions
    its tests exercise: the public judges, asked on inputs made without a reference. Apart from
    `check_questions` because making inputs may import the lab's heavy libraries (Lab 3's Q5 makes
    torch's initial weights): the commands that only read the declarations (the gradebook,
    similarity, a batch's own process) never pay for them; whatever makes inputs checks first."""
    problems = [f"{q.id}: {problem}" for q in questions for problem in judges_problems(q)]
    if problems:
        raise LabError(f"the lab {lab} does not load: " + "; ".join(problems))


def judges_problems(q: Question) -> list[str]:
    import numpy as np  # here: the `grade` command imports this module before its kernel starts

    try:
        judged = set(q.judges(q.make_inputs(np.random.default_rng(0), None)))
    except Exception as error:  # noqa: BLE001 - named in the problem, whatever it is
        return [f"its judges could not be made: {type(error).__name__}: {error}"]
    public = {t.function for t in q.tests if not t.hidden}
    problems = [
        f"no judge for {function}, which tests {_tests_of(q, function)}"
        for function in sorted(public - judged)
    ]
    for function in sorted(judged - set(q.functions)):
        problems.append(f"a judge for {function}, which no test declares")
    return problems


def _is_pair(value: object) -> bool:
    return isinstance(value, tuple) and len(value) == 2 and all(isinstance(v, str) for v in value)


def mutant_problems(q: Question) -> list[str]:
    """The mutants tool's declarations (docs/lab-authors.md) that cannot fit: a mistake or a
    declared mutant of a function no test exercises, a rewrite or change that is neither a
    (text, replacement) pair nor a function, a mistake about a test that is not its function's,
    a declared mutant without its reason."""
    problems = []
    tests_of = {f: {t.name for t in q.tests if t.function == f} for f in q.functions}
    for m in q.mistakes:
        if m.function not in tests_of:
            problems.append(f"the mistake {m.name!r} is of {m.function}, which no test exercises")
            continue
        if not (_is_pair(m.rewrite) or callable(m.rewrite)):
            problems.append(f"the mistake {m.name!r}: its rewrite is no (text, replacement) pair")
        for name in sorted(set(m.about) - tests_of[m.function]):
            problems.append(f"the mistake {m.name!r} is about {name!r}, no test of {m.function}")
    for kind, declared in (("an equivalent", q.equivalent), ("a hidden-only", q.hidden_only)):
        for d in declared:
            if d.function not in tests_of:
                problems.append(f"{kind} mutant of {d.function}, which no test exercises")
            elif not (_is_pair(d.change) or callable(d.change)):
                problems.append(f"{kind} mutant of {d.function}: its change is no (before, after)")
            elif not d.reason.strip():
                problems.append(f"{kind} mutant of {d.function} without its reason")
    return problems


def judging_problems(q: Question) -> list[str]:
    """Verdicts the judging modules' source gives for tests the question does not declare, and
    declared tests no judging module names. The hidden module is read only where it is (the
    student kit has none): without it, its tests are not looked for."""
    modules = [inspect.getmodule(q.judges)]
    hidden = _hidden_module(q)
    if hidden is not None:
        modules.append(hidden)
    given: set[str] = set()
    named: set[str] = set()
    for module in modules:
        if module is None:
            return []
        try:
            tree = ast.parse(inspect.getsource(module))
        except (OSError, TypeError, SyntaxError):
            return []  # no source to read (a frozen module): judged at run time only
        functions = _functions(tree)
        given |= verdict_names(functions, module)
        named |= strings_of(functions, module)
    declared = {t.name for t in q.tests}
    problems = [
        f"a verdict for {name!r}, which no test declares" for name in sorted(given - declared)
    ]
    for t in q.tests:
        if t.name not in named and (hidden is not None or not t.hidden):
            problems.append(f"no judge gives a verdict for test {t.name!r}")
    return problems


def _hidden_module(q: Question) -> ModuleType | None:
    if not q.hidden_checks:
        return None
    try:
        return importlib.import_module(q.hidden_checks)
    except ImportError:
        return None


def _value(node: ast.AST, module: ModuleType, local: dict[str, set[str]]) -> set[str]:
    """The strings an expression stands for: a literal, or a name bound to one."""
    if isinstance(node, ast.Constant) and isinstance(node.value, str):
        return {node.value}
    if isinstance(node, ast.Name):
        if node.id in local:
            return local[node.id]
        value = getattr(module, node.id, None)
        return {value} if isinstance(value, str) else set()
    if isinstance(node, (ast.Tuple, ast.List, ast.Set)):
        return set().union(*(_value(e, module, local) for e in node.elts))
    return set()


def _bindings(target: ast.AST, value: ast.AST, each: bool) -> list[tuple[str, ast.AST]]:
    """(name, expression) for each name `target` binds from `value`: from each of its items when
    `each` (a for loop's) and they are written out, a tuple target taking tuples' items position
    by position; else from `value` as a whole."""
    items = value.elts if each and isinstance(value, (ast.Tuple, ast.List, ast.Set)) else None
    if items is None:
        return [(target.id, value)] if isinstance(target, ast.Name) else []
    pairs: list[tuple[str, ast.AST]] = []
    for item in items:
        if isinstance(target, ast.Name):
            pairs.append((target.id, item))
        elif isinstance(target, ast.Tuple) and isinstance(item, ast.Tuple):
            for part, part_value in zip(target.elts, item.elts, strict=False):
                pairs += _bindings(part, part_value, each=False)
    return pairs


def _functions(tree: ast.Module) -> list[list[ast.AST]]:
    """Each function of the source (a nested one, a lambda too) as the nodes `ast.walk` finds in
    it, in its order: walked once, for both readings below (walking them again for each took
    most of a tenth of a second, in every process that loads the lab)."""
    return [list(ast.walk(node)) for node in ast.walk(tree) if isinstance(node, _FUNCTION_NODES)]


def _locals(function: list[ast.AST], module: ModuleType) -> dict[str, set[str]]:
    """A function's local names set from strings: `name = SENSIBLE`, `for name in (A, B)`,
    `for name, problem in ((A, a), (B, b))`."""
    local: dict[str, set[str]] = {}
    for node in function:
        pairs: list[tuple[str, ast.AST]] = []
        if isinstance(node, ast.Assign):
            for target in node.targets:
                pairs += _bindings(target, node.value, each=False)
        elif isinstance(node, (ast.For, ast.comprehension)):
            pairs += _bindings(node.target, node.iter, each=True)
        for name, value in pairs:
            if found := _value(value, module, local):
                local.setdefault(name, set()).update(found)
    return local


def _makes_verdict(callee: ast.AST, module: ModuleType) -> bool:
    if isinstance(callee, ast.Attribute):
        return callee.attr in VERDICT_MAKERS
    if not isinstance(callee, ast.Name):
        return False
    if callee.id in VERDICT_MAKERS:
        return True
    function = getattr(module, callee.id, None)
    try:
        parameters = list(inspect.signature(function).parameters) if callable(function) else []
    except (TypeError, ValueError):
        return False
    return parameters[:1] == [NAME_PARAMETER]


def verdict_names(functions: list[list[ast.AST]], module: ModuleType) -> set[str]:
    """The test names written as the first argument of a call that makes a verdict."""
    found: set[str] = set()
    for function in functions:
        local = _locals(function, module)
        for node in function:
            if not (isinstance(node, ast.Call) and node.args):
                continue
            if _makes_verdict(node.func, module):
                found |= _value(node.args[0], module, local)
    return found


def strings_of(functions: list[list[ast.AST]], module: ModuleType) -> set[str]:
    """Every string the source's functions name: their literals, and the names bound to a string
    they use (not the module's own declarations: its constants, its QUESTION's tests)."""
    found: set[str] = set()
    for function in functions:
        for node in function:
            if isinstance(node, (ast.Constant, ast.Name)):
                found |= _value(node, module, {})
    return found


def _tests_of(question: Question, function: str) -> str:
    return ", ".join(repr(t.name) for t in question.tests if t.function == function)
