"""The reference's sources are cut out of the solution as `ast.get_source_segment` cuts them."""

from __future__ import annotations

import ast

import nbformat
import pytest
from lab3 import LAB

from grader.reference.solution import code_of, imports_used_by, segments, top_level_functions

SOURCES = {
    "newlines": "import os\ndef f(x):\n    return x\n\ndef g():\n    pass\n",
    "windows line ends": "import os\r\ndef f(x):\r\n    return x\r\n\r\nx = 1\r\n",
    "old Mac line ends": "def f(x):\r    return x\rimport sys\r",
    "no final line end": "def f():\n    return 1",
    "one-liners": "def f(): return 1\nimport numpy as np; import math\nx = 1; y = 2\n",
    "non-ASCII": 'def é(x="ñ"):\n    return "ü" + x  # ✓\n\nπ = 3.14; τ = "2π"\n',
    "form feed and tabs": "\fdef f():\n\treturn 1\n\nclass C:\n\tdef m(self):\n\t\treturn 2\n",
    "decorated, nested, continued": (
        "@staticmethod\ndef f(a,\n      b):\n    def g():\n        return (a +\n"
        "                b)\n    return g\nvalue = [1,\n         2]\n"
    ),
}


@pytest.mark.parametrize("source", SOURCES.values(), ids=SOURCES.keys())
def test_each_statement_s_source_is_what_ast_cuts(source: str) -> None:
    nodes = ast.parse(source).body
    assert segments(source, nodes) == [ast.get_source_segment(source, n) or "" for n in nodes]


def test_the_solution_s_functions_and_imports_are_what_ast_cuts() -> None:
    source = code_of(nbformat.read(LAB.solution_path, as_version=4))
    tree = ast.parse(source)
    functions = {
        node.name: ast.get_source_segment(source, node)
        for node in tree.body
        if isinstance(node, ast.FunctionDef)
    }
    assert top_level_functions(source) == functions
    assert len(functions) > 20
    graded = [functions[name] for name in LAB.graded_functions]
    used = {n.id for f in graded for n in ast.walk(ast.parse(f)) if isinstance(n, ast.Name)}
    imports = [
        ast.get_source_segment(source, node)
        for node in tree.body
        if isinstance(node, ast.Import | ast.ImportFrom)
        and {(a.asname or a.name).split(".")[0] for a in node.names} & used
    ]
    assert imports and imports_used_by(source, graded) == "\n".join(imports)
