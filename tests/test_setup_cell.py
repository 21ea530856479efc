"""The notebook's first code cell says in one line which torch build the kernel found (a student
whose pip fell back to PyPI's CUDA build had a 6 GB environment and nothing said so)."""

from __future__ import annotations

import io
import sys
import types
from contextlib import redirect_stdout

import nbformat
import pytest
from lab3 import DEFAULT_STUDENT


def first_code_cell() -> str:
    nb = nbformat.read(DEFAULT_STUDENT, as_version=4)
    return next(c.source for c in nb.cells if c.cell_type == "code")


def fake_torch(cuda: str | None, gpu: bool = False, hip: str | None = None) -> types.ModuleType:
    torch = types.ModuleType("torch")
    torch.__version__ = "2.13.0+cpu" if cuda is None and hip is None else "2.13.0"
    torch.version = types.SimpleNamespace(cuda=cuda, hip=hip)
    torch.cuda = types.SimpleNamespace(is_available=lambda: gpu)
    return torch


def said_with(monkeypatch, torch: types.ModuleType | None) -> str:
    monkeypatch.setitem(sys.modules, "torch", torch)  # None: `import torch` raises ImportError
    out = io.StringIO()
    with redirect_stdout(out):
        exec(compile(first_code_cell(), "first cell", "exec"), {"__name__": "__main__"})
    return out.getvalue()


@pytest.mark.parametrize(
    ("torch", "line"),
    [
        (fake_torch(None), "torch 2.13.0+cpu: the CPU build (all this lab needs)"),
        (
            fake_torch("12.4"),
            "torch 2.13.0: a CUDA 12.4 build (no GPU found; this lab runs on the CPU either way)",
        ),
        (fake_torch("12.4", gpu=True), "torch 2.13.0: a CUDA 12.4 build (a GPU found;"),
        (fake_torch(None, hip="6.2"), "torch 2.13.0: a ROCm 6.2 build"),
    ],
)
def test_the_first_cell_says_which_torch_build_it_found_in_one_line(monkeypatch, torch, line):
    said = said_with(monkeypatch, torch)
    assert said.count("\n") == 1 and said.startswith(line), said


def test_without_torch_the_first_cell_points_to_the_readme(monkeypatch):
    said = said_with(monkeypatch, None)
    assert said.count("\n") == 1
    assert "torch is not installed here" in said and "README" in said


def test_the_real_torch_of_this_environment(monkeypatch):
    import torch

    said = said_with(monkeypatch, torch)
    build = "the CPU build" if torch.version.cuda is None else f"a CUDA {torch.version.cuda} build"
    assert said.startswith(f"torch {torch.__version__}: {build}")
