"""The ``--help`` of every ``crashviz`` command reads as plain text and documents every argument.

argparse prints help strings verbatim, so reStructuredText markup written for docstrings (double
backticks, roles, literal-block colons) would reach the terminal as noise.
"""

from __future__ import annotations

import argparse
import re

import pytest

from crashviz.cli.main import COMMANDS, build_parser

# reST that argparse would print literally: ``literal``, :role:`target`, a "::" literal-block
# marker, *emphasis* / **strong** around a word, `interpreted text`_ links.
REST_MARKUP = re.compile(
    r"``|:(?:class|func|meth|mod|attr|data|obj|exc|ref|doc|term):`|::\s*$|(?<![\w*])\*{1,2}\w[^*\n]*\w\*{1,2}(?![\w*])|`_",
    re.M,
)


def parsers() -> dict[str, argparse.ArgumentParser]:
    top = build_parser()
    out = {"crashviz": top}
    for action in top._actions:
        if isinstance(action, argparse._SubParsersAction):
            out.update({f"crashviz {name}": p for name, p in action.choices.items()})
    return out


def test_every_command_is_walked():
    assert set(parsers()) == {"crashviz"} | {f"crashviz {c}" for c in COMMANDS}


@pytest.mark.parametrize("command", sorted(parsers()))
def test_help_has_no_restructuredtext_markup(command):
    text = parsers()[command].format_help()
    assert REST_MARKUP.findall(text) == [], text


@pytest.mark.parametrize("command", sorted(parsers()))
def test_every_flag_and_positional_has_a_help_line(command):
    p = parsers()[command]
    missing = [
        "/".join(a.option_strings) or a.metavar or a.dest
        for a in p._actions
        if not (a.help and a.help.strip()) or a.help == argparse.SUPPRESS
    ]
    assert missing == []


def test_subcommands_have_a_summary_line():
    # the top-level help lists each command with its one-line HELP
    top = build_parser()
    (sub,) = [a for a in top._actions if isinstance(a, argparse._SubParsersAction)]
    assert all(c.help and c.help.strip() for c in sub._choices_actions)
    assert {c.dest for c in sub._choices_actions} == set(COMMANDS)


def test_the_markup_check_recognises_markup():
    # the pattern itself, on known inputs (a pattern that never matches would pass everything)
    for bad in ("use ``--json``", "see :class:`Case`", "Input::", "full vs *computed* sliding"):
        assert REST_MARKUP.search(bad), bad
    for ok in ("figures/*.png|svg", "case files or folders of *.toml / *.json", "kg m^2", "a: b"):
        assert not REST_MARKUP.search(ok), ok
