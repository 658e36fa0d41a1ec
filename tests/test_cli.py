"""The ``vservo-gym`` entry point: usage, --version, exit codes."""
import pytest

import vservo_gym
from vservo_gym.tools import cli


def test_version(capsys):
    assert cli.main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == f"vservo-gym {vservo_gym.__version__}"


def test_bare_command_is_an_error_with_usage(capsys):
    assert cli.main([]) == 2
    err = capsys.readouterr().err
    assert "usage: vservo-gym" in err and "a command is required" in err


def test_help_lists_every_command(capsys):
    assert cli.main(["--help"]) == 0
    out = capsys.readouterr().out
    assert all(name in out for name in cli.COMMANDS)


def test_unknown_command(capsys):
    assert cli.main(["nope"]) == 2
    assert "unknown command 'nope'" in capsys.readouterr().err


@pytest.mark.parametrize("command", sorted(cli.COMMANDS))
def test_every_option_has_help_text(command):
    import importlib

    parser = importlib.import_module(cli.COMMANDS[command][0]).build_parser()
    missing = [a.option_strings or a.dest for a in parser._actions if not a.help and a.dest != "help"]
    assert not missing, f"{command}: options without help: {missing}"
