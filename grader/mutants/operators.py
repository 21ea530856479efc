"""The general mutation operators: single-point changes of a function's body that any lab's rubric
should notice (a lab's own mistakes are declared beside its questions, never here).

Each operator rewrites the function's concrete syntax tree with libcst, which keeps the source's
layout, comments and spacing: a mutant reads as the student's code would, and its diff against
the solution is the one line (or the few) that changed. Only the body is mutated, never the
signature.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass

import libcst as cst

# A comparison operator -> the ones it is flipped to (each one mutant).
COMPARISONS: dict[type, tuple[type, ...]] = {
    cst.LessThan: (cst.LessThanEqual, cst.GreaterThan),
    cst.LessThanEqual: (cst.LessThan, cst.GreaterThanEqual),
    cst.GreaterThan: (cst.GreaterThanEqual, cst.LessThan),
    cst.GreaterThanEqual: (cst.GreaterThan, cst.LessThanEqual),
    cst.Equal: (cst.NotEqual,),
    cst.NotEqual: (cst.Equal,),
    cst.Is: (cst.IsNot,),
    cst.IsNot: (cst.Is,),
    cst.In: (cst.NotIn,),
    cst.NotIn: (cst.In,),
}
BOOLEANS: dict[type, type] = {cst.And: cst.Or, cst.Or: cst.And}
ARITHMETIC: dict[type, type] = {
    cst.Add: cst.Subtract,
    cst.Subtract: cst.Add,
    cst.Multiply: cst.Divide,
    cst.Divide: cst.Multiply,
    cst.FloorDivide: cst.Divide,
    cst.Modulo: cst.FloorDivide,
    cst.Power: cst.Multiply,
    cst.MatrixMultiply: cst.Multiply,
}
AUGMENTED: dict[type, type] = {
    cst.AddAssign: cst.SubtractAssign,
    cst.SubtractAssign: cst.AddAssign,
    cst.MultiplyAssign: cst.DivideAssign,
    cst.DivideAssign: cst.MultiplyAssign,
}

COMPARISON = "comparison flipped"
BOOLEAN = "boolean flipped"
ARITHMETIC_SWAPPED = "arithmetic swapped"
CONSTANT = "constant moved by one"
STATEMENT = "statement removed"
BRANCHES = "branches swapped"
ARGUMENT = "argument dropped"
LOOP_ONCE = "loop run once"
BODY = "body removed"
OPERATORS = (COMPARISON, BOOLEAN, ARITHMETIC_SWAPPED, CONSTANT, STATEMENT, BRANCHES, ARGUMENT)
OPERATORS += (LOOP_ONCE, BODY)


@dataclass(frozen=True)
class Mutation:
    """One general operator applied at one place: the mutated function's whole source."""

    operator: str
    source: str


def _like(kind: type, old: cst.CSTNode) -> cst.CSTNode:
    """An operator node of `kind` with `old`'s spacing, as far as their fields allow."""
    fields = ("whitespace_before", "whitespace_between", "whitespace_after")
    given = {f: getattr(old, f) for f in fields if hasattr(old, f)}
    try:
        return kind(**{f: v for f, v in given.items() if f in kind.__dataclass_fields__})
    except TypeError:
        return kind()


def _number(value: float | int, like: cst.BaseNumber) -> cst.BaseExpression:
    text = repr(value) if isinstance(value, float) else str(value)
    node: cst.BaseExpression
    if value < 0:
        inner = cst.Float(text[1:]) if isinstance(value, float) else cst.Integer(text[1:])
        node = cst.UnaryOperation(operator=cst.Minus(), expression=inner)
    else:
        node = cst.Float(text) if isinstance(value, float) else cst.Integer(text)
    return node.with_changes(lpar=like.lpar, rpar=like.rpar)


def _moved_numbers(node: cst.BaseNumber) -> list[cst.BaseExpression]:
    try:
        value = node.evaluated_value
    except Exception:  # noqa: BLE001 - an odd literal: left alone
        return []
    if isinstance(value, bool) or not isinstance(value, int | float):
        return []
    return [_number(value + 1, node), _number(value - 1, node)]


PASS_LINE = cst.SimpleStatementLine(body=[cst.Pass()])


def _is_docstring(statement: cst.BaseStatement) -> bool:
    if not isinstance(statement, cst.SimpleStatementLine) or len(statement.body) != 1:
        return False
    only = statement.body[0]
    return isinstance(only, cst.Expr) and isinstance(
        only.value, cst.SimpleString | cst.ConcatenatedString
    )


def _is_pass(statement: cst.BaseStatement) -> bool:
    return isinstance(statement, cst.SimpleStatementLine) and all(
        isinstance(s, cst.Pass) for s in statement.body
    )


def _without(block: cst.IndentedBlock, index: int) -> cst.IndentedBlock:
    """`block` without its statement at `index` (`pass` if nothing is left); the comments above
    the statement stay, above the next one."""
    body = list(block.body)
    removed = body.pop(index)
    comments = removed.leading_lines
    if index < len(body):
        following = body[index]
        body[index] = following.with_changes(leading_lines=[*comments, *following.leading_lines])
    elif not [s for s in body if not _is_docstring(s)]:
        body.append(PASS_LINE.with_changes(leading_lines=comments))
    return block.with_changes(body=body)


def _with_break(block: cst.BaseSuite) -> cst.BaseSuite:
    if isinstance(block, cst.IndentedBlock):
        return block.with_changes(body=[*block.body, cst.SimpleStatementLine([cst.Break()])])
    return block


