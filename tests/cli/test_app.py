"""The ``hapose`` app as a whole: an example line in every command's --help, shell completion."""

from __future__ import annotations

import typer
from typer.testing import CliRunner

from hapose.cli.app import app

runner = CliRunner()


def commands(group, path: tuple[str, ...] = ()):
    """Every command and command group below a (typer-built click) group: ``(path, command)``."""
    for name, command in group.commands.items():
        yield (*path, name), command
        if hasattr(command, "commands"):  # a group (typer vendors its own click)
            yield from commands(command, (*path, name))


def test_every_command_ends_its_help_with_an_example_of_itself():
    found = dict(commands(typer.main.get_command(app)))
    assert {("train",), ("predict",), ("config",), ("config", "show"), ("config", "list")} <= set(found)
    for path, command in found.items():
        name = " ".join(path)
        assert (command.epilog or "").startswith(f"Example: hapose {name}"), f"hapose {name} has no example line"
        r = runner.invoke(app, [*path, "--help"], prog_name="hapose")
        assert r.exit_code == 0, r.output
        # rich wraps a long line at the terminal's width: compare the words
        assert " ".join(command.epilog.split()) in " ".join(r.stdout.split()), name


def test_show_completion_prints_the_shell_script(monkeypatch):
    # the shell named on the command line rather than detected from the test's parent process
    monkeypatch.setenv("_TYPER_COMPLETE_TEST_DISABLE_SHELL_DETECTION", "1")
    r = runner.invoke(app, ["--show-completion", "bash"], prog_name="hapose")
    assert r.exit_code == 0, r.output
    assert "_HAPOSE_COMPLETE=complete_bash $1" in r.stdout
    assert r.stdout.rstrip().endswith("complete -o default -F _hapose_completion hapose")
    r = runner.invoke(app, ["--show-completion", "zsh"], prog_name="hapose")
    assert r.exit_code == 0, r.output
    assert r.stdout.startswith("#compdef hapose\n")
    r = runner.invoke(app, ["--help"], prog_name="hapose")
    assert "--install-completion" in r.stdout and "--show-completion" in r.stdout


def test_completion_completes_commands_and_subcommands(monkeypatch):
    """What bash's completion function gets back (the script above runs hapose with these variables)."""
    for words, cword, expected in (("hapose con", 1, "config"), ("hapose config s", 2, "show")):
        env = {"_HAPOSE_COMPLETE": "complete_bash", "COMP_WORDS": words, "COMP_CWORD": str(cword)}
        r = runner.invoke(app, [], prog_name="hapose", env=env)
        assert r.stdout.split() == [expected], words
