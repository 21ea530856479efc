"""The command line explains itself: `python -m grader --help` lists each verb with one line, and
every option and argument of every verb, `--lab` included, says what it is for."""

from __future__ import annotations

import re

import pytest

from grader.cli import VERBS, main

# An option or argument line of argparse's help: its name, then (on the line, or indented on
# the next) what it is for.
ENTRY = re.compile(r"^  (\S[^\n]*?)(?:  +(\S[^\n]*))?$")


def help_of(capsys, *argv: str) -> str:
    """What `python -m grader ARGV --help` prints; it must exit 0 (a verb may return its status
    or end with argparse's SystemExit)."""
    try:
        status = main([*argv, "--help"])
    except SystemExit as stop:
        status = stop.code
    assert status in (0, None)
    return capsys.readouterr().out


def undescribed(text: str) -> list[str]:
    """The entries of a help text's argument sections that say nothing of themselves."""
    lines = text.splitlines()
    sections = ("positional arguments:", "options:", "optional arguments:")
    found, inside = [], False
    for i, line in enumerate(lines):
        if line in sections:
            inside = True
            continue
        if not line.strip() or not line.startswith(" "):
            inside = line in sections
            continue
        match = ENTRY.match(line)
        if inside and match and match[2] is None:
            following = lines[i + 1] if i + 1 < len(lines) else ""
            if not re.match(r"^ {6,}\S", following):
                found.append(match[1])
    return found


def test_the_program_lists_every_verb_with_what_it_does(capsys):
    assert main(["--help"]) == 0
    text = capsys.readouterr().out
    for verb in VERBS:
        assert re.search(rf"^  {re.escape(verb)} +\w", text, re.M), verb
    assert "--lab LAB" in text and undescribed(text) == []


@pytest.mark.parametrize("verb", sorted(VERBS))
def test_every_option_of_every_verb_says_what_it_is_for(capsys, verb):
    assert undescribed(help_of(capsys, verb)) == []


def test_an_option_without_help_is_caught():
    text = (
        "usage: x\n\noptions:\n  -h, --help  show this help\n  --quiet\n  --seed SEED  the seed\n"
    )
    assert undescribed(text) == ["--quiet"]
