"""A grading's settings have one home each (issue 30, item 1): the probe time is declared once
(execution/limits.py), what a batch hands its gradings is read from the environment once, at the
worker's entry, and the isolation is resolved once. No kernel."""

from __future__ import annotations

import pytest
from lab3 import LAB

from grader import pipeline
from grader.cli import grade as grade_command
from grader.execution import limits
from grader.execution.config import ExecutionConfig
from grader.execution.resources import PARENT_VARIABLE
from grader.execution.zygote import OFF, ZYGOTE_VARIABLE
from grader.pipeline import GradingConfig, handed_over


def test_the_probe_time_is_declared_once():
    assert GradingConfig().probe_timeout == limits.PROBE_TIMEOUT
    assert ExecutionConfig().probe_timeout == limits.PROBE_TIMEOUT
    assert GradingConfig(isolation="none").execution(LAB).probe_timeout == limits.PROBE_TIMEOUT
    assert not hasattr(pipeline, "DEFAULT_PROBE_TIMEOUT")


def test_what_a_batch_hands_over_is_read_from_the_environment_at_the_entry_only(monkeypatch):
    environ = {ZYGOTE_VARIABLE: "/tmp/z.sock", PARENT_VARIABLE: "/sys/fs/cgroup/batch"}
    assert handed_over(environ) == {
        "zygote": "/tmp/z.sock",
        "cgroup_parent": "/sys/fs/cgroup/batch",
    }
    assert handed_over({ZYGOTE_VARIABLE: OFF}) == {"zygote": None, "cgroup_parent": None}
    # the grading itself reads its config, not the environment
    monkeypatch.setenv(ZYGOTE_VARIABLE, "/tmp/elsewhere.sock")
    monkeypatch.setenv(PARENT_VARIABLE, "/sys/fs/cgroup/elsewhere")
    execution = GradingConfig(isolation="none", zygote="/tmp/z.sock").execution(LAB)
    assert execution.zygote == "/tmp/z.sock" and execution.cgroup_parent is None


def test_the_isolation_is_resolved_once(monkeypatch):
    calls = []

    def resolve(choice, run_as):
        calls.append(choice)
        return "none", None, "no bubblewrap here"

    monkeypatch.setattr(pipeline, "resolve_isolation", resolve)
    config, note = GradingConfig().resolved()
    assert (config.isolation, note) == ("none", "no bubblewrap here")
    assert config.resolved() == (config, "")
    assert config.execution(LAB).isolation == "none"
    assert calls == [limits.ISOLATION]


def test_the_grade_commands_isolation_default_and_help_are_the_settings():
    action = next(a for a in grade_command.parser()._actions if a.dest == "isolation")
    assert (action.default, action.help) == (limits.ISOLATION, limits.ISOLATION_HELP)
    assert GradingConfig().isolation == limits.ISOLATION


@pytest.mark.parametrize("given", ["bwrap", "user"])
def test_an_isolation_that_cannot_be_had_is_a_usage_error(monkeypatch, capsys, tmp_path, given):
    from grader.execution.isolation import IsolationUnavailable

    def unavailable(choice, run_as):
        raise IsolationUnavailable(f"--isolation {choice}: not here")

    monkeypatch.setattr(pipeline, "resolve_isolation", unavailable)
    notebook = tmp_path / "n.ipynb"
    notebook.write_text("{}")
    assert grade_command.main([str(notebook), "--isolation", given], LAB) == 2
    assert f"--isolation {given}: not here" in capsys.readouterr().err
