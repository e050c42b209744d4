"""``kaguyadem --help`` and every subcommand's help are plain text: no reST markup."""

from __future__ import annotations

import re

import pytest

from kaguyadem.cli import build_parser

MARKUP = re.compile(r"``|:(?:func|mod|class|data|meth):`|\.\. \w+::")


def _subcommands() -> dict:
    parser = build_parser()
    action = next(a for a in parser._actions if a.dest == "command")
    return dict(action.choices)


def test_top_level_help_is_plain_text():
    text = build_parser().format_help()
    assert not MARKUP.search(text), MARKUP.search(text)
    assert "examples:" in text and "kaguyadem apply TC1.lbl TC2.lbl" in text
    for name in _subcommands():
        assert name in text


@pytest.mark.parametrize("name", sorted(_subcommands()))
def test_each_subcommand_help_is_plain_text_and_says_what_it_does(name):
    text = _subcommands()[name].format_help()
    assert not MARKUP.search(text), (name, MARKUP.search(text))
    # the description line under the usage is the subcommand's summary, as a sentence
    body = text.split("\n\n")[1]
    assert body[0].isupper() and body.rstrip().endswith("."), body


def test_the_markup_check_is_not_vacuous():
    assert MARKUP.search("The ``kaguyadem`` command line.")
    assert MARKUP.search("see :func:`match_pair`")
