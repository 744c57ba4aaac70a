"""One command line: one flag name per concept, a help line with its default for every
option, and the old spellings working for a release with a note."""

from __future__ import annotations

import argparse
from collections.abc import Iterator

import pytest

from linkwright import cli

# The concepts the commands share and the one name each has; the old names still parse.
SHARED = {"out": ("-o", "--out"), "servo": ("--servo",), "no_render": ("--no-render",)}
OLD = {"--model": "--servo", "--no-pictures": "--no-render", "--output": "--out"}


def _commands() -> Iterator[tuple[str, argparse.ArgumentParser]]:
    def walk(
        parser: argparse.ArgumentParser, words: str
    ) -> Iterator[tuple[str, argparse.ArgumentParser]]:
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                for name, sub in action.choices.items():
                    yield f"{words} {name}".strip(), sub
                    yield from walk(sub, f"{words} {name}")

    yield from walk(cli.build_parser(), "")


def _options(parser: argparse.ArgumentParser) -> list[argparse.Action]:
    return [
        a
        for a in parser._actions
        if a.option_strings and a.help != argparse.SUPPRESS and a.dest != "help"
    ]


COMMANDS = dict(_commands())


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_every_option_has_a_help_line_that_gives_its_default(command: str) -> None:
    for action in _options(COMMANDS[command]):
        name = max(action.option_strings, key=len)
        assert action.help, f"{command} {name} has no help line"
        takes_value = action.nargs != 0
        if takes_value and action.default not in (None, [], argparse.SUPPRESS):
            assert "default" in action.help, f"{command} {name}: help does not give its default"


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_a_shared_concept_has_one_name(command: str) -> None:
    for action in _options(COMMANDS[command]):
        for old, new in OLD.items():
            assert old not in action.option_strings, f"{command} shows {old}, now {new}"
    for action in COMMANDS[command]._actions:
        if action.help == argparse.SUPPRESS and action.option_strings:
            assert set(action.option_strings) <= set(OLD), (command, action.option_strings)


@pytest.mark.parametrize(
    ("argv", "dest", "value"),
    [
        (["drive", "o", "--model", "xl430-w250"], "model", "xl430-w250"),
        (["virtual-servo", "--model", "xl430-w250"], "model", "xl430-w250"),
        (["fabricate", "o", "--no-pictures"], "no_pictures", True),
        (["fabricate", "--coupon", "--output", "c"], "output", "c"),
    ],
)
def test_an_old_spelling_still_works_and_names_the_new_one(
    argv: list[str], dest: str, value: object, capsys: pytest.CaptureFixture[str]
) -> None:
    args = cli.build_parser().parse_args(argv)
    assert getattr(args, dest) == value
    old = next(word for word in argv if word in OLD)
    err = capsys.readouterr().err
    assert f"{old} is now {OLD[old]}" in err and argv[0] in err, err
    # The new spelling parses to the same, without a note.
    new = [OLD.get(word, word) for word in argv]
    assert getattr(cli.build_parser().parse_args(new), dest) == value
    assert capsys.readouterr().err == ""


def test_an_old_spelling_keeps_its_choices() -> None:
    with pytest.raises(SystemExit) as exited:
        cli.build_parser().parse_args(["drive", "o", "--model", "xx999"])
    assert exited.value.code == 2


def test_the_shared_names_are_the_ones_commands_use() -> None:
    """Where a command has the concept, it has it under the shared name."""
    names = {"model": "--servo", "servo": "--servo", "no_pictures": "--no-render"}
    names |= {"no_render": "--no-render", "out": "--out", "output": "--out"}
    for command, parser in COMMANDS.items():
        for action in _options(parser):
            if action.dest in names:
                assert names[action.dest] in action.option_strings, (command, action)


# An option whose name ends in a unit says it in its help.
UNITS = {"-mm": "mm", "-deg": "deg", "-s": " s", "-ms": "ms", "-rpm": "rpm", "-hz": "Hz"}


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_an_option_in_a_unit_says_which(command: str) -> None:
    for action in _options(COMMANDS[command]):
        name = max(action.option_strings, key=len)
        for suffix, unit in UNITS.items():
            if name.endswith(suffix):
                assert unit.strip() in (action.help or ""), f"{command} {name}: no unit in help"
