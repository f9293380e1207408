"""Every command's help says what its docstring and option helps say: the help is
rendered with Rich markup, where a bracketed word (`only=[hopper-medium]`) is a style
tag and vanishes unless escaped."""

from __future__ import annotations

import re

import typer
from typer.testing import CliRunner

from otpipe.cli import app


def commands(command, path=()):
    yield path, command
    for name, sub in getattr(command, "commands", {}).items():
        yield from commands(sub, (*path, name))


def test_every_commands_help_keeps_its_bracketed_words():
    checked, lost = 0, []
    for path, command in commands(typer.main.get_command(app)):
        texts = [command.help or ""] + [getattr(p, "help", None) or "" for p in command.params]
        # What the reader must see: the unescaped form of each `[...]` the texts write.
        bracketed = {m.replace("\\[", "[") for text in texts for m in re.findall(r"\\?\[[^\]\s]*\]", text)}
        result = CliRunner().invoke(app, [*path, "--help"], env={"COLUMNS": "400"})
        assert result.exit_code == 0, result.output
        lost += [f"{' '.join(path)}: {word}" for word in bracketed if word not in result.output]
        checked += len(bracketed)
    assert checked, "no help text writes a bracketed word: the test checks nothing"
    assert not lost, f"--help lost {lost}"