def _dropped(call: cst.Call, index: int) -> cst.Call:
    args = list(call.args)
    last_had_comma = not isinstance(args[-1].comma, cst.MaybeSentinel)
    args.pop(index)
    if args and not last_had_comma:
        args[-1] = args[-1].with_changes(comma=cst.MaybeSentinel.DEFAULT)
    return call.with_changes(args=args)


def _not(test: cst.BaseExpression) -> cst.BaseExpression:
    wrapped = (
        test
        if isinstance(test, cst.Name | cst.Call | cst.Attribute)
        else (test.with_changes(lpar=[cst.LeftParen()], rpar=[cst.RightParen()]))
    )
    return cst.UnaryOperation(operator=cst.Not(), expression=wrapped)


class _Sites(cst.CSTVisitor):
    """Every place of a function's body an operator applies to, with what it becomes there."""

    def __init__(self) -> None:
        self.found: list[tuple[str, cst.CSTNode, cst.CSTNode]] = []

    def add(self, operator: str, old: cst.CSTNode, new: cst.CSTNode) -> None:
        self.found.append((operator, old, new))

    def visit_ComparisonTarget(self, node: cst.ComparisonTarget) -> None:
        for kind in COMPARISONS.get(type(node.operator), ()):
            self.add(COMPARISON, node, node.with_changes(operator=_like(kind, node.operator)))

    def visit_BooleanOperation(self, node: cst.BooleanOperation) -> None:
        kind = BOOLEANS[type(node.operator)]
        self.add(BOOLEAN, node, node.with_changes(operator=_like(kind, node.operator)))

    def visit_UnaryOperation(self, node: cst.UnaryOperation) -> None:
        if isinstance(node.operator, cst.Not):
            self.add(BOOLEAN, node, node.expression)
        elif isinstance(node.operator, cst.Minus):
            self.add(ARITHMETIC_SWAPPED, node, node.expression)

    def visit_BinaryOperation(self, node: cst.BinaryOperation) -> None:
        kind = ARITHMETIC.get(type(node.operator))
        if kind is not None:
            self.add(
                ARITHMETIC_SWAPPED, node, node.with_changes(operator=_like(kind, node.operator))
            )

    def visit_AugAssign(self, node: cst.AugAssign) -> None:
        kind = AUGMENTED.get(type(node.operator))
        if kind is not None:
            self.add(
                ARITHMETIC_SWAPPED, node, node.with_changes(operator=_like(kind, node.operator))
            )

    def visit_Integer(self, node: cst.Integer) -> None:
        for moved in _moved_numbers(node):
            self.add(CONSTANT, node, moved)

    def visit_Float(self, node: cst.Float) -> None:
        for moved in _moved_numbers(node):
            self.add(CONSTANT, node, moved)

    def visit_Name(self, node: cst.Name) -> None:
        if node.value in ("True", "False"):
            flipped = "False" if node.value == "True" else "True"
            self.add(CONSTANT, node, node.with_changes(value=flipped))

    def visit_IndentedBlock(self, node: cst.IndentedBlock) -> None:
        for index, statement in enumerate(node.body):
            if not _is_docstring(statement) and not _is_pass(statement):
                self.add(STATEMENT, node, _without(node, index))

    def visit_If(self, node: cst.If) -> None:
        if isinstance(node.orelse, cst.Else):
            swapped = node.with_changes(
                body=node.orelse.body, orelse=node.orelse.with_changes(body=node.body)
            )
        elif node.orelse is None:
            swapped = node.with_changes(test=_not(node.test))
        else:  # an elif: its chain is left alone
            return
        self.add(BRANCHES, node, swapped)

    def visit_IfExp(self, node: cst.IfExp) -> None:
        swapped = node.with_changes(
            body=node.orelse.with_changes(lpar=node.body.lpar, rpar=node.body.rpar),
            orelse=node.body.with_changes(lpar=node.orelse.lpar, rpar=node.orelse.rpar),
        )
        self.add(BRANCHES, node, swapped)

    def visit_Call(self, node: cst.Call) -> None:
        for index in range(len(node.args)):
            self.add(ARGUMENT, node, _dropped(node, index))

    def visit_For(self, node: cst.For) -> None:
        self.add(LOOP_ONCE, node, node.with_changes(body=_with_break(node.body)))

    def visit_While(self, node: cst.While) -> None:
        self.add(LOOP_ONCE, node, node.with_changes(body=_with_break(node.body)))


def function_node(module: cst.Module) -> cst.FunctionDef:
    """The one top-level function of `module` (a function's source)."""
    for statement in module.body:
        if isinstance(statement, cst.FunctionDef):
            return statement
    raise ValueError("the source defines no function")


def mutations(source: str, operators: tuple[str, ...] = OPERATORS) -> Iterator[Mutation]:
    """Every single-point change of the function whose source is `source`, by the operators
    named, in the order of the source; mutants that are the source itself are left out."""
    module = cst.parse_module(source)
    function = function_node(module)
    if BODY in operators:
        emptied = function.with_changes(body=function.body.with_changes(body=[PASS_LINE]))
        yield Mutation(BODY, module.deep_replace(function, emptied).code)
    sites = _Sites()
    function.body.visit(sites)
    for operator, old, new in sites.found:
        if operator not in operators:
            continue
        code = module.deep_replace(old, new).code
        if code != source:
            yield Mutation(operator, code)


def rewritten(source: str, rewrite: tuple[str, str] | Callable[[str], str]) -> str:
    """`source` changed by a lab's declared rewrite: a (text, replacement) pair, the first
    occurrence replaced, or a function of the source."""
    if callable(rewrite):
        return rewrite(source)
    old, new = rewrite
    return source.replace(old, new, 1)
