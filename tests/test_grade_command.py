"""`python -m grader grade`'s options reach the grading as the contract words them."""

from __future__ import annotations

import pytest

from grader.cli import grade
from grader.pipeline import not_graded


@pytest.fixture
def graded_with(monkeypatch, tmp_path):
    """Run the grade verb on an (unread) notebook; the GradingConfig it graded with."""
    configs = []

    def fake_grading(path, config):
        configs.append(config)
        return not_graded(path.name, "invalid_notebook", "not read by this test", 0.0)

    monkeypatch.setattr(grade, "grade_notebook", fake_grading)
    notebook = tmp_path / "lab3.ipynb"
    notebook.write_text("{}")

    def run(*options: str):
        assert grade.main([str(notebook), "--isolation", "none", *options]) == 0
        return configs.pop()

    return run


@pytest.mark.parametrize(
    ("given", "limit"),
    [
        ("4294967296", 4 * 2**30),  # bytes, as the contract has it
        ("3GiB", 3 * 2**30),
        ("512M", 512 * 2**20),
        ("1.5g", 3 * 2**29),
        ("0", None),  # no limit
    ],
)
def test_the_memory_limit_is_in_bytes_or_carries_its_unit(graded_with, given, limit):
    assert graded_with("--memory-limit", given).memory_limit == limit


def test_without_a_memory_limit_the_kernel_gets_4_gib(graded_with):
    assert graded_with().memory_limit == 4 * 2**30


@pytest.mark.parametrize("given", ["4", "8", "lots", "-1", "4 GiB of RAM"])
def test_a_memory_limit_that_is_no_size_in_bytes_is_a_usage_error(tmp_path, capsys, given):
    # "4" meant as GiB would be 4 bytes: no kernel would start, every submission would score 0
    with pytest.raises(SystemExit) as stop:
        grade.main([str(tmp_path / "lab3.ipynb"), "--memory-limit", given])
    assert stop.value.code == 2
    error = capsys.readouterr().err
    assert "--memory-limit" in error and "Traceback" not in error
