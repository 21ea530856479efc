"""`python -m grader grade`'s options reach the grading as the contract words them."""

from __future__ import annotations

import pytest
from lab3 import LAB

from grader.cli import grade
from grader.pipeline import not_graded


@pytest.fixture
def graded_with(monkeypatch, tmp_path):
    """Run the grade verb on an (unread) notebook; the GradingConfig it graded with."""
    configs = []

    def fake_grading(path, config, lab):
        configs.append(config)
        return not_graded(LAB, path.name, "invalid_notebook", "not read by this test", 0.0)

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


def test_every_grading_gets_the_contract_s_default_limits(graded_with):
    config = graded_with()
    assert (config.max_processes, config.cpus, config.disk_limit) == (512, 1.0, 2**30)
    assert config.resources().disk == 2**30


@pytest.mark.parametrize(
    ("options", "expected"),
    [
        (["--max-processes", "64"], (64, 1.0, 2**30)),
        (["--cpus", "0.5", "--disk-limit", "256MiB"], (512, 0.5, 256 * 2**20)),
        (["--max-processes", "0", "--cpus", "0", "--disk-limit", "0"], (None, None, None)),
    ],
)
def test_the_process_cpu_and_disk_limits_reach_the_grading(graded_with, options, expected):
    config = graded_with(*options)
    assert (config.max_processes, config.cpus, config.disk_limit) == expected


@pytest.mark.parametrize(
    "options", [["--disk-limit", "1"], ["--max-processes", "-3"], ["--cpus", "many"]]
)
def test_a_limit_that_makes_no_sense_is_a_usage_error(tmp_path, capsys, options):
    with pytest.raises(SystemExit) as stop:
        grade.main([str(tmp_path / "lab3.ipynb"), *options])
    assert stop.value.code == 2
    error = capsys.readouterr().err
    assert options[0] in error and "Traceback" not in error


def test_a_batch_hands_its_limits_to_every_worker(tmp_path, monkeypatch):
    from grader.cli import batch

    seen = []
    monkeypatch.setattr(batch, "run_batch", lambda subs, config: seen.append(config) or _summary())
    (tmp_path / "a.ipynb").write_text("{}")
    argv = [str(tmp_path), "--out", str(tmp_path / "out"), "--isolation", "none"]
    assert batch.main([*argv, "--memory-limit", "2GiB", "--cpus", "2"]) == 0
    options = seen[0].worker_options
    assert options[options.index("--memory-limit") + 1] == str(2 * 2**30)
    assert options[options.index("--cpus") + 1] == "2"
    assert options[options.index("--max-processes") + 1] == "512"


def _summary():
    from grader.batch import BatchSummary

    return BatchSummary({"a.ipynb": "graded"})
